"""Decoded meshes kept in a process between the jobs that read them.

A service line-up reads its prototype set's meshes on every job: at 1.56M vertices
the six compact blobs (:func:`lineup.store.encode_mesh`, deflated) take ~0.6 s to
inflate, half of what the library spends on the whole line-up with the family in
memory (``bench/scale_service.py``). Mesh keys are content addresses
(``meshes/<geometry hash>.npz``): a key's bytes never change, so a decoded mesh can
be handed out again as long as the key is still in the store -- checked on every hit
(a stat, or a HEAD on an object store), so a deleted mesh is never served from here.

:class:`MeshCache` holds the most recently used meshes up to a byte bound, counting
each array once (a family's meshes share one face array: :func:`lineup.store.
decode_mesh`). Meshes are immutable (read-only arrays), so sharing one between jobs
is safe; the caller renames with ``with_vertices`` as before.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

from .mesh import Mesh
from .store import ArtifactStore, get_mesh


class MeshCache:
    """Least recently used decoded meshes by store key, within ``max_bytes``.

    Args:
        max_bytes: the bound on the arrays held (vertices and faces, each distinct
            array counted once); 0 keeps nothing (every read decodes).
        verify: check on every hit that the key is still in the store (a stat, or a
            HEAD on an object store); a caller that has just checked the mesh's record
            (the API's preview) passes False.
        mapped: on a miss, read a prototype's mapped copy when the store has one
            (:mod:`lineup.mapped_meshes`: no decode) -- only while the blob's key
            exists -- else decode the blob.
    """

    def __init__(self, max_bytes: int, *, verify: bool = True, mapped: bool = False) -> None:
        self.max_bytes = max(0, int(max_bytes))
        self.verify = verify
        self.mapped = mapped
        self._meshes: OrderedDict[tuple[str, str], Mesh] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, store: ArtifactStore, key: str) -> Mesh:
        """The mesh stored under ``key`` (:func:`lineup.store.get_mesh`); raises
        :class:`KeyError` when the key is not in the store (cached or not)."""
        ident = (repr(store), key)
        with self._lock:
            hit = self._meshes.get(ident)
            if hit is not None:
                self._meshes.move_to_end(ident)
        if hit is not None:
            if self.verify and not store.exists(key):  # deleted since: never served
                self._forget(ident)
                raise KeyError(key)
            self.hits += 1
            return hit
        mesh = self._read(store, key)
        self.misses += 1
        if self.max_bytes:
            self._keep(ident, mesh)
        return mesh

    def _read(self, store: ArtifactStore, key: str) -> Mesh:
        if self.mapped and store.exists(key):  # the blob is the truth: no blob, no copy
            from .mapped_meshes import get_mapped_mesh  # lazy: the basis cache's module
            from .spectral.cache import BasisCache

            mesh = get_mapped_mesh(BasisCache(store), key)
            if mesh is not None:
                return mesh
        return get_mesh(store, key)

    @property
    def nbytes(self) -> int:
        """Bytes of the distinct arrays held."""
        with self._lock:
            return _distinct_bytes(self._meshes.values())

    def _keep(self, ident: tuple[str, str], mesh: Mesh) -> None:
        with self._lock:
            self._meshes[ident] = mesh
            # evict the oldest until the rest fits (a mesh larger than the bound alone
            # is not kept at all)
            while self._meshes and _distinct_bytes(self._meshes.values()) > self.max_bytes:
                self._meshes.popitem(last=False)

    def _forget(self, ident: tuple[str, str]) -> None:
        with self._lock:
            self._meshes.pop(ident, None)


def _distinct_bytes(meshes: object) -> int:
    seen: dict[int, int] = {}
    for m in meshes:  # type: ignore[attr-defined]
        for arr in (m.vertices, m.faces):
            # a memory-mapped blob's arrays are the page cache's, not this process's
            # memory, but they are counted too: the bound is on what a job may touch
            seen[id(arr)] = int(arr.nbytes)
    return sum(seen.values())
