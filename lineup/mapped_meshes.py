"""Large prototype meshes kept beside their blobs in a layout a local store maps.

A stored mesh is a compact blob (:func:`lineup.store.encode_mesh`: deflated, vertex
bytes regrouped by significance, face deltas) that every process decodes: ~0.1 s per
1.56M-vertex mesh, 0.6-0.7 s for a family and its style -- what a restarted worker's
first line-up spends before it computes anything (``bench/scale_service.py``). The
compact form is right for uploads (storage quotas); a prototype set's members are
read by every line-up of the set, in every worker process.

So the prototype set's job keeps a *mapped copy* of each large member in the basis
cache (:meth:`lineup.spectral.cache.BasisCache.put_mapped`, the layout of
:mod:`lineup.spectral.mapped_arrays`): its vertices (float64, exactly the decoded
ones) under the mesh's geometry hash, and the faces once per connectivity (a family
shares them: one 75 MB copy for six meshes, not six). :func:`get_mapped_mesh` maps
both read-only where the store is local (the kernel's page cache, shared by every
process; nothing is read until used) -- zero decode -- and falls back to the blob
(``None``) whenever a copy is missing, torn or of another shape.

Only plain meshes are copied: one that wears a surface (UVs, materials) or carries
an assembly's bodies keeps the blob as its one source, so nothing it wears can be
lost on the way. The blob stays the truth: a copy is read only while the blob's key
exists (the caller checks, as :class:`lineup.mesh_cache.MeshCache` does), and its
name carries the blob's content address.
"""

from __future__ import annotations

import threading
import weakref

import numpy as np

from .mesh import Mesh
from .spectral.cache import BasisCache

#: Meshes of at least this many vertices get a mapped copy: below it a decode is a
#: few milliseconds and the copy would only double the stored bytes.
MAPPED_MIN_VERTICES = 200_000


def _vertices_name(geometry_hash: str) -> str:
    return f"mesh-{geometry_hash}-vertices"


def _faces_name(topology_id: str) -> str:
    return f"topology-{topology_id}-faces"


def geometry_hash_of_key(key: str) -> str | None:
    """The content address in a mesh key (``meshes/<geometry hash>.npz``)."""
    name = key.rsplit("/", 1)[-1]
    return name[: -len(".npz")] if key.startswith("meshes/") and name.endswith(".npz") else None


def _text_array(text: str) -> np.ndarray:
    return np.frombuffer(text.encode("utf-8"), np.uint8)


def _text(arr: np.ndarray) -> str:
    return np.asarray(arr, np.uint8).tobytes().decode("utf-8", errors="replace")


def eligible(mesh: Mesh) -> bool:
    """Large and plain: nothing but vertices and faces to keep (see the module)."""
    return mesh.n_vertices >= MAPPED_MIN_VERTICES and not mesh.metadata


def put_mapped_mesh(cache: BasisCache, mesh: Mesh, key: str) -> bool:
    """Keep the mapped copy of ``mesh``, decoded from the blob ``key``, when it is
    :func:`eligible`: its vertices under the key's content address, and its
    connectivity's faces if not there yet. Returns whether a copy exists now."""
    geometry_hash = geometry_hash_of_key(key)
    if geometry_hash is None or not eligible(mesh):
        return False
    # existence only: on an object store a read would download the arrays
    if not cache.has_mapped(_faces_name(mesh.topology_id)):
        cache.put_mapped(_faces_name(mesh.topology_id),
                         {"faces": np.asarray(mesh.faces, dtype=np.int64)})
    if not cache.has_mapped(_vertices_name(geometry_hash)):
        # the layout holds numbers only: the two strings as their UTF-8 bytes
        cache.put_mapped(_vertices_name(geometry_hash), {
            "vertices": np.asarray(mesh.vertices, dtype=np.float64),
            "topology_id": _text_array(mesh.topology_id), "name": _text_array(mesh.name)})
    return True


#: A connectivity's mapped faces by (store, topology), held weakly: while a mesh of
#: the family is alive, the next one gets the same array (one mapping, counted once
#: by :class:`lineup.mesh_cache.MeshCache`, range-checked once)
_FACES: weakref.WeakValueDictionary[tuple[str, str], np.ndarray] = (
    weakref.WeakValueDictionary())
_FACES_LOCK = threading.Lock()
#: ... and the largest vertex index of each (a few ints; checked against every mesh)
_FACES_TOP: dict[tuple[str, str], int] = {}


def _faces(cache: BasisCache, topology_id: str) -> np.ndarray | None:
    ident = (repr(cache.store), topology_id)
    with _FACES_LOCK:
        hit = _FACES.get(ident)
    if hit is not None:
        return hit
    F = (cache.get_mapped(_faces_name(topology_id)) or {}).get("faces")
    if F is None or F.dtype != np.int64 or F.ndim != 2 or F.shape[1] != 3:
        return None
    # a plain ndarray view: Mesh keeps it as it is (np.ascontiguousarray of a memmap
    # would make a new view per mesh, and the family would not share one array)
    F = np.asarray(F)
    if F.size and int(F.min()) < 0:
        return None
    with _FACES_LOCK:
        _FACES[ident] = F
        _FACES_TOP[ident] = int(F.max()) if F.size else -1
    return F


def get_mapped_mesh(cache: BasisCache, key: str) -> Mesh | None:
    """The mesh of blob ``key`` from its mapped copy, or ``None`` (no copy, a torn or
    foreign one: decode the blob). The caller has checked that ``key`` exists."""
    geometry_hash = geometry_hash_of_key(key)
    if geometry_hash is None:
        return None
    own = cache.get_mapped(_vertices_name(geometry_hash))
    if own is None or not {"vertices", "topology_id", "name"} <= own.keys():
        return None
    topology_id, name = _text(own["topology_id"]), _text(own["name"])
    V, F = np.asarray(own["vertices"]), _faces(cache, topology_id)
    if F is None or V.dtype != np.float64 or V.ndim != 2 or V.shape[1] != 3:
        return None
    if _FACES_TOP.get((repr(cache.store), topology_id), -1) >= len(V):  # not its faces
        return None
    mesh = Mesh(V, F, name)
    # both are in the names already: the faces' 75 MB are not hashed again
    mesh.__dict__["topology_id"] = topology_id
    mesh.__dict__["geometry_hash"] = geometry_hash
    return mesh
