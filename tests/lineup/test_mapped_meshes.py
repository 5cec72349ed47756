"""lineup.mapped_meshes: a prototype's mapped copy beside its blob -- the decoded mesh
bit for bit, memory-mapped, one face array per family, never without its blob."""

from __future__ import annotations

import mmap

import numpy as np
import pytest

from lineup import cars, mapped_meshes
from lineup.mesh import Mesh
from lineup.mesh_cache import MeshCache
from lineup.spectral.cache import BasisCache
from lineup.store import LocalStore, get_mesh, put_mesh
from lineup.surface import Surface, with_surface


@pytest.fixture
def family(tmp_path, monkeypatch):
    """The built-in family stored as blobs, with the copy threshold below its size."""
    monkeypatch.setattr(mapped_meshes, "MAPPED_MIN_VERTICES", 1000)
    store = LocalStore(tmp_path)
    meshes = cars.prototype_family()
    keys = {name: put_mesh(store, m) for name, m in meshes.items()}
    return store, keys


def _mapped(a: np.ndarray) -> bool:
    """Whether the array's memory is a mapping (its bases end in an mmap)."""
    base = a
    while base is not None and not isinstance(base, mmap.mmap):
        base = base.obj if isinstance(base, memoryview) else getattr(base, "base", None)
    return isinstance(base, mmap.mmap)


def test_the_copy_is_the_decoded_mesh_bit_for_bit_and_mapped(family) -> None:
    store, keys = family
    cache = BasisCache(store)
    for name, key in keys.items():
        decoded = get_mesh(store, key)
        assert mapped_meshes.put_mapped_mesh(cache, decoded.with_vertices(
            decoded.vertices, name), key)
    meshes = {}
    for name, key in keys.items():
        got = mapped_meshes.get_mapped_mesh(cache, key)
        assert got is not None and got.name == name
        decoded = get_mesh(store, key)
        assert np.array_equal(got.vertices, decoded.vertices)
        assert np.array_equal(got.faces, decoded.faces)
        assert _mapped(got.vertices) and _mapped(got.faces)
        # the hashes it was given are the ones its arrays have (recomputed from copies)
        fresh = Mesh(np.array(got.vertices), np.array(got.faces))
        assert (got.topology_id, got.geometry_hash) == (fresh.topology_id,
                                                        fresh.geometry_hash)
        assert key == f"meshes/{got.geometry_hash}.npz"
        meshes[name] = got
    first = next(iter(meshes.values()))
    assert all(m.faces is first.faces for m in meshes.values())  # one array per family


def test_the_mesh_cache_maps_the_copies_counts_the_faces_once_and_needs_the_blob(
        family) -> None:
    store, keys = family
    cache = BasisCache(store)
    for key in keys.values():
        mapped_meshes.put_mapped_mesh(cache, get_mesh(store, key), key)
    held = MeshCache(1 << 30, mapped=True)
    meshes = [held.get(store, k) for k in keys.values()]
    assert all(_mapped(m.vertices) for m in meshes)
    assert held.nbytes == sum(m.vertices.nbytes for m in meshes) + meshes[0].faces.nbytes
    # the blob is the truth: gone, the copy is never served (by a cache that had not
    # read it yet, too)
    gone = next(iter(keys.values()))
    store.delete(gone)
    for reader in (held, MeshCache(1 << 30, mapped=True)):
        with pytest.raises(KeyError):
            reader.get(store, gone)


def test_only_large_plain_meshes_get_a_copy_and_a_torn_one_is_a_miss(family, tmp_path
                                                                       ) -> None:
    store, keys = family
    cache = BasisCache(store)
    sedan = get_mesh(store, keys["sedan"])
    worn = with_surface(sedan, Surface(sedan.n_faces, np.zeros((sedan.n_faces, 3, 2),
                                                               np.float32)))
    worn_key = put_mesh(store, worn.with_vertices(worn.vertices * 1.5))
    assert not mapped_meshes.put_mapped_mesh(cache, get_mesh(store, worn_key), worn_key)
    assert mapped_meshes.get_mapped_mesh(cache, worn_key) is None
    assert not mapped_meshes.put_mapped_mesh(cache, sedan, "elsewhere/x.npz")
    # a torn copy (cut short) is a miss, and the cache decodes the blob instead
    key = keys["suv"]
    assert mapped_meshes.put_mapped_mesh(cache, get_mesh(store, key), key)
    name = f"mesh-{mapped_meshes.geometry_hash_of_key(key)}-vertices"
    path = store.local_path(cache._mapped_key(name))
    assert path is not None
    path.write_bytes(path.read_bytes()[:-100])
    assert mapped_meshes.get_mapped_mesh(cache, key) is None
    got = MeshCache(1 << 30, mapped=True).get(store, key)
    assert not _mapped(got.vertices)
    assert np.array_equal(got.vertices, get_mesh(store, key).vertices)


def test_the_threshold_keeps_small_meshes_to_their_blobs(tmp_path) -> None:
    store = LocalStore(tmp_path)
    car = cars.car("sedan")  # 6k vertices: below MAPPED_MIN_VERTICES
    key = put_mesh(store, car)
    assert car.n_vertices < mapped_meshes.MAPPED_MIN_VERTICES
    assert not mapped_meshes.put_mapped_mesh(BasisCache(store), car, key)
