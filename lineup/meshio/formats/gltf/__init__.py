"""glTF / GLB: checked and normalised *before* trimesh builds anything.

Why the checks: trimesh trusts the document. A 325 KB GLB whose 2000 nodes all
instance one car mesh becomes 2000 copies of the car when the scene is flattened
(gigabytes, long before a vertex cap could look at the result); a document nested a
few thousand levels deep is a ``RecursionError``; an accessor without a buffer view
in a file without any ``bufferViews`` is an ``UnboundLocalError``; a ``.gltf`` buffer
without ``uri`` is a ``KeyError``; a sparse accessor is silently read as its base
values. So a glTF is read in three steps:

* :mod:`.document`: the JSON with a depth bound, extensions we cannot decode refused
  by name, every buffer, buffer view and accessor bounds-checked;
* :mod:`.census`: vertices and triangles counted through node instancing and per mesh,
  compared to the caps before a single array exists (this format's header count);
* :mod:`.normalize`: one self-contained GLB (buffers joined, sparse accessors
  densified) that trimesh reads safely, with ``process=False`` like every format.

The writer is :func:`lineup.gltf.mesh_to_glb`, shared by single meshes and line-ups.
"""

from __future__ import annotations

from typing import Any

from ....errors import MeshError
from ....mesh import Mesh
from ...sniff import require_text
from ..common import Counts, Reader, load_with_trimesh
from .census import MAX_NODE_INSTANCES, Census, census
from .document import GLB_MAGIC, MAX_JSON_DEPTH, UNSUPPORTED_EXTENSIONS, split_document
from .normalize import normalize

__all__ = [
    "GLB_READER",
    "GLTF_READER",
    "MAX_JSON_DEPTH",
    "MAX_NODE_INSTANCES",
    "UNSUPPORTED_EXTENSIONS",
    "Census",
    "census",
    "normalize",
    "split_document",
    "write",
]


def sniff_glb(data: bytes) -> None:
    """A GLB starts with the ``glTF`` magic and its header gives the file's length."""
    if len(data) < 20 or data[:4] != GLB_MAGIC:
        raise MeshError("not a GLB file: missing 'glTF' magic header", code="unparseable-mesh")
    declared = int.from_bytes(data[8:12], "little")
    if declared != len(data):
        raise MeshError(
            f"truncated or padded GLB: header says {declared} bytes, file has {len(data)}",
            code="unparseable-mesh",
        )


def sniff_gltf(data: bytes) -> None:
    """A .gltf is a JSON document: binary data is refused before parsing."""
    require_text(data, "gltf")


def _header_counts(data: bytes, ft: str) -> Counts:
    """What flattening the scene would build, counted by :func:`census` from the JSON
    alone (through node instancing: a 313 KB GLB whose 300 nodes instance one
    6082-vertex car announces 300 x 6082 vertices), before any accessor is decoded."""
    doc, _ = split_document(data, ft)
    c = census(doc, _UNCAPPED, _UNCAPPED)
    n_meshes = len(doc.get("meshes") or [])
    note = (f"the scene's {c.instances} node instances of {n_meshes} glTF mesh(es): "
            "each instanced mesh counts once per node" if c.instances > n_meshes else None)
    return Counts(c.vertices, c.faces, note)


#: the census of :func:`_header_counts` counts only; the caps are compared by the caller
_UNCAPPED = 2**62


def header_counts_glb(data: bytes) -> Counts:
    return _header_counts(data, "glb")


def header_counts_gltf(data: bytes) -> Counts:
    return _header_counts(data, "gltf")


def read_glb(data: bytes, max_vertices: int, max_faces: int) -> Any:
    """The trimesh scene of a checked, counted and normalised .glb file."""
    glb, _ = normalize(data, "glb", max_vertices=max_vertices, max_faces=max_faces)
    return load_with_trimesh(glb, "glb")


def read_gltf(data: bytes, max_vertices: int, max_faces: int) -> Any:
    """The trimesh scene of a checked, counted and normalised .gltf file (read as the
    GLB it is normalised into, so trimesh's failures speak of a .glb)."""
    glb, _ = normalize(data, "gltf", max_vertices=max_vertices, max_faces=max_faces)
    return load_with_trimesh(glb, "glb")


def write(mesh: Mesh) -> bytes:
    """One mesh as a GLB, through the line-up writer (:func:`lineup.gltf.mesh_to_glb`)."""
    from ....gltf import mesh_to_glb  # lazy: the GLB writer is only needed for glb

    return mesh_to_glb(mesh)


GLB_READER = Reader(sniff_glb, header_counts_glb, read_glb)
GLTF_READER = Reader(sniff_gltf, header_counts_gltf, read_gltf)
