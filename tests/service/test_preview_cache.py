"""The preview LRU: capped by count and bytes, most recently used kept."""

from __future__ import annotations

import numpy as np

from lineup.mesh import Mesh
from service.api.preview_cache import _LRU


def _mesh(n: int) -> Mesh:
    v = np.random.default_rng(n).random((n, 3))
    return Mesh(v, np.array([[0, 1, 2]]), f"m{n}")


def test_lru_evicts_least_recently_used_by_count() -> None:
    lru = _LRU(capacity=2)
    lru.put("a", 1)
    lru.put("b", 2)
    assert lru.get("a") == 1  # a is now the most recent
    lru.put("c", 3)
    assert lru.get("b") is None and lru.get("a") == 1 and lru.get("c") == 3


def test_lru_evicts_by_bytes_and_keeps_the_newest() -> None:
    m = [_mesh(1000), _mesh(1001), _mesh(1002)]
    one = m[0].vertices.nbytes + m[0].faces.nbytes
    lru = _LRU(capacity=10, max_bytes=2 * one + 100)
    for i, x in enumerate(m):
        lru.put(i, x)
    assert lru.get(0) is None and lru.get(1) is m[1] and lru.get(2) is m[2]
    assert lru.bytes == sum(x.vertices.nbytes + x.faces.nbytes for x in m[1:])
    lru.put(1, m[1])  # re-putting does not double-count
    assert lru.bytes == sum(x.vertices.nbytes + x.faces.nbytes for x in m[1:])
    tiny = _LRU(capacity=10, max_bytes=10)
    tiny.put("big", m[0])
    assert tiny.get("big") is m[0]  # over the cap alone, but the newest stays


def test_mapped_bases_count_only_their_heap_bytes(tmp_path) -> None:
    """A memory-mapped basis's eigenvectors are page cache, not heap: the byte cap
    counts its eigenvalues and mass only; a decoded one counts all three arrays."""
    from lineup import cars
    from lineup.spectral import BasisCache
    from lineup.store import LocalStore
    from service.api.preview_cache import _nbytes

    mesh = cars.car("sedan")
    BasisCache(LocalStore(tmp_path)).get_or_compute(mesh, 4, solver="eigsh")
    mapped = BasisCache(LocalStore(tmp_path)).get(mesh, 4)
    decoded = BasisCache(LocalStore(tmp_path), mmap=False).get(mesh, 4)
    assert mapped is not None and decoded is not None
    small = mapped.mass.nbytes + mapped.eigenvalues.nbytes
    assert _nbytes(mapped) == small
    assert _nbytes(decoded) == small + mesh.n_vertices * 4 * 4
