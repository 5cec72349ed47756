"""Midpoint subdivision, hierarchy detection, prolongation, and mixing on a coarse level."""

from __future__ import annotations

import numpy as np
import pytest

from lineup.mesh import Mesh
from lineup.spectral import BasisCache, MixWeights, Remixer, compute_basis, style_lineup
from lineup.spectral import multilevel as ml
from lineup.spectral.laplacian import cotangent_stiffness, mass_matrix
from lineup.spectral.mixing import mix
from lineup.store import LocalStore

BANDS = MixWeights(content_band=(0, 20), style_band=(20, 200))


def _edges(F: np.ndarray) -> int:
    return ml.unique_edges(F)[0].shape[0]


def test_subdivide_counts_and_geometry(knight: Mesh) -> None:
    """n' = n + e, m' = 4 m, Euler characteristic and area kept, coarse vertices first."""
    fine = ml.subdivide(knight)
    n, m, e = knight.n_vertices, knight.n_faces, _edges(knight.faces)
    assert fine.n_vertices == n + e and fine.n_faces == 4 * m
    # V - E + F is a topological invariant: 1-to-4 splitting keeps it
    assert fine.n_vertices - _edges(fine.faces) + fine.n_faces == n - e + m
    np.testing.assert_array_equal(fine.vertices[:n], knight.vertices)
    # midpoints of flat triangles: same surface, same area
    a0 = mass_matrix(knight.vertices, knight.faces, "barycentric").sum()
    a1 = mass_matrix(fine.vertices, fine.faces, "barycentric").sum()
    assert a1 == pytest.approx(a0, rel=1e-12)


def test_coarsen_inverts_subdivide(knight: Mesh) -> None:
    fine = ml.subdivide(ml.subdivide(knight))
    lvl = ml.coarsen(fine)
    assert lvl is not None and lvl.coarse.n_vertices == ml.subdivide(knight).n_vertices
    np.testing.assert_array_equal(lvl.coarse.faces, ml.subdivide(knight).faces)
    # P interpolates: coarse positions prolongate to the (midpoint) fine positions
    np.testing.assert_allclose(lvl.prolongate(lvl.coarse.vertices), fine.vertices, atol=0)
    two = ml.coarse_level(fine, knight.n_vertices)
    assert two is not None and two.levels == 2
    np.testing.assert_array_equal(two.coarse.faces, knight.faces)
    assert two.P.shape == (fine.n_vertices, knight.n_vertices)
    np.testing.assert_allclose(two.P.sum(axis=1), 1.0)  # partition of unity


def test_coarsen_rejects_other_layouts(knight: Mesh, shapes) -> None:
    assert ml.coarsen(knight) is None
    assert ml.coarsen(shapes.icosahedron()) is None
    fine = ml.subdivide(knight)
    perm = np.random.default_rng(0).permutation(fine.n_faces)
    assert ml.coarsen(Mesh(fine.vertices, fine.faces[perm])) is None
    # a subdivided mesh is not below the multilevel size: mixed as is
    assert ml.level_for(fine, BANDS, fine.n_vertices) is None


def test_prolongation_is_galerkin_for_the_cotangent_stiffness(knight: Mesh) -> None:
    """P^T L_fine P == L_coarse: the coarse P1 space is nested in the fine one.

    The cotangent matrix is the P1 finite-element stiffness (Pinkall & Polthier), and
    the midpoint interpolation of a coarse hat function *is* that hat function on the
    fine mesh, so the Galerkin projection of the fine stiffness is the coarse one.
    """
    fine = ml.subdivide(knight)
    lvl = ml.coarsen(fine)
    assert lvl is not None
    Lf = cotangent_stiffness(fine.vertices, fine.faces)
    Lc = cotangent_stiffness(knight.vertices, knight.faces)
    G = (lvl.P.T @ Lf @ lvl.P).toarray()
    np.testing.assert_allclose(G, Lc.toarray(), atol=1e-9 * abs(Lc).max())


def test_large_lineup_is_the_prolongated_coarse_lineup(knight: Mesh, family, tmp_path,
                                                       monkeypatch) -> None:
    """Above MULTILEVEL_MIN_N a band-limited line-up runs on the coarse level: P V_c."""
    monkeypatch.setattr(ml, "MULTILEVEL_MIN_N", 1000)
    monkeypatch.setattr(ml, "COARSE_MIN_MODES_RATIO", 2)
    style_c = family["proto1"]
    protos_c = {k: v for k, v in family.items() if k != "proto1"}
    style_f = ml.subdivide(style_c, name="style")
    protos_f = {k: ml.subdivide(v, name=k) for k, v in protos_c.items()}
    cache = BasisCache(LocalStore(tmp_path))
    fine = style_lineup(style_f, protos_f, BANDS, cache=cache)
    coarse = style_lineup(style_c, protos_c, BANDS, cache=cache)
    lvl = ml.coarsen(style_f)
    assert lvl is not None
    for f, c in zip(fine, coarse, strict=True):
        np.testing.assert_array_equal(f.mesh.vertices, lvl.P @ c.mesh.vertices)
        np.testing.assert_array_equal(f.mesh.faces, protos_f[f.name].faces)
        assert f.extras["level"] == {"vertices": knight.n_vertices, "levels_up": 1,
                                       "kind": "subdivision"}
        assert f.extras["prototype"]["geometry_hash"] == protos_f[f.name].geometry_hash
    # the single mix agrees, and a band to the top runs its head on the same level
    one, info = mix(protos_f["proto2"], style_f, BANDS, cache=cache, return_info=True)
    np.testing.assert_array_equal(one, fine[0].mesh.vertices)
    assert info["level"]["vertices"] == knight.n_vertices
    assert "band_to_top" not in info["level"]  # band-limited: P X_c, nothing added
    top = MixWeights(content_band=(0, 20), style_band=(20, None))
    assert ml.level_for(style_f, top, style_f.n_vertices).coarse.n_vertices == knight.n_vertices


TOP = MixWeights(content_band=(0, 20), style_band=(20, None))


@pytest.fixture()
def nested_top(family, monkeypatch):  # noqa: ANN001, ANN201
    """The test family subdivided once and "large" (threshold lowered): its detected
    level is the family itself. The style's midpoints are moved off the coarse
    triangles: fine detail that no coarse level represents (``V - P R V != 0``)."""
    monkeypatch.setattr(ml, "MULTILEVEL_MIN_N", 1000)
    style_c = family["proto1"]
    flat = ml.subdivide(style_c, name="style")
    V = flat.vertices.copy()
    n = style_c.n_vertices
    V[n:] += 0.01 * flat.diagonal * np.random.default_rng(5).standard_normal((len(V) - n, 3))
    style_f = Mesh(V, flat.faces, "style")
    protos_f = {k: ml.subdivide(v, name=k) for k, v in family.items() if k != "proto1"}
    return style_c, style_f, protos_f


@pytest.mark.parametrize("method", ["spectral", "spectral-shared", "spectral-combinatorial"])
def test_band_to_top_is_the_level_low_band_plus_the_fine_detail(nested_top, method) -> None:
    """A band to the top on a large mesh: no fine basis; the result is the lift
    ``P (X_c - t R V_s) + t V_s`` of the level's mix ``X_c`` (multilevel.lift), with
    ``info["level"]["band_to_top"]`` saying why, and the line-up's members agree."""
    style_c, style_f, protos_f = nested_top
    content_f = protos_f["proto2"]
    lvl = ml.coarsen(style_f)
    assert lvl is not None
    out, info = mix(content_f, style_f, TOP, method=method, return_info=True)
    Xc = mix(lvl.restrict(content_f), lvl.restrict(style_f), TOP, method=method)
    expect = lvl.P @ (Xc - lvl.restrict(style_f).vertices) + style_f.vertices
    np.testing.assert_allclose(out, expect, atol=1e-12 * style_f.diagonal)
    assert info["level"]["band_to_top"] == {"low_modes": 20, "high": "fine",
                                            "tails": {"content": 0.0, "style": 1.0}}
    # every fine detail of the style that the level cannot represent is kept exactly
    detail = style_f.vertices - lvl.P @ lvl.restrict(style_f).vertices
    assert np.abs(detail).max() > 1e-3 * style_f.diagonal
    np.testing.assert_allclose(out - lvl.P @ (Xc - lvl.restrict(style_f).vertices)
                               - lvl.P @ lvl.restrict(style_f).vertices, detail,
                               atol=1e-12 * style_f.diagonal)
    members = style_lineup(style_f, protos_f, TOP, method=method)
    np.testing.assert_allclose(members[0].mesh.vertices, out, atol=1e-12 * style_f.diagonal)
    assert members[0].extras["level"] == info["level"]


def test_band_to_top_identities_on_a_level(nested_top) -> None:
    """Complementary bands of a mesh with itself give it back; ``W_s = 1`` everywhere
    with no content gives the style back exactly; route ``exact`` stays on the fine mesh."""
    _, style_f, protos_f = nested_top
    same = mix(style_f, style_f, TOP, method="spectral-shared")
    np.testing.assert_allclose(same, style_f.vertices, atol=1e-12 * style_f.diagonal)
    identity = MixWeights(content_gain=0.0, style_band=(0, None))
    out, info = mix(protos_f["proto2"], style_f, identity, return_info=True)
    np.testing.assert_array_equal(out, style_f.vertices)
    assert info["level"]["band_to_top"]["low_modes"] == 100  # the (zero) content head
    twice = mix(protos_f["proto2"], style_f, identity.model_copy(update={"style_gain": 2.0}))
    np.testing.assert_allclose(twice, 2 * style_f.vertices, atol=1e-12 * style_f.diagonal)
    _, exact = mix(protos_f["proto2"], style_f, TOP, route="exact", return_info=True)
    assert "level" not in exact


def test_remixer_lifts_a_band_to_the_top(nested_top) -> None:
    """The preview's Remixer on the level, given the fine vertices, is the library's mix."""
    style_c, style_f, protos_f = nested_top
    content_f = protos_f["proto2"]
    lvl = ml.coarsen(style_f)
    lc, ls = lvl.restrict(content_f), lvl.restrict(style_f)
    cb, sb = compute_basis(lc, 20), compute_basis(ls, 20)
    r = Remixer(cb, lc.vertices, sb, ls.vertices, prolongation=lvl.P,
                fine=(content_f.vertices, style_f.vertices))
    want = mix(content_f, style_f, TOP)
    np.testing.assert_allclose(r.mix(TOP), want, atol=2e-6 * style_f.diagonal)  # float32 bases
    # band-limited weights through the same Remixer: the prolongated coarse mix
    w = MixWeights(content_band=(0, 10), style_band=(10, 20))
    np.testing.assert_allclose(r.mix(w), mix(content_f, style_f, w), atol=2e-6 * style_f.diagonal)


def test_remixer_prolongates(family) -> None:
    c, s = family["proto1"], family["proto2"]
    fine = ml.subdivide(c)
    lvl = ml.coarsen(fine)
    assert lvl is not None
    cb, sb = compute_basis(c, 20), compute_basis(s, 200)
    plain = Remixer(cb, c.vertices, sb, s.vertices).mix(BANDS)
    up = Remixer(cb, c.vertices, sb, s.vertices, prolongation=lvl.P).mix(BANDS)
    np.testing.assert_allclose(up, lvl.P @ plain, atol=0)


def test_prepare_prototypes_caches_what_the_lineup_reads(family, tmp_path, monkeypatch) -> None:
    """After preparation a line-up computes no prototype basis (only the style's)."""
    from lineup.spectral import mixing
    from lineup.spectral.lineup import prepare_prototypes

    monkeypatch.setattr(mixing, "FAST_EXACT_MAX_K", 50)
    w = MixWeights(content_band=(0, 20), style_band=(20, 250))
    protos = {k: v for k, v in family.items() if k != "proto1"}
    cache = BasisCache(LocalStore(tmp_path))
    prep = prepare_prototypes(protos, w, cache=cache)
    assert prep["k"] == 20 and prep["degree"] is not None
    misses = cache.misses
    members = style_lineup(family["proto1"], protos, w, cache=cache, route_tolerance=1.0)
    assert cache.misses - misses == 1  # the style's own k = 20 basis, nothing else
    # the calibrated degree (stored per topology) is where the style's filter started
    assert members[0].extras["degree"] == prep["degree"]


# --- decimated levels: large families that are not subdivisions ----------------------


def _permuted(m: Mesh, perm: np.ndarray) -> Mesh:
    """``m`` with new vertex ``i`` = old vertex ``perm[i]`` (faces renumbered)."""
    return Mesh(m.vertices[perm], np.argsort(perm)[m.faces], m.name)


@pytest.fixture(scope="module")
def cars_24k() -> dict[str, Mesh]:
    """Three built-in cars subdivided once (24322 vertices): a nested family."""
    from lineup import cars

    return {n: ml.subdivide(cars.car(n), name=n) for n in ("gt", "compact", "van")}


@pytest.fixture(scope="module")
def perm_24k(cars_24k: dict[str, Mesh]) -> np.ndarray:
    return np.random.default_rng(13).permutation(cars_24k["gt"].n_vertices)


@pytest.fixture()
def fresh_memo(monkeypatch) -> None:
    """A fresh in-process level memo (what a new worker process starts with)."""
    from collections import OrderedDict

    monkeypatch.setattr(ml, "_MEMO", OrderedDict())


def test_decimated_level_transfer_identities(cars_24k, perm_24k, fresh_memo) -> None:
    """P and R rows are partitions of unity; ``R P`` reproduces the coarse vertices and
    ``P R`` the fine surface to the level's reported fit error; the coarse mesh is clean."""
    from lineup.spectral import decimation

    fine = _permuted(cars_24k["gt"], perm_24k)
    assert ml.coarsen(fine) is None  # not a detected subdivision
    lvl = ml.level_for(fine, MixWeights(), fine.n_vertices)
    assert lvl is not None and lvl.kind == "decimated" and lvl.R is not None
    nc = lvl.coarse.n_vertices
    assert abs(nc - 6000) < 300  # about COARSE_MIN_MODES_RATIO x 3000
    assert lvl.P.shape == (fine.n_vertices, nc) and lvl.R.shape == (nc, fine.n_vertices)
    for M in (lvl.P, lvl.R):
        np.testing.assert_allclose(np.asarray(M.sum(axis=1)).ravel(), 1.0, atol=1e-12)
        assert M.min() >= 0.0 and np.diff(M.indptr).max() <= 3
    diag = fine.diagonal
    eps = lvl.error["max"] * diag
    # coarse = R V, and (P V_c)_i is within dist_i <= eps of V_i, so every row of R
    # (weights summing to 1) moves by at most eps: |R P V_c - V_c| <= eps
    Vc = lvl.coarse.vertices
    np.testing.assert_allclose(lvl.restrict(fine).vertices, Vc, atol=0)
    back = lvl.R @ lvl.prolongate(Vc)
    assert np.linalg.norm(back - Vc, axis=1).max() <= eps * (1 + 1e-9)
    # P R V is the closest point on the coarse surface: exactly the reported error
    d = np.linalg.norm(lvl.prolongate(lvl.restrict(fine).vertices) - fine.vertices, axis=1)
    assert d.max() == pytest.approx(eps, rel=1e-9)
    assert lvl.error["max"] < 0.02 and lvl.error["rms"] < 0.1 * 0.02
    # clean: one closed manifold of the fine surface's genus, no slivers
    F = lvl.coarse.faces
    _, counts = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]),
                                  axis=1), axis=0, return_counts=True)
    assert set(counts) == {2}
    chi = lambda m: m.n_vertices - ml.unique_edges(m.faces)[0].shape[0] + m.n_faces  # noqa: E731
    assert chi(lvl.coarse) == chi(fine)
    assert decimation.triangle_angles(Vc, F).min() > 1.0
    assert np.isfinite(cotangent_stiffness(Vc, F).data).all()
    # deterministic: the same mesh decimates to the same bytes
    one, two = (ml.encode_level(ml.build_decimated_level(fine, 6000)) for _ in range(2))
    assert all(one[k].tobytes() == two[k].tobytes() for k in one)


@pytest.mark.slow
def test_decimated_lineup_matches_the_subdivision_route(cars_24k, perm_24k, tmp_path,
                                                        fresh_memo, monkeypatch) -> None:
    """A permuted subdivided family (decimated level) gives nearly the line-up of the
    same family un-permuted (its detected 6082-vertex base), reported as such.

    Both results are P1 interpolants, on two ~7000-vertex meshes, of one mix of the same
    surfaces. The subdivision base reproduces the fine surface exactly (midpoints of
    flat triangles), the decimated level to ``eps = error["max"]`` (RMS
    ``error["rms"]``). With a smooth filter -- a raised-cosine ramp 60 modes wide,
    far wider than the mode spacing, and the bands resolved by 33 vertices per mode
    (``COARSE_MIN_MODES_RATIO = 33``) -- the mix is a smooth function of the surface,
    so the positions each level mixes, at most ~eps apart, move it by about that (an
    M-orthogonal projection does not grow a perturbation), and the two prolongations
    differ by the interpolation gap, at most ~eps again: ``2 eps``, checked with a
    margin as ``3 eps`` (max) and ``3 rms`` (RMS). A *hard* cut is not bounded by the
    geometry: which of two near-degenerate modes at the cut each level keeps moves
    the answer by their energy (docs/spectral.md, "Families that are not
    subdivisions").
    """
    from lineup.spectral.lineup import prepare_prototypes

    monkeypatch.setattr(ml, "COARSE_MIN_MODES_RATIO", 33)  # 33 x (150 + 60 / 2) <= 6082
    w = MixWeights(content_band=(0, 30), style_band=(30, 150), ramp=60)
    style = _permuted(cars_24k["gt"], perm_24k)
    protos = {n: _permuted(cars_24k[n], perm_24k) for n in ("compact", "van")}
    cache = BasisCache(LocalStore(tmp_path / "perm"))
    prep = prepare_prototypes(protos, w, cache=cache)
    got = style_lineup(style, protos, w, cache=cache)
    lvl = ml.level_for(style, w, style.n_vertices, cache)
    assert lvl is not None and prep["level_vertices"] == lvl.coarse.n_vertices
    nested = {n: cars_24k[n] for n in protos}
    ref = style_lineup(cars_24k["gt"], nested, w, cache=BasisCache(LocalStore(tmp_path / "sub")))
    assert ref[0].extras["level"]["kind"] == "subdivision"
    for g, r in zip(got, ref, strict=True):
        assert g.extras["level"] == lvl.summary()
        assert g.extras["level"]["kind"] == "decimated" and g.extras["level"]["levels_up"] == 1
        np.testing.assert_array_equal(g.mesh.faces, protos[g.name].faces)
        d = np.linalg.norm(g.mesh.vertices - r.mesh.vertices[perm_24k], axis=1) / r.mesh.diagonal
        assert d.max() <= 3 * lvl.error["max"]
        assert np.sqrt(np.mean(d**2)) <= 3 * lvl.error["rms"]
    # the single mix takes the same level and agrees with the line-up's member
    one, info = mix(protos["compact"], style, w, cache=cache, return_info=True)
    assert info["level"] == lvl.summary()
    np.testing.assert_allclose(one, got[0].mesh.vertices, atol=1e-9 * style.diagonal)


def test_decimated_level_is_shared_through_the_cache(cars_24k, perm_24k, tmp_path,
                                                     monkeypatch) -> None:
    """The level is keyed by the connectivity and stored: a second process (fresh memo)
    asking with *another member's* geometry reads the same level back, byte for byte;
    without the cache it would decimate that member instead and get another level."""
    from collections import OrderedDict

    a = _permuted(cars_24k["gt"], perm_24k)
    b = _permuted(cars_24k["van"], perm_24k)
    cache = BasisCache(LocalStore(tmp_path))
    monkeypatch.setattr(ml, "_MEMO", OrderedDict())
    first = ml.level_for(a, MixWeights(), a.n_vertices, cache)
    stored = [k for k in cache.store.list("bases/meta/") if "level-" in k]
    assert len(stored) == 1 and a.topology_id in stored[0]
    blob = cache.store.get_bytes(stored[0])
    monkeypatch.setattr(ml, "_MEMO", OrderedDict())
    built = []
    monkeypatch.setattr(ml, "build_decimated_level",
                        lambda *args, **kw: built.append(1))  # must not be called
    second = ml.level_for(b, MixWeights(), b.n_vertices, BasisCache(LocalStore(tmp_path)))
    assert not built and first is not second
    assert cache.store.get_bytes(stored[0]) == blob  # read, not rewritten
    ea, eb = ml.encode_level(first), ml.encode_level(second)
    assert ea.keys() == eb.keys()
    assert all(ea[k].tobytes() == eb[k].tobytes() and ea[k].dtype == eb[k].dtype for k in ea)
    for x, y in ((first.P, second.P), (first.R, second.R)):
        for attr in ("data", "indices", "indptr"):
            assert getattr(x, attr).tobytes() == getattr(y, attr).tobytes()
    np.testing.assert_array_equal(first.coarse.vertices, second.coarse.vertices)
    np.testing.assert_array_equal(first.coarse.faces, second.coarse.faces)
    # restricting another member uses the shared level: its own positions, R @ V_b
    np.testing.assert_array_equal(second.restrict(b).vertices, first.R @ b.vertices)
    monkeypatch.undo()
    monkeypatch.setattr(ml, "_MEMO", OrderedDict())
    other = ml.level_for(b, MixWeights(), b.n_vertices)  # no cache: decimates b itself
    assert other is not None and not np.array_equal(other.coarse.vertices,
                                                    first.coarse.vertices)


def test_subdivision_of_a_large_non_nested_mesh_decimates_its_base(cars_24k, perm_24k,
                                                                   fresh_memo) -> None:
    """A detected hierarchy whose coarsest level is still large is decimated further:
    P = P_sub P_dec, R = R_dec after the injection."""
    base = _permuted(cars_24k["gt"], perm_24k)
    fine = ml.subdivide(base)
    lvl = ml.level_for(fine, MixWeights(), fine.n_vertices)
    dec = ml.level_for(base, MixWeights(), base.n_vertices)
    assert lvl is not None and dec is not None
    assert lvl.kind == "decimated" and lvl.levels == 2
    assert lvl.coarse.n_vertices == dec.coarse.n_vertices
    sub = ml.coarsen(fine)
    assert sub is not None
    np.testing.assert_array_equal(lvl.restrict(fine).vertices, dec.restrict(base).vertices)
    assert abs(lvl.P - sub.P @ dec.P).max() == 0.0
    np.testing.assert_allclose(np.asarray(lvl.P.sum(axis=1)).ravel(), 1.0, atol=1e-12)


def test_decimation_of_a_non_manifold_mesh_falls_back_to_quadric_collapse() -> None:
    """``igl.decimate`` returns nothing on a mesh with an edge in three faces; the
    quadric fallback still gives a coarse mesh whose vertices lie on the input."""
    import trimesh

    from lineup.spectral import decimation

    s = trimesh.creation.icosphere(subdivisions=4)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    assert decimation.edge_manifold(F)
    V2 = np.vstack([V, [[2.0, 2.0, 2.0]]])
    F2 = np.vstack([F, [[F[0, 0], F[0, 1], len(V)]]])  # a fin on an existing edge
    assert not decimation.edge_manifold(F2)
    U, G = decimation.decimate(V2, F2, 500)
    assert 300 < U.shape[0] < 700 and G.shape[0] > 0 and G.max() == U.shape[0] - 1
    _, _, d = decimation.closest_barycentric(V2, F2, U)
    assert d.max() < 0.05  # on (near) the input surface


def test_band_to_top_on_a_decimated_level_against_the_exact_fine_answer(
        cars_24k, perm_24k, tmp_path, fresh_memo) -> None:
    """The README's look for the cars (shared basis, style band ``[100, null]``) on a
    24k-vertex family that is no subdivision, small enough for the exact fine solve
    (``route="exact"``: ``eigsh`` k = 100 of the 24k mesh) to compare against.

    The route's result minus the exact one is the difference of the *low* bands only
    (``P E^c E^c^T M^c R V`` against ``E E^T M V``, content minus style): the style's
    fine detail is the same on both sides. Measured here: max 3.9e-3, median 1.0e-3
    of the diagonal, on a level whose fit error is max 7.4e-3 / RMS 7.6e-4 -- the same
    order as the band-limited route's level deviation (docs/spectral.md); checked with
    a margin against the level's reported fit error. A prepared family's line-up
    computes no basis at all (only the level's, prepared).
    """
    from lineup.spectral.lineup import prepare_prototypes

    w = MixWeights(content_band=(0, 100), style_band=(100, None))
    style = _permuted(cars_24k["gt"], perm_24k)
    content = _permuted(cars_24k["compact"], perm_24k)
    cache = BasisCache(LocalStore(tmp_path))
    prep = prepare_prototypes({"compact": content}, w, method="spectral-shared", cache=cache)
    misses = cache.misses
    got, info = mix(content, style, w, method="spectral-shared", cache=cache, return_info=True)
    assert cache.misses == misses  # the prepared 100 modes of the level: nothing solved
    lvl = ml.level_for(content, w, content.n_vertices, cache)
    assert lvl is not None and lvl.kind == "decimated"
    assert prep["level_vertices"] == lvl.coarse.n_vertices == info["level"]["vertices"]
    assert info["level"]["band_to_top"]["low_modes"] == 100
    exact, ex_info = mix(content, style, w, method="spectral-shared", route="exact",
                         return_info=True)
    assert "level" not in ex_info
    d = np.linalg.norm(got - exact, axis=1) / content.diagonal
    assert d.max() <= lvl.error["max"] and np.median(d) <= 2 * lvl.error["rms"]
    # the mix moved the content by much more than that: the deviation is not the answer
    moved = np.linalg.norm(exact - content.vertices, axis=1) / content.diagonal
    assert np.median(d) < 0.5 * np.median(moved)


def test_subdivision_layout_is_what_the_hierarchy_detects() -> None:
    """ml.subdivision_layout (the face layout only, read at upload) gives the
    vertex counts of every level coarsen() undoes, and nothing for a mesh whose faces
    are not in subdivide()'s layout (the same faces in another order, a plain mesh)."""
    from lineup import cars

    base = cars.car("sedan")
    fine = base
    for _ in range(2):
        fine = ml.subdivide(fine)
    detected = [lvl.coarse.n_vertices for lvl in ml._hierarchy(fine)]
    assert ml.subdivision_layout(fine.faces) == detected
    # each level: n + edges of the one below (V - E + F = 2 for the closed genus-0 car)
    n0, f0 = base.n_vertices, base.n_faces
    assert detected == [n0 + 3 * f0 // 2, n0]
    shuffled = fine.faces[np.random.default_rng(1).permutation(fine.n_faces)]
    assert ml.subdivision_layout(shuffled) == []
    assert ml.subdivision_layout(base.faces) == []


@pytest.fixture()
def knight_x3(knight: Mesh, monkeypatch) -> Mesh:
    """The knight subdivided three times (32k vertices: levels of 8002, 2002 and 502),
    with fresh in-process memos (what a new worker process starts with)."""
    from collections import OrderedDict

    fine = knight
    for _ in range(3):
        fine = ml.subdivide(fine, name="knight-x")
    monkeypatch.setattr(ml, "_MEMO", OrderedDict())
    monkeypatch.setattr(ml, "_HIERARCHIES", OrderedDict())
    return fine


def _assert_same_level(a: ml.Level, b: ml.Level) -> None:
    assert (a.levels, a.kind, a.R, a.error) == (b.levels, b.kind, b.R, b.error)
    assert a.P.shape == b.P.shape and a.coarse.name == b.coarse.name
    for attr in ("data", "indices", "indptr"):
        x, y = getattr(a.P, attr), getattr(b.P, attr)
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes()
    for x, y in ((a.coarse.vertices, b.coarse.vertices), (a.coarse.faces, b.coarse.faces)):
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes()


def test_subdivision_level_is_stored_and_read_back_bit_for_bit(knight_x3, tmp_path,
                                                               monkeypatch) -> None:
    """A detected level with a cache is stored by connectivity; a later process (fresh
    memos) reads it -- memory-mapped, no detection -- equal to the freshly built one
    in every bit, ``P``'s csr arrays included, and so prolongates to the same bits.
    The stored hierarchy also answers a band no level fits without detecting; a level
    of another band not stored yet is detected and stored then."""
    from collections import OrderedDict

    fine = knight_x3
    built = ml.coarse_level(fine, 2000)  # no cache: detection, as before
    assert built is not None and built.coarse.n_vertices == 2002 and built.levels == 2
    monkeypatch.setattr(ml, "_HIERARCHIES", OrderedDict())
    cache = BasisCache(LocalStore(tmp_path))
    first = ml.coarse_level(fine, 2000, cache)
    _assert_same_level(first, built)
    assert cache.get_meta(ml.hierarchy_name(fine.topology_id)) == {"vertices": [8002, 2002, 502]}
    assert cache.get_mapped(ml.subdivision_level_name(fine.topology_id, 2002)) is not None

    monkeypatch.setattr(ml, "_MEMO", OrderedDict())
    monkeypatch.setattr(ml, "_HIERARCHIES", OrderedDict())
    detect = []
    real_coarsen = ml.coarsen
    monkeypatch.setattr(ml, "coarsen", lambda m: detect.append(m) or real_coarsen(m))
    read = ml.coarse_level(fine, 2000, BasisCache(LocalStore(tmp_path)))
    assert not detect and read is not built
    _assert_same_level(read, built)
    from tests.lineup.spectral.test_cache import _is_mmap_view

    assert _is_mmap_view(read.P.data) and _is_mmap_view(read.P.indices)
    X = np.random.default_rng(2).standard_normal((2002, 3))
    assert read.prolongate(X).tobytes() == built.prolongate(X).tobytes()
    # another member restricts to its own positions on the stored level
    other = Mesh(fine.vertices * 1.5, fine.faces, "other")
    np.testing.assert_array_equal(read.restrict(other).vertices, other.vertices[:2002])
    # the stored hierarchy: no level of 10^5 vertices, without detecting
    assert ml.coarse_level(fine, 100_000, cache) is None and not detect
    # a band whose level is not stored yet: detected, then stored for the next process
    coarsest = ml.coarse_level(fine, 500, cache)
    assert detect and coarsest.coarse.n_vertices == 502 and coarsest.levels == 3
    assert cache.get_mapped(ml.subdivision_level_name(fine.topology_id, 502)) is not None


@pytest.mark.parametrize("damage", ["missing", "truncated", "garbage", "index-out-of-range",
                                    "weights", "other-mesh"])
def test_a_damaged_stored_subdivision_level_is_rebuilt(knight_x3, tmp_path, monkeypatch,
                                                       damage) -> None:
    """A missing, torn, corrupt or foreign stored level is a miss: detection runs, its
    level is the freshly built one, and the entry is written again."""
    from collections import OrderedDict

    from lineup.spectral.mapped_arrays import encode_arrays

    fine = knight_x3
    cache = BasisCache(LocalStore(tmp_path))
    built = ml.coarse_level(fine, 2000, cache)
    name = ml.subdivision_level_name(fine.topology_id, 2002)
    key = cache._mapped_key(name)
    blob = cache.store.get_bytes(key)
    arrays = {k: np.array(v) for k, v in cache.get_mapped(name).items()}
    if damage == "missing":
        cache.store.delete(key)
    elif damage == "truncated":
        cache.store.put_bytes(key, blob[: len(blob) // 2])
    elif damage == "garbage":
        cache.store.put_bytes(key, b"\0" * len(blob))
    else:
        if damage == "index-out-of-range":
            arrays["P_indices"][7] = 2002  # a column past the coarse mesh
        elif damage == "weights":
            arrays["P_data"][3] = 0.3  # a row that no longer sums to 1
        else:
            arrays["P_shape"] = np.array([fine.n_vertices - 1, 2002])
        cache.store.put_bytes(key, encode_arrays(arrays))
    monkeypatch.setattr(ml, "_MEMO", OrderedDict())
    monkeypatch.setattr(ml, "_HIERARCHIES", OrderedDict())
    assert ml.stored_subdivision_level(fine, 2002, cache) is None
    again = ml.coarse_level(fine, 2000, cache)
    _assert_same_level(again, built)
    assert cache.store.get_bytes(key) == blob  # written again, the same bytes
