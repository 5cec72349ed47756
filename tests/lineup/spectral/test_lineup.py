"""style_lineup: members equal single mixes, bases are reused, errors name the ids."""

from __future__ import annotations

import numpy as np
import pytest

from lineup.errors import BandError, TopologyMismatchError
from lineup.mesh import Mesh
from lineup.spectral import BasisCache, MixWeights, mean_mesh, mix, style_lineup
from lineup.spectral import mixing as mixing_mod
from lineup.store import LocalStore

#: the paper's shape of bands, scaled to the 502-vertex knight
W = MixWeights(content_band=(0, 20), style_band=(20, 200), ramp=4)
#: a style band to the top: complement route, 22 eigenvectors per mesh (cheap)
W_TOP = MixWeights(content_band=(0, 20), style_band=(20, None), ramp=4)


@pytest.fixture
def cache(tmp_path) -> BasisCache:
    return BasisCache(LocalStore(tmp_path))


def test_members_equal_single_mixes(knight: Mesh, family, cache) -> None:
    members = style_lineup(knight, family, W, cache=cache)
    assert [m.name for m in members] == list(family)
    for m in members:
        proto = family[m.name]
        expect = mix(proto, knight, W)
        assert np.abs(m.mesh.vertices - expect).max() < 1e-5 * proto.diagonal  # float32 cache
        assert np.array_equal(m.mesh.faces, proto.faces)
        assert m.source_mesh is proto
        assert m.extras["method"] == "spectral"
        assert m.extras["prototype"]["geometry_hash"] == proto.geometry_hash
        assert m.extras["style"]["geometry_hash"] == knight.geometry_hash
        assert m.extras["weights"]["style_band"] == [20, 200]


def test_prototype_bases_are_computed_once(knight: Mesh, family, cache, shapes) -> None:
    style_lineup(knight, family, W_TOP, cache=cache)
    misses = cache.misses
    assert misses == len(family) + 1  # each prototype and the style, once
    new_style = shapes.smooth_variant(knight, 99, amount=0.02)
    style_lineup(new_style, family, W_TOP, cache=cache)
    assert cache.misses == misses + 1  # only the unseen style is solved
    assert cache.hits >= len(family)


def test_methods(knight: Mesh, family, cache) -> None:
    mean = style_lineup(knight, family, W_TOP, method="mean")
    for m in mean:
        np.testing.assert_allclose(m.mesh.vertices, mean_mesh(family[m.name], knight))
    shared = style_lineup(knight, family, W_TOP, method="spectral-shared", cache=cache)
    for m in shared:
        expect = mix(family[m.name], knight, W_TOP, method="spectral-shared")
        assert np.abs(m.mesh.vertices - expect).max() < 1e-5 * knight.diagonal
    comb = style_lineup(knight, family, W_TOP, method="spectral-combinatorial", cache=cache)
    for m in comb:
        expect = mix(family[m.name], knight, W_TOP, method="spectral-combinatorial")
        assert np.abs(m.mesh.vertices - expect).max() < 1e-5 * knight.diagonal


def test_fast_lineup_equals_fast_mix(knight: Mesh, family, cache, monkeypatch) -> None:
    monkeypatch.setattr(mixing_mod, "FAST_EXACT_MAX_K", 50)
    members = style_lineup(knight, family, W, route="fast", cache=cache)
    for m in members:
        expect = mix(family[m.name], knight, W, route="fast")
        assert np.abs(m.mesh.vertices - expect).max() < 1e-5 * knight.diagonal
        assert m.extras["solver"] == "fast"


def test_deprecated_route_keywords_still_work(knight: Mesh, family, cache, monkeypatch) -> None:
    """``solver=`` / ``tolerance=`` warn and mean ``route=`` / ``route_tolerance=``;
    the extras name the route tolerance under both keys for one release."""
    monkeypatch.setattr(mixing_mod, "FAST_EXACT_MAX_K", 50)
    new = style_lineup(knight, family, W, route="fast", route_tolerance=0.5, cache=cache)
    with pytest.warns(DeprecationWarning, match="use route="):
        old = style_lineup(knight, family, W, solver="fast", route_tolerance=0.5, cache=cache)
    with pytest.warns(DeprecationWarning, match="use route_tolerance="):
        style_lineup(knight, family, W_TOP, tolerance=0.5, cache=cache)
    for a, b in zip(new, old, strict=True):
        np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
        assert a.extras["route_tolerance"] == a.extras["tolerance"]
        assert a.extras["route_tolerance"] == pytest.approx(
            0.5 * min(p.diagonal for p in family.values()) / family[a.name].diagonal)


def test_topology_mismatch_names_both_ids(knight: Mesh, family, shapes) -> None:
    bad = dict(family)
    ico = shapes.icosahedron()
    bad["ico"] = ico
    with pytest.raises(TopologyMismatchError) as ei:
        style_lineup(knight, bad, W_TOP)
    msg = str(ei.value)
    assert ico.topology_id in msg and knight.topology_id in msg and "'ico'" in msg
    assert ei.value.code == "topology-mismatch"


def test_bad_arguments(knight: Mesh, family) -> None:
    with pytest.raises(BandError):
        style_lineup(knight, {}, W)
    with pytest.raises(BandError):
        style_lineup(knight, family, W, method="neural")  # type: ignore[arg-type]
    with pytest.raises(BandError):
        style_lineup(knight, family, {"style_band": (600, None)})


def test_progress(knight: Mesh, family) -> None:
    seen: list[tuple[float, str]] = []
    style_lineup(knight, family, W, method="mean", progress=lambda f, s: seen.append((f, s)))
    fr = [f for f, _ in seen]
    assert fr == sorted(fr) and fr[-1] == 1.0
    assert any("proto1" in s for _, s in seen)
