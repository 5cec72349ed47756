"""BasisCache: keys, hits/misses, truncation, float32 storage error, back ends."""

from __future__ import annotations

import uuid

import numpy as np
import pytest

from lineup.mesh import Mesh
from lineup.spectral import BasisCache, project, reconstruct
from lineup.spectral.cache import decode_basis, encode_basis
from lineup.store import FsspecStore, LocalStore


@pytest.fixture
def cache(tmp_path) -> BasisCache:
    return BasisCache(LocalStore(tmp_path))


def test_miss_compute_hit(cache: BasisCache, knight: Mesh) -> None:
    assert cache.get(knight, 12) is None
    assert cache.stats() == {"hits": 0, "misses": 1}
    first = cache.get_or_compute(knight, 12)
    assert cache.misses == 2 and cache.hits == 0
    again = cache.get_or_compute(knight, 12)
    assert cache.hits == 1
    # the miss returns the stored float32 version: first call and hits are identical
    assert first.eigenvectors.dtype == np.float32
    assert np.array_equal(first.eigenvectors, again.eigenvectors)
    assert np.array_equal(first.eigenvalues, again.eigenvalues)
    assert again.key == first.key and again.topology_id == knight.topology_id
    keys = list(cache.store.list("bases/"))
    assert keys == [f"bases/{first.key}.npz"]


def test_float32_storage_error(knight: Mesh, knight_full) -> None:
    """float32 eigenvectors: rounding 2^-24 relative per entry, i.e. ~1e-7 of the diagonal."""
    b = knight_full
    b32 = decode_basis(encode_basis(b))
    assert b32.eigenvectors.dtype == np.float32 and b32.eigenvalues.dtype == np.float64
    np.testing.assert_array_equal(b32.eigenvalues, b.eigenvalues)
    np.testing.assert_array_equal(b32.mass, b.mass)
    E = b32.eigenvectors.astype(np.float64)
    gram = np.abs(E.T @ (b.mass[:, None] * E) - np.eye(b.k)).max()
    # each column has unit M-norm; rounding perturbs inner products by ~ sqrt(n) eps32
    assert gram < 10 * np.sqrt(knight.n_vertices) * 2.0**-24
    V = reconstruct(b32, project(b32, knight.vertices))
    err = np.abs(V - knight.vertices).max() / knight.diagonal
    assert err < 1e-5
    assert err > 1e-12  # it is float32, not a silent float64 copy
    # and compressed to half the bytes of float64
    assert len(encode_basis(b)) < 0.55 * b.eigenvectors.nbytes + 100_000


def test_larger_basis_serves_smaller_requests(cache: BasisCache, knight: Mesh) -> None:
    big = cache.get_or_compute(knight, 30)
    small = cache.get(knight, 10)
    assert small is not None and small.k == 10
    np.testing.assert_array_equal(small.eigenvectors, big.eigenvectors[:, :10])
    assert cache.get(knight, 31) is None


def test_key_covers_operator_and_geometry(cache: BasisCache, knight: Mesh, shapes) -> None:
    cache.get_or_compute(knight, 8)
    assert cache.get(knight, 8, "cotangent", "barycentric") is None
    assert cache.get(knight, 8, "robust") is None
    assert cache.get(shapes.smooth_variant(knight, 1), 8) is None
    moved = knight.with_vertices(knight.vertices + 1e-9)
    assert cache.get(moved, 8) is None  # any change of positions changes the hash


def test_combinatorial_basis_is_shared_by_the_family(
    cache: BasisCache, knight: Mesh, shapes
) -> None:
    cache.get_or_compute(knight, 8, "combinatorial")
    other = shapes.smooth_variant(knight, 2)
    hit = cache.get(other, 8, "combinatorial")
    assert hit is not None and cache.hits == 1


def test_corrupt_file_is_a_miss(cache: BasisCache, knight: Mesh) -> None:
    b = cache.get_or_compute(knight, 6)
    cache.store.put_bytes(f"bases/{b.key}.npz", b"not an npz")
    assert cache.get(knight, 6) is None
    again = cache.get_or_compute(knight, 6)  # recomputed and rewritten
    assert np.array_equal(again.eigenvectors, b.eigenvectors)


def test_fsspec_memory_store(knight: Mesh) -> None:
    store = FsspecStore(f"memory://lineup-test-{uuid.uuid4().hex}")
    c1 = BasisCache(store)
    b = c1.get_or_compute(knight, 5)
    c2 = BasisCache(store)  # another process would see the same objects
    hit = c2.get(knight, 5)
    assert hit is not None and np.array_equal(hit.eigenvectors, b.eigenvectors)


def test_meta_records(cache: BasisCache) -> None:
    assert cache.get_meta("x") is None
    cache.put_meta("x", {"lmax": 2.5})
    assert cache.get_meta("x") == {"lmax": 2.5}


def test_directory_argument(tmp_path, knight: Mesh) -> None:
    c = BasisCache(tmp_path / "cachedir")
    c.get_or_compute(knight, 4)
    assert any((tmp_path / "cachedir" / "bases").iterdir())
