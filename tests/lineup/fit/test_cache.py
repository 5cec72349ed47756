"""FitCache: the second identical fit is a store read with the same answer."""

from __future__ import annotations

import numpy as np

from lineup import cars
from lineup.fit import synthetic
from lineup.fit.cache import FitCache
from lineup.store import open_store


def test_fit_cache_hits_on_equal_inputs_and_misses_on_other_params(tmp_path) -> None:  # noqa: ANN001
    fam = cars.prototype_family()
    case = synthetic.remesh(cars.car("offroad"), "subdivide,decimate:0.3,shuffle")
    cache = FitCache(open_store(tmp_path))
    prior = list(fam.values())
    first, rep1 = cache.get_or_fit(case.mesh, fam["sedan"], prior)
    again, rep2 = cache.get_or_fit(case.mesh, fam["sedan"], prior, {"up_axis": "auto"})
    assert (cache.hits, cache.misses) == (1, 1)  # explicit defaults hash like no params
    np.testing.assert_array_equal(first.vertices, again.vertices)
    np.testing.assert_array_equal(again.faces, fam["sedan"].faces)
    assert rep1 == rep2
    assert FitCache.key(case.mesh, fam["sedan"], prior, {"unit": "cm"}) != FitCache.key(
        case.mesh, fam["sedan"], prior, None)
    assert FitCache.key(case.mesh, fam["suv"], prior, None) != FitCache.key(
        case.mesh, fam["sedan"], prior, None)
