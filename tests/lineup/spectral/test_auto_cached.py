"""Route ``auto`` takes a cached exact basis that covers the style band (issue 22).

The fast route is only for bands no cached basis covers; with a covering basis in the
cache ``auto`` is the exact route (``reason`` ``cached``) without trying the filter.
"""

from __future__ import annotations

import numpy as np
import pytest

from lineup.mesh import Mesh
from lineup.spectral import BasisCache, MixWeights, mix, style_lineup
from lineup.spectral import mixing as mixing_mod
from lineup.store import LocalStore

W = MixWeights(content_band=(0, 25), style_band=(25, 250))


@pytest.fixture
def small_fast_split(monkeypatch: pytest.MonkeyPatch) -> None:
    # a 250-mode band takes the filter (the cars' 3000 of 6146, at the knight's scale)
    monkeypatch.setattr(mixing_mod, "FAST_EXACT_MAX_K", 50)


def _no_filter(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*a: object, **k: object) -> None:
        raise AssertionError("the fast route ran although a cached basis covers the band")

    monkeypatch.setattr(mixing_mod, "style_band_fast", refuse)


@pytest.mark.parametrize("method", ["spectral", "spectral-shared"])
def test_auto_with_a_covering_cached_basis_is_exact(method, knight: Mesh, shapes, tmp_path,
                                                    small_fast_split, monkeypatch) -> None:
    c, s = shapes.smooth_variant(knight, 7, name="content"), knight
    cache = BasisCache(LocalStore(tmp_path))
    exact = mix(c, s, W, method=method, route="exact", cache=cache)  # caches 250 modes
    _no_filter(monkeypatch)
    got, info = mix(c, s, W, method=method, cache=cache, return_info=True)
    assert (info["route"], info["reason"], info["solver"]) == ("exact", "cached", "auto")
    assert info["error_estimate"] == 0.0
    assert np.abs(got - exact).max() <= 1e-10 * c.diagonal


def test_auto_without_a_covering_basis_takes_the_filter(knight: Mesh, shapes, tmp_path,
                                                        small_fast_split) -> None:
    c, s = shapes.smooth_variant(knight, 7, name="content"), knight
    cache = BasisCache(LocalStore(tmp_path))
    cache.get_or_compute(c, 100)  # fewer modes than the band's 250: does not cover it
    _, info = mix(c, s, W, method="spectral-shared", cache=cache, route_tolerance=1.0,
                  return_info=True)
    assert (info["route"], info["reason"]) == ("fast", "estimate")
    # the lookup is no miss: the content band's 25 modes were a hit of the 100
    misses = cache.misses
    mix(c, s, W, method="spectral-shared", cache=cache, route_tolerance=1.0)
    assert cache.misses == misses


def test_fast_and_exact_asked_are_requested(knight: Mesh, shapes, tmp_path,
                                            small_fast_split) -> None:
    c, s = shapes.smooth_variant(knight, 7, name="content"), knight
    cache = BasisCache(LocalStore(tmp_path))
    mix(c, s, W, method="spectral-shared", route="exact", cache=cache)
    _, info = mix(c, s, W, method="spectral-shared", route="fast", cache=cache,
                  return_info=True)
    assert (info["route"], info["reason"]) == ("fast", "requested")  # asked: no shortcut
    _, info = mix(c, s, W, method="spectral-shared", route="exact", cache=cache,
                  return_info=True)
    assert (info["route"], info["reason"]) == ("exact", "requested")


def test_shared_lineup_on_prepared_prototypes_takes_the_cached_bases(
        knight: Mesh, family, tmp_path, small_fast_split, monkeypatch) -> None:
    cache = BasisCache(LocalStore(tmp_path))
    style = family["proto1"]
    protos = {k: v for k, v in family.items() if k != "proto1"} | {"knight": knight}
    exact = style_lineup(style, protos, W, method="spectral-shared", route="exact",
                         cache=cache)
    _no_filter(monkeypatch)
    new_style = style.with_vertices(style.vertices * 1.01, name="unseen")
    got = style_lineup(new_style, protos, W, method="spectral-shared", cache=cache)
    ref = style_lineup(new_style, protos, W, method="spectral-shared", route="exact",
                       cache=cache)
    assert len(got) == len(exact) == 3
    for m, r in zip(got, ref, strict=True):
        assert (m.extras["route"], m.extras["reason"]) == ("exact", "cached")
        assert m.extras["solver"] == "auto"
        assert np.abs(m.mesh.vertices - r.mesh.vertices).max() <= 1e-10 * r.mesh.diagonal
