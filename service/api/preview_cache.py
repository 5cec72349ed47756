"""In-process LRU of meshes and eigenbases for ``/v1/preview``.

A cached basis in the artifact store is a file of float32 eigenvectors (6146 x 300 =
7 MB for a car). On a local store (:mod:`lineup.spectral.cache`) a hit maps it
read-only instead of reading it -- the pages are the kernel's page cache, shared by
every API and worker process on the machine -- and on a remote store it is one
download. Either way a slider move should not repeat the look-up, so each API process
keeps the last few bases (and meshes) here, keyed by the mesh's geometry hash and
operator; the mix is then only the reconstruction of
:class:`lineup.spectral.mixing.Remixer`.

The byte cap counts what the process holds on its own heap: a mapped basis's
eigenvectors are file-backed pages the kernel can drop and re-read, so only its
eigenvalues and mass count.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Any

from lineup.mesh import Mesh
from lineup.mesh_cache import MeshCache
from lineup.spectral import multilevel
from lineup.spectral.basis import Basis
from lineup.spectral.cache import BasisCache, is_mapped
from lineup.spectral.mixing import Remixer
from lineup.store import ArtifactStore

#: Bytes of decoded bases one process keeps at most (a 6k-vertex car with 3000 modes is
#: 74 MB of float32 eigenvectors; with 300 modes 7 MB). Mapped eigenvectors do not count.
DEFAULT_MAX_BYTES = 512 * 1024 * 1024


def _nbytes(value: Any) -> int:
    if isinstance(value, Basis):
        heap = 0 if is_mapped(value) else value.eigenvectors.nbytes
        return int(heap + value.mass.nbytes + value.eigenvalues.nbytes)
    if isinstance(value, Mesh):
        return int(value.vertices.nbytes + value.faces.nbytes)
    return 0


class _LRU:
    """Least-recently-used map capped by entry count and by total bytes."""

    def __init__(self, capacity: int, max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        self.capacity = max(1, int(capacity))
        self.max_bytes = int(max_bytes)
        self.bytes = 0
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
            if key in self._d:
                self.bytes -= _nbytes(self._d.pop(key))
            self._d[key] = value
            self.bytes += _nbytes(value)
            # always keep the newest entry, even if it alone is over the byte cap
            while len(self._d) > 1 and (len(self._d) > self.capacity
                                        or self.bytes > self.max_bytes):
                _, old = self._d.popitem(last=False)
                self.bytes -= _nbytes(old)

    def __len__(self) -> int:
        return len(self._d)


class PreviewCache:
    """Decoded meshes and bases, most recently used kept."""

    def __init__(
        self, store: ArtifactStore, bases: int = 32,
        max_bytes: int = DEFAULT_MAX_BYTES,
    ) -> None:
        self.store = store
        self.basis_cache = BasisCache(store)
        self._bases = _LRU(bases, max_bytes)
        # a budget of its own, as large: a 1.56M-vertex car is 112 MB decoded, and a
        # preview reads two (content and style) per request; at a quarter of it
        # (128 MB) every request re-read both from the store (~0.5 s). The workers'
        # mesh cache (a family's shared faces counted once; a prototype's mapped copy
        # mapped, not decoded); no store check per hit: the route has resolved the
        # meshes' records just before
        self._meshes = MeshCache(max_bytes, verify=False, mapped=True)
        # content/style pairs with their projections done (a slider drag is one pair)
        self._remixers = _LRU(64)
        self._levels = _LRU(16)
        self.hits = 0
        self.misses = 0

    def mesh(self, key: str) -> Mesh:
        """The parsed mesh under a store key (KeyError if absent)."""
        return self._meshes.get(self.store, key)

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

    def remixer(self, content: Mesh, content_basis: Basis, style: Mesh, style_basis: Basis,
                prolongation: Any = None, fine: tuple[Mesh, Mesh] | None = None) -> Remixer:
        """A :class:`~lineup.spectral.mixing.Remixer` of the pair: the spectral
        coefficients of both meshes are computed once, so each new set of weights costs
        only the reconstruction (and, for a coarse level, one sparse prolongation; a
        band to the top adds the ``fine`` meshes' detail)."""
        fine_ids = tuple(m.geometry_hash for m in fine) if fine is not None else None
        slot = (content.geometry_hash, content_basis.key, content_basis.k,
                style.geometry_hash, style_basis.key, style_basis.k, prolongation is not None,
                fine_ids)
        rm = self._remixers.get(slot)
        if rm is None:
            rm = Remixer(content_basis, content.vertices, style_basis, style.vertices,
                         prolongation=prolongation,
                         fine=(fine[0].vertices, fine[1].vertices) if fine is not None else None)
            self._remixers.put(slot, rm)
        return rm

    def level(self, mesh: Mesh, weights: Any, n_modes: int) -> multilevel.Level | None:
        """The coarse level a large mix of ``mesh`` runs on (memoised: the
        detection reads every face, ~1 s at 1.6M vertices; a decimated level is read from
        the basis cache, where the worker that prepared the family stored it).
        ``None`` also where the mix wants a decimated level that is not stored yet
        (:func:`lineup.spectral.multilevel.wants_level` tells the two apart)."""
        slot = ("level", mesh.topology_id, n_modes, multilevel.head_top(weights, n_modes))
        hit = self._levels.get(slot)
        if hit is None:
            # read only: a decimated level is built by the job that prepares the family,
            # never inside a request (seconds to minutes at 10^5..10^6 vertices)
            hit = (multilevel.level_for(mesh, weights, n_modes, self.basis_cache, build=False),)
            if hit[0] is not None or not multilevel.wants_level(mesh, weights, n_modes):
                self._levels.put(slot, hit)  # "not stored yet" is asked again next time
        return hit[0]
