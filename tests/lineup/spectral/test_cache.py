"""BasisCache: keys, hits/misses, truncation, float32 storage error, back ends,
the memory-mapped layout (read-only, bit-identical, old entries, atomic replacement)."""

from __future__ import annotations

import io
import sys
import uuid
from dataclasses import replace

import numpy as np
import pytest

from lineup.mesh import Mesh
from lineup.spectral import BasisCache, MixWeights, Remixer, project, reconstruct
from lineup.spectral import cache as cache_mod
from lineup.spectral.cache import (
    decode_basis,
    encode_basis,
    encode_basis_npz,
    is_mapped,
    map_basis,
)
from lineup.spectral.lineup import style_lineup
from lineup.spectral.mixing import band_part, lowpass, mix_from_bases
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
    assert keys == [f"bases/{first.key}.npy"]
    # a local store maps the file: the miss's answer and the hit's are both maps
    assert is_mapped(first) and is_mapped(again)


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
    cache.store.put_bytes(f"bases/{b.key}.npy", b"not a basis")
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
    # a remote store has no file to map: a decoded, still read-only array
    assert store.local_path(f"bases/{b.key}.npy") is None
    assert not is_mapped(hit) and not is_mapped(b)
    assert not hit.eigenvectors.flags.writeable and not b.eigenvectors.flags.writeable


def test_meta_records(cache: BasisCache) -> None:
    assert cache.get_meta("x") is None
    cache.put_meta("x", {"lmax": 2.5})
    assert cache.get_meta("x") == {"lmax": 2.5}


def test_directory_argument(tmp_path, knight: Mesh) -> None:
    c = BasisCache(tmp_path / "cachedir")
    c.get_or_compute(knight, 4)
    assert any((tmp_path / "cachedir" / "bases").iterdir())


# ------------------------------------------------------------ the memory-mapped layout

W_KNIGHT = MixWeights(content_band=(0, 20), style_band=(20, 200), ramp=4)


def test_mapped_hit_is_a_readonly_memmap_and_orthonormal(cache: BasisCache, knight: Mesh) -> None:
    """``E^T M E = I`` to float32 precision straight from the mapping, which is
    read-only: any write into a cached basis raises instead of corrupting the file."""
    cache.get_or_compute(knight, 40)
    b = cache.get(knight, 40)
    assert b is not None and isinstance(b.eigenvectors, np.memmap)
    assert b.eigenvectors.dtype == np.float32 and b.eigenvectors.flags.c_contiguous
    E = b.eigenvectors
    gram = np.abs(E.T @ (b.mass[:, None] * E) - np.eye(b.k)).max()
    # float32 storage perturbs each unit M-norm column by ~2^-24 relative per entry;
    # inner products of n terms move by ~sqrt(n) of that (same bound as the decoded copy)
    assert gram < 10 * np.sqrt(knight.n_vertices) * 2.0**-24
    for arr in (b.eigenvectors, b.eigenvalues, b.mass, b.truncated(10).eigenvectors):
        assert not arr.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 0.0
    # products of a memmap are plain float64 arrays, not maps
    C = project(b, knight.vertices)
    assert type(C) is np.ndarray and C.dtype == np.float64


def test_mapped_and_decoded_give_bit_identical_mixes(tmp_path, knight: Mesh, family) -> None:
    """The same stored entry, mapped or decoded (mmap=False / a remote download),
    gives the same bits in every consumer: projection, reconstruction, low-pass,
    band parts, Eq. 12 from bases, the real-time Remixer, a whole line-up."""
    store = LocalStore(tmp_path)
    mapped, decoded = BasisCache(store), BasisCache(store, mmap=False)
    style = family["proto1"]
    k = W_KNIGHT.style(knight.n_vertices).k  # 200 + the ramp
    for m in (knight, style):
        mapped.get_or_compute(m, k)
    bm, bd = mapped.get(knight, k), decoded.get(knight, k)
    sm, sd = mapped.get(style, k), decoded.get(style, k)
    assert bm is not None and bd is not None and sm is not None and sd is not None
    assert is_mapped(bm) and not is_mapped(bd)
    assert bd.eigenvectors.dtype == np.float32
    same = np.testing.assert_array_equal
    same(project(bm, knight.vertices), project(bd, knight.vertices))
    C = project(bd, knight.vertices)
    same(reconstruct(bm, C), reconstruct(bd, C))
    same(lowpass(bm, knight.vertices, 50), lowpass(bd, knight.vertices, 50))
    ws = W_KNIGHT.style(knight.n_vertices)
    same(band_part(bm, style.vertices, ws), band_part(bd, style.vertices, ws))
    same(
        mix_from_bases(bm, knight.vertices, sm, style.vertices, W_KNIGHT),
        mix_from_bases(bd, knight.vertices, sd, style.vertices, W_KNIGHT),
    )
    rm = Remixer(bm, knight.vertices, sm, style.vertices)
    rd = Remixer(bd, knight.vertices, sd, style.vertices)
    for g in (0.5, 1.0, 2.0):
        same(rm.mix(MixWeights(style_gain=g)), rd.mix(MixWeights(style_gain=g)))
    # the line-up reads every basis from the cache: mapped vs decoded, same bits
    a = style_lineup(knight, family, W_KNIGHT, route="exact", cache=mapped)
    b = style_lineup(knight, family, W_KNIGHT, route="exact", cache=decoded)
    for x, y in zip(a, b, strict=True):
        same(x.mesh.vertices, y.mesh.vertices)
    # and the mapped answers equal a fresh float64 solve to float32 storage precision
    b64 = replace(bm, eigenvectors=np.array(bm.eigenvectors, dtype=np.float64))
    V64 = lowpass(b64, knight.vertices, 50)
    assert np.abs(V64 - lowpass(bm, knight.vertices, 50)).max() < 1e-5 * knight.diagonal


def test_writer_blocks_equal_one_cast(knight_full, monkeypatch) -> None:
    """``write_basis`` converts in row blocks; the blocks' float32 rounding is the
    rounding of one ``astype`` (each entry is rounded on its own)."""
    monkeypatch.setattr(cache_mod, "_WRITE_BLOCK_BYTES", 4 * knight_full.k * 7)  # 7 rows
    buf = io.BytesIO()
    written = cache_mod.write_basis(knight_full, buf)
    assert written == len(buf.getvalue()) == len(encode_basis(knight_full))
    b = decode_basis(buf.getvalue())
    np.testing.assert_array_equal(b.eigenvectors, knight_full.eigenvectors.astype(np.float32))
    # the file is a plain .npy of the eigenvectors for any numpy tool (trailer ignored)
    np.testing.assert_array_equal(np.load(io.BytesIO(encode_basis(knight_full))), b.eigenvectors)


def test_old_npz_entry_is_still_read(cache: BasisCache, knight: Mesh) -> None:
    """An entry of the layout before the mapped one (``.npz``) is a hit (decoded,
    read-only); a mapped entry of the same key wins over it; a torn one is a miss."""
    b = cache.get_or_compute(knight, 12)
    ref = np.array(b.eigenvectors)
    cache.store.delete(f"bases/{b.key}.npy")
    cache.store.put_bytes(f"bases/{b.key}.npz", encode_basis_npz(b))
    old = cache.get(knight, 12)
    assert old is not None and not is_mapped(old) and not old.eigenvectors.flags.writeable
    np.testing.assert_array_equal(old.eigenvectors, ref)
    np.testing.assert_array_equal(old.mass, b.mass)
    small = cache.get(knight, 5)  # served truncated by the old entry too
    assert small is not None and small.k == 5
    cache.put(old)  # both layouts present: the mapped one is read
    assert is_mapped(cache.get(knight, 12))
    assert is_mapped(cache.get(knight, 5))
    # a torn mapped file (a crash mid-copy by hand; the store itself renames whole files)
    path = cache.store.local_path(f"bases/{b.key}.npy")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="torn"):
        map_basis(path)
    got = cache.get(knight, 12)  # falls back to the old .npz entry, no crash
    assert got is not None and not is_mapped(got)
    cache.store.delete(f"bases/{b.key}.npz")
    assert cache.get(knight, 12) is None


@pytest.mark.skipif(sys.platform != "linux", reason="POSIX unlink/rename semantics")
def test_mapping_survives_replacement_and_deletion(cache: BasisCache, knight: Mesh) -> None:
    """A process that mapped an entry keeps complete, unchanged contents when another
    replaces it (rename of a new file over the name) or deletes it: the mapping holds
    the old inode, which lives until the last mapping is closed."""
    b = cache.get_or_compute(knight, 12)
    held = cache.get(knight, 12)
    assert held is not None and is_mapped(held)
    before = np.array(held.eigenvectors)
    fake = replace(b, eigenvectors=-np.array(b.eigenvectors))
    cache.put(fake)  # a new file renamed over the name
    np.testing.assert_array_equal(held.eigenvectors, before)
    np.testing.assert_array_equal(cache.get(knight, 12).eigenvectors, -before)
    cache.store.delete(f"bases/{b.key}.npy")
    assert cache.store.local_path(f"bases/{b.key}.npy") is None
    np.testing.assert_array_equal(held.eigenvectors, before)
    assert cache.get(knight, 12) is None


def test_open_write_is_atomic(tmp_path) -> None:
    """Nothing is stored when the writer fails, and no temporary file is left."""
    for store in (LocalStore(tmp_path), FsspecStore(f"memory://lineup-ow-{uuid.uuid4().hex}")):
        with store.open_write("a/x.bin") as fh:
            fh.write(b"one ")
            fh.write(b"two")
        assert store.get_bytes("a/x.bin") == b"one two"
        with pytest.raises(RuntimeError), store.open_write("a/x.bin") as fh:
            fh.write(b"half")
            raise RuntimeError("writer died")
        assert store.get_bytes("a/x.bin") == b"one two"
        assert list(store.list("a/")) == ["a/x.bin"]
    assert not list(tmp_path.rglob(".tmp-*"))


def _is_mmap_view(a: np.ndarray) -> bool:
    import mmap

    base = a
    while isinstance(base, np.ndarray):
        base = base.base
    # np.frombuffer of a mapping: the array's base is a memoryview of it
    return isinstance(base.obj if isinstance(base, memoryview) else base, mmap.mmap)


def test_mapped_arrays_round_trip(tmp_path) -> None:
    """put_mapped / get_mapped: every array back with its dtype, shape and bytes (a 0-d
    and an empty one too), read-only, 64-byte aligned and a view of one mapping on a
    local store; decoded views of the download on a remote one."""
    rng = np.random.default_rng(3)
    arrays = {"f8": rng.standard_normal((7, 3)), "i4": np.arange(13, dtype=np.int32),
              "scalar": np.array(5, dtype=np.int64), "empty": np.zeros((0, 3), np.int64),
              "u1": np.array([1, 2, 3], dtype=np.uint8), "last": np.arange(3.0)}
    stores = (LocalStore(tmp_path), FsspecStore(f"memory://lineup-test-{uuid.uuid4().hex}"))
    for store, mapped in zip(stores, (True, False), strict=True):
        cache = BasisCache(store)
        assert cache.get_mapped("x") is None
        cache.put_mapped("x", arrays)
        got = cache.get_mapped("x")
        assert got is not None and got.keys() == arrays.keys()
        for name, a in arrays.items():
            b = got[name]
            assert b.dtype == a.dtype and b.shape == a.shape and b.tobytes() == a.tobytes()
            assert not b.flags.writeable
            if mapped and b.size:
                assert _is_mmap_view(b) and b.ctypes.data % 64 == 0
            elif b.size:
                assert not _is_mmap_view(b)


def test_mapped_arrays_torn_or_foreign_is_a_miss(cache: BasisCache) -> None:
    from lineup.spectral.mapped_arrays import encode_arrays

    blob = encode_arrays({"a": np.arange(100.0), "b": np.arange(5, dtype=np.int32)})
    key = "bases/meta/x-v" + str(cache_mod.CODE_VERSION) + ".arrays"
    for bad in (blob[:-1], blob[:100], blob[:10], b"", b"not an array file at all......",
                blob[:24] + b"x" * (len(blob) - 24)):
        cache.store.put_bytes(key, bad)
        assert cache.get_mapped("x") is None
    cache.store.put_bytes(key, blob)
    assert cache.get_mapped("x") is not None
