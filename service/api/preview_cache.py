"""In-process LRU of decoded meshes and eigenbases for ``/v1/preview``.

A cached basis in the artifact store is an ``.npz`` of float32 eigenvectors (6146 x
300 = 7 MB for a car): decoding it on every slider move would cost more than the
mix itself. So each API process keeps the last few decoded bases (and meshes) in
memory, keyed by the mesh's geometry hash and operator; the mix is then only the
projections of :func:`lineup.spectral.mixing.mix_from_bases`.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Any

from lineup.meshio import Mesh
from lineup.spectral.basis import Basis
from lineup.spectral.cache import BasisCache
from lineup.store import ArtifactStore, get_mesh


class _LRU:
    def __init__(self, capacity: int) -> None:
        self.capacity = max(1, int(capacity))
        self._d: OrderedDict[Any, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Any) -> Any:
        with self._lock:
            if key not in self._d:
                return None
            self._d.move_to_end(key)
            return self._d[key]

    def put(self, key: Any, value: Any) -> None:
        with self._lock:
            self._d[key] = value
            self._d.move_to_end(key)
            while len(self._d) > self.capacity:
                self._d.popitem(last=False)

    def __len__(self) -> int:
        return len(self._d)


class PreviewCache:
    """Decoded meshes and bases, most recently used kept."""

    def __init__(self, store: ArtifactStore, bases: int = 32, meshes: int = 128) -> None:
        self.store = store
        self.basis_cache = BasisCache(store)
        self._bases = _LRU(bases)
        self._meshes = _LRU(meshes)
        self.hits = 0
        self.misses = 0

    def mesh(self, key: str) -> Mesh:
        """The parsed mesh under a store key (KeyError if absent)."""
        m = self._meshes.get(key)
        if m is None:
            m = get_mesh(self.store, key)
            self._meshes.put(key, m)
        return m

    def basis(self, mesh: Mesh, k: int, laplacian: str, mass: str) -> Basis | None:
        """A basis of ``mesh`` with at least ``k`` modes, or ``None`` if none is stored."""
        slot = (mesh.geometry_hash, mesh.topology_id, laplacian, mass)
        b = self._bases.get(slot)
        if b is not None and b.k >= k:
            self.hits += 1
            return b
        self.misses += 1
        found = self.basis_cache.get(mesh, k, laplacian, mass)
        if found is not None and (b is None or found.k > b.k):
            self._bases.put(slot, found)
        return found
