"""Working-mesh -> user-mesh transfer, the flip guard and the presets."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh
from pydantic import ValidationError

from lineup.mesh import Mesh
from lineup.neural import metrics as qm
from lineup.neural.preprocess import prepare
from lineup.neural.stylize import (
    BALANCED_WEIGHTS,
    PAPER_WEIGHTS,
    StylizeParams,
    _face_normals,
    reject_flips,
    stylize,
)
from lineup.neural.transfer import (
    blend_flip_free,
    closest_points_on_triangles,
    displacement_transfer,
    facet_transfer,
    project_to_mesh,
)

igl = pytest.importorskip("igl")


def _lumpy(sub: int = 4) -> Mesh:
    """A 5120-face bumpy ellipsoid: more faces than the tests' working meshes."""
    s = trimesh.creation.icosphere(subdivisions=sub)
    v = np.array(s.vertices) * np.array([1.0, 0.7, 0.5])
    v = v + 0.05 * np.sin(4 * v[:, [1, 2, 0]])
    return Mesh(v, np.array(s.faces), "lumpy")


def test_closest_point_regions_by_hand() -> None:
    A, B, C = np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]])
    cases = {  # point -> closest point: interior, the three corners, the three edges
        (0.2, 0.3, 5.0): (0.2, 0.3, 0.0), (-1.0, -1.0, 0.5): (0, 0, 0),
        (3.0, -0.5, 0.0): (1, 0, 0), (-0.2, 4.0, 1.0): (0, 1, 0),
        (0.5, -2.0, 0.0): (0.5, 0, 0), (-3.0, 0.5, 0.0): (0, 0.5, 0),
        (1.0, 1.0, -2.0): (0.5, 0.5, 0),
    }
    for p, q in cases.items():
        Q, b = closest_points_on_triangles(np.array([p]), A, B, C)
        np.testing.assert_allclose(Q[0], q, atol=1e-12)
        assert b.min() >= 0 and b.sum() == pytest.approx(1.0)
        np.testing.assert_allclose(b[0] @ np.vstack([A, B, C]), Q[0], atol=1e-12)


def test_projection_matches_libigl_exact_distance() -> None:
    m = _lumpy(3)
    rng = np.random.default_rng(0)
    P = m.vertices[rng.choice(m.n_vertices, 300)] + 0.03 * rng.standard_normal((300, 3))
    face, bary, dist = project_to_mesh(P, m.vertices, m.faces)
    d2, _, _ = igl.point_mesh_squared_distance(P, m.vertices, m.faces)
    np.testing.assert_allclose(dist, np.sqrt(d2), atol=1e-9)
    Q = np.einsum("pk,pkc->pc", bary, m.vertices[m.faces[face]])
    np.testing.assert_allclose(np.linalg.norm(Q - P, axis=1), dist, atol=1e-9)


def _setup_transfer(stiffness: float = 100.0):
    m = _lumpy(4)
    prep = prepare(m, 500)
    V = prep.norm.apply(m.vertices)
    return m, prep, V, displacement_transfer(V, m.faces, prep.vertices, prep.faces,
                                             stiffness=stiffness)


def test_zero_and_constant_displacements_are_exact() -> None:
    # L 1 = 0 and barycentric rows sum to 1, so X = 1 c solves the normal equations up
    # to the definiteness term, which shrinks it by 1e-8 relative (total mass ~ total
    # constraint area); the rest is round-off of a system with condition ~1e8
    m, prep, V, T = _setup_transfer()
    np.testing.assert_array_equal(T.apply(np.zeros_like(prep.vertices)), 0.0)
    c = np.array([0.3, -0.1, 0.05])
    X = T.apply(np.broadcast_to(c, prep.vertices.shape))
    np.testing.assert_allclose(X, np.broadcast_to(c, V.shape), rtol=1e-6, atol=0)


def test_stiff_transfer_meets_the_constraints() -> None:
    # alpha -> infinity: the constraint term dominates, B X -> D
    m, prep, V, _ = _setup_transfer()
    D = 0.05 * np.sin(3 * prep.vertices[:, [1, 2, 0]])
    res = []
    for s in (1.0, 100.0, 1e6):
        T = displacement_transfer(V, m.faces, prep.vertices, prep.faces, stiffness=s)
        res.append(np.abs(T.rows @ T.apply(D) - D).max())
    assert res[0] > res[1] > res[2]
    assert res[2] < 1e-3 * np.abs(D).max()


def test_smooth_field_reaches_every_user_vertex_without_flips() -> None:
    m, prep, V, T = _setup_transfer()

    def f(x: np.ndarray) -> np.ndarray:
        return 0.05 * np.sin(2 * x[:, [1, 2, 0]])

    X = T.apply(f(prep.vertices))
    # the field is sampled at 252 working vertices and rebuilt at 2562 user vertices:
    # the error is a small fraction of the field's size
    assert np.abs(X - f(V)).max() < 0.1 * np.abs(f(V)).max()
    assert qm.flipped_faces(V + X, V, m.faces) == 0


def test_facet_transfer_is_exact_for_affine_displacements() -> None:
    # barycentric interpolation reproduces affine functions: D = W A^T + c on the
    # working vertices gives X = P A^T + c at every user vertex's closest point P
    m, prep, V, _ = _setup_transfer()
    rng = np.random.default_rng(1)
    A, c = 0.1 * rng.standard_normal((3, 3)), rng.standard_normal(3)
    X = facet_transfer(V, prep.vertices, prep.faces, prep.vertices @ A.T + c)
    face, bary, _ = project_to_mesh(V, prep.vertices, prep.faces)
    P = np.einsum("pk,pkc->pc", bary, prep.vertices[prep.faces[face]])
    np.testing.assert_allclose(X, P @ A.T + c, atol=1e-12)


def test_facet_transfer_keeps_the_working_facets_flat() -> None:
    # a user mesh = the working mesh midpoint-subdivided twice: every user vertex lies
    # on a working face, so the displacement is affine on each working face, every child
    # triangle stays in its parent's displaced plane and an affine map scales all areas
    # in a plane alike: the area-weighted mean |n|_1 of the result equals the displaced
    # working mesh's exactly (a smooth thin-plate fit rounds the facets off instead)
    W = _lumpy(2)
    Vu, Fu = trimesh.remesh.subdivide(*trimesh.remesh.subdivide(W.vertices, W.faces))
    D = 0.02 * np.random.default_rng(2).standard_normal(W.vertices.shape)
    X = facet_transfer(Vu, W.vertices, W.faces, D)
    ours = qm.quality_metrics(Vu + X, Vu, Fu)["normal_l1"]
    working = qm.quality_metrics(W.vertices + D, W.vertices, W.faces)["normal_l1"]
    assert ours == pytest.approx(working, abs=1e-9)
    T = displacement_transfer(Vu, Fu, W.vertices, W.faces, stiffness=100.0)
    smooth = qm.quality_metrics(Vu + T.apply(D), Vu, Fu)["normal_l1"]
    assert abs(smooth - working) > 1e-4


def test_blend_keeps_the_fit_away_from_flips_and_removes_them() -> None:
    s = trimesh.creation.icosphere(subdivisions=3)
    V, F = np.array(s.vertices), np.array(s.faces)
    X_smooth = 0.05 * V  # a uniform inflation: no face turns over
    X_fit = X_smooth.copy()
    X_fit[0] = -2.2 * V[0]  # vertex 0 pulled through the centre: its faces flip
    assert qm.flipped_faces(V + X_fit, V, F) > 0
    X, t = blend_flip_free(V, F, X_fit, X_smooth)
    assert qm.flipped_faces(V + X, V, F) == 0
    assert t[0] == 0.0
    np.testing.assert_allclose(X[0], X_smooth[0])
    # far from vertex 0 the fit is kept exactly (t = 1)
    far = np.linalg.norm(V - V[0], axis=1) > 0.8
    assert np.all(t[far] == 1.0)
    np.testing.assert_array_equal(X[far], X_fit[far])
    # a fit without flips comes back unchanged
    X2, t2 = blend_flip_free(V, F, X_smooth, 0 * X_smooth)
    np.testing.assert_array_equal(X2, X_smooth)
    assert np.all(t2 == 1.0)


def test_reject_flips_undoes_only_the_flipping_part_of_a_step() -> None:
    s = trimesh.creation.icosphere(subdivisions=1)
    V0 = torch.tensor(s.vertices, dtype=torch.float32)
    F = torch.tensor(s.faces, dtype=torch.int64)
    n0 = _face_normals(V0, F)
    V = V0.clone()
    V[0] = -2.0 * V0[0]  # drags vertex 0 through the centre: its faces turn over
    V[5] = V0[5] * 1.01  # a harmless move elsewhere
    undone = reject_flips(V, V0, F, n0)
    assert undone >= 1
    assert ((_face_normals(V, F) * n0).sum(1) > 0).all()
    torch.testing.assert_close(V[0], V0[0])
    if not torch.equal(V[5], V0[5]):  # vertex 5 kept its step unless it shares a flip
        torch.testing.assert_close(V[5], V0[5] * 1.01)


def test_result_is_on_the_users_mesh_with_no_flips() -> None:
    m = _lumpy(4)  # 5120 faces; the working mesh has 500
    p = StylizeParams(target_faces=500, style_faces=500, iterations=30, lr=0.01,
                      device="cpu")
    res = stylize(m, "cube", p)
    assert res.mesh.n_vertices == m.n_vertices and res.mesh.n_faces == m.n_faces
    np.testing.assert_array_equal(res.mesh.faces, m.faces)
    assert res.content_mesh is m
    assert res.extras["working_mesh"].n_faces <= 550
    assert res.metrics["output_vertices"] == m.n_vertices
    assert res.metrics["flipped_faces"] == 0 and res.metrics["working_flipped_faces"] == 0
    assert 0 < res.metrics["max_vertex_displacement"] < 0.2
    # every user vertex follows the working mesh's motion, in the user's frame
    assert res.metrics["chamfer"] < 0.05


def test_no_style_no_regularizer_gives_the_users_mesh_back() -> None:
    m = _lumpy(3)
    p = StylizeParams(target_faces=320, style_faces=320, iterations=3, style_weight=0.0,
                      reg_weight=0.0, device="cpu")
    res = stylize(m, "cube", p)
    np.testing.assert_allclose(res.mesh.vertices, m.vertices, atol=1e-6)


def test_working_output_on_request() -> None:
    m = _lumpy(3)
    p = StylizeParams(target_faces=320, style_faces=320, iterations=2, output="working",
                      device="cpu")
    res = stylize(m, "cube", p)
    assert res.mesh.n_faces == res.extras["working_mesh"].n_faces <= 352


def test_presets() -> None:
    assert StylizeParams().preset == "balanced"
    for k, v in BALANCED_WEIGHTS.items():
        assert getattr(StylizeParams(), k) == v
    paper = StylizeParams(preset="paper")
    for k, v in PAPER_WEIGHTS.items():
        assert getattr(paper, k) == v
    # the paper's Sec. 4.1 weights, literally
    assert (paper.style_weight, paper.reg_weight, paper.gram_norm) == (0.01, 30000.0, "none")
    assert (paper.edge_weight, paper.normal_weight, paper.laplacian_weight) == (1.0, 0.01, 0.1)
    assert paper.lr == 0.002
    assert StylizeParams().transfer == StylizeParams(preset="paper").transfer == "facets"
    # explicit fields win over the preset
    assert StylizeParams(preset="paper", style_weight=2.0).style_weight == 2.0
    with pytest.raises(ValidationError):
        StylizeParams(preset="loud")


def test_adam_matches_torch_optim() -> None:
    from lineup.neural.stylize import Adam

    torch.manual_seed(0)
    target = torch.randn(50, 3)
    a = torch.randn(50, 3, requires_grad=True)
    b = a.detach().clone().requires_grad_(True)
    ours = Adam(a, lr=0.01)
    ref = torch.optim.Adam([b], lr=0.01, betas=(0.9, 0.999))
    for _ in range(40):
        for x in (a, b):
            x.grad = None
            (((x - target) ** 2).sum() + (x**4).sum() * 0.1).backward()
        ours.step()
        ref.step()
    torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-7)


def test_the_users_uvs_and_materials_survive_a_neural_stylization() -> None:
    """The result is on the user's own mesh (``with_vertices``), so it wears the user's
    per-corner UVs and materials bit for bit (docs/formats.md)."""
    from lineup.surface import Material, Surface, surface_of, with_surface

    m = _lumpy(3)
    uv = np.random.default_rng(2).random((m.n_faces, 3, 2)).astype(np.float32)
    worn = Surface(m.n_faces, uv, (Material("paint", (0.6, 0.2, 0.1, 1.0)),
                                   Material("trim")),
                   (np.arange(m.n_faces) % 2).astype(np.int32))
    p = StylizeParams(target_faces=320, style_faces=320, iterations=3, device="cpu")
    res = stylize(with_surface(m, worn), "cube", p)
    got = surface_of(res.mesh)
    assert got is not None
    assert got.uv is not None and got.uv.tobytes() == uv.tobytes()
    assert [x.name for x in got.materials] == ["paint", "trim"]
    np.testing.assert_array_equal(got.face_material, np.arange(m.n_faces) % 2)
