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
        assert f.extras["level"] == {"vertices": knight.n_vertices, "levels_up": 1}
        assert f.extras["prototype"]["geometry_hash"] == protos_f[f.name].geometry_hash
    # the single mix agrees, and a band to the top stays on the fine mesh
    one, info = mix(protos_f["proto2"], style_f, BANDS, cache=cache, return_info=True)
    np.testing.assert_array_equal(one, fine[0].mesh.vertices)
    assert info["level"]["vertices"] == knight.n_vertices
    top = MixWeights(content_band=(0, 20), style_band=(20, None))
    assert ml.level_for(style_f, top, style_f.n_vertices) is None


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
    members = style_lineup(family["proto1"], protos, w, cache=cache, tolerance=1.0)
    assert cache.misses - misses == 1  # the style's own k = 20 basis, nothing else
    # the calibrated degree (stored per topology) is where the style's filter started
    assert members[0].extras["degree"] == prep["degree"]
