"""lineup.mesh_cache: decoded meshes between jobs, bounded, never a deleted one."""

from __future__ import annotations

import numpy as np
import pytest

from lineup import cars
from lineup.mesh_cache import MeshCache
from lineup.store import LocalStore, put_mesh


@pytest.fixture
def stored(tmp_path):
    store = LocalStore(tmp_path)
    family = cars.prototype_family()
    return store, {name: put_mesh(store, m) for name, m in family.items()}, family


def test_a_second_read_is_the_same_mesh_and_equal_to_the_stored_one(stored):
    store, keys, family = stored
    cache = MeshCache(1 << 30)
    first = cache.get(store, keys["sedan"])
    assert cache.get(store, keys["sedan"]) is first
    assert (cache.hits, cache.misses) == (1, 1)
    np.testing.assert_array_equal(first.vertices, family["sedan"].vertices)
    np.testing.assert_array_equal(first.faces, family["sedan"].faces)


def test_shared_faces_count_once_and_the_oldest_goes_first(stored):
    """The family's meshes share one decoded face array: holding all of them costs
    their vertices plus one face array. Under a bound for two meshes the least
    recently used goes."""
    store, keys, _ = stored
    whole = MeshCache(1 << 30)
    meshes = [whole.get(store, k) for k in keys.values()]
    assert all(m.faces is meshes[0].faces for m in meshes)
    assert whole.nbytes == sum(m.vertices.nbytes for m in meshes) + meshes[0].faces.nbytes
    two = meshes[0].faces.nbytes + 2 * meshes[0].vertices.nbytes
    small = MeshCache(two)
    names = list(keys)
    a, _b = small.get(store, keys[names[0]]), small.get(store, keys[names[1]])
    small.get(store, keys[names[0]])  # a is the most recent now
    small.get(store, keys[names[2]])  # b goes
    assert small.nbytes <= two
    assert small.get(store, keys[names[0]]) is a
    misses = small.misses
    small.get(store, keys[names[1]])
    assert small.misses == misses + 1


def test_a_deleted_mesh_is_not_served_and_zero_keeps_nothing(stored):
    store, keys, _ = stored
    cache = MeshCache(1 << 30)
    cache.get(store, keys["suv"])
    store.delete(keys["suv"])
    with pytest.raises(KeyError):
        cache.get(store, keys["suv"])
    with pytest.raises(KeyError):
        cache.get(store, keys["suv"])
    none = MeshCache(0)
    one = none.get(store, keys["van"])
    assert none.get(store, keys["van"]) is not one and none.nbytes == 0


def test_without_verification_a_hit_does_not_ask_the_store(stored):
    """verify=False (the API's preview, which has just resolved the mesh's record):
    a hit is the kept mesh without a store round trip, even once the blob is gone."""
    store, keys, _ = stored
    cache = MeshCache(1 << 30, verify=False)
    kept = cache.get(store, keys["suv"])
    store.delete(keys["suv"])
    assert cache.get(store, keys["suv"]) is kept
