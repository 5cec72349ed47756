"""Laplacian assembly: libigl agreement, algebraic identities, closed forms, clamps."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from lineup.errors import MeshError
from lineup.meshio import Mesh, face_areas
from lineup.spectral import laplacian as lap

REAL_MESHES = [
    "umetani_cars_xuyanwen2012/1abeca7159db7ed9f200a72c9245aee7.obj",
    "common-3d-test-models/spot.obj",
    "libigl-tutorial-data/bunny.off",
    "common-3d-test-models/stanford-bunny.obj",  # holes + 1113 unreferenced vertices
]


def _rel(a: sp.spmatrix | np.ndarray, b: sp.spmatrix | np.ndarray) -> float:
    d = abs(a - b)
    d = d.max() if sp.issparse(d) else np.max(d)
    scale = abs(b).max() if sp.issparse(b) else np.max(np.abs(b))
    return float(d / scale)


@pytest.mark.parametrize("rel", REAL_MESHES)
def test_agrees_with_libigl(rel: str, shapes) -> None:
    igl = pytest.importorskip("igl")
    mesh = shapes.shared(rel)
    V, F = mesh.vertices, mesh.faces
    L = lap.cotangent_stiffness(V, F)
    # libigl's cotmatrix is negative semi-definite: ours is its negation
    L_igl = -igl.cotmatrix(V, F)
    assert _rel(L, L_igl) < 1e-10
    # and relative to each row's own scale (its diagonal), not only to the largest entry:
    # single entries can be cancellations (cot a + cot b ~ 0 next to right angles)
    diff = abs(L - sp.csr_matrix(L_igl)).tocoo()
    row_scale = np.abs(L_igl.diagonal())
    assert np.all(diff.data <= 1e-10 * row_scale[diff.row])
    for kind, ik in [
        ("voronoi", igl.MASSMATRIX_TYPE_VORONOI),
        ("barycentric", igl.MASSMATRIX_TYPE_BARYCENTRIC),
    ]:
        M = lap.mass_matrix(V, F, kind)
        M_igl = igl.massmatrix(V, F, ik).diagonal()
        np.testing.assert_allclose(M, M_igl, rtol=1e-10, atol=1e-10 * M_igl.max())


def _check_algebra(L: sp.csr_matrix) -> None:
    assert abs(L - L.T).max() == 0.0  # symmetric by construction
    scale = abs(L).max()
    assert np.abs(np.asarray(L.sum(axis=1)).ravel()).max() <= 1e-12 * scale
    w = np.linalg.eigvalsh(L.toarray())
    assert w.min() >= -1e-10 * scale  # positive semi-definite


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    jitter=st.floats(0.0, 0.45),
    scale=st.floats(1e-3, 1e3),
    lift=st.floats(0.0, 2.0),
)
def test_symmetric_psd_zero_rows_on_random_meshes(seed, jitter, scale, lift, shapes) -> None:
    """Jittered, lifted grids have obtuse and skinny triangles: L stays symmetric PSD."""
    rng = np.random.default_rng(seed)
    g = shapes.grid(5, 4, flip=True)
    n = g.n_vertices
    V = g.vertices + np.c_[rng.uniform(-jitter, jitter, (n, 2)), lift * rng.normal(size=(n, 1))]
    V *= scale
    L = lap.cotangent_stiffness(V, g.faces)
    _check_algebra(L)
    for kind in ("voronoi", "barycentric"):
        M = lap.mass_matrix(V, g.faces, kind)
        assert np.all(M > 0)
        # both lumpings partition the surface area
        np.testing.assert_allclose(M.sum(), face_areas(V, g.faces).sum(), rtol=1e-12)


def test_cotangent_against_naive_formula(shapes) -> None:
    """Independent implementation: angles from arccos, edge by edge."""
    rng = np.random.default_rng(3)
    g = shapes.grid(3, 3, flip=True)
    V = g.vertices + np.c_[rng.uniform(-0.3, 0.3, (g.n_vertices, 2)), rng.normal(size=g.n_vertices)]
    n = g.n_vertices
    naive = np.zeros((n, n))
    for f in g.faces:
        for c in range(3):
            i, j, k = f[c], f[(c + 1) % 3], f[(c + 2) % 3]
            u, v = V[j] - V[i], V[k] - V[i]
            ang = np.arccos(u @ v / np.linalg.norm(u) / np.linalg.norm(v))
            w = 0.5 / np.tan(ang)
            naive[j, k] -= w
            naive[k, j] -= w
    naive -= np.diag(naive.sum(axis=1))
    np.testing.assert_allclose(lap.cotangent_stiffness(V, g.faces).toarray(), naive, atol=1e-12)


def test_grid_weights_and_voronoi_mass_closed_form(shapes) -> None:
    """Right isosceles grid: axis edges 1 (1/2 on the boundary), diagonals 0, mass = angle/2pi."""
    p, q, h = 4, 3, 0.5
    g = shapes.grid(p, q, h=h, flip=True)
    L = lap.cotangent_stiffness(g.vertices, g.faces).toarray()
    M = lap.mass_matrix(g.vertices, g.faces, "voronoi")
    for i in range(p + 1):
        for j in range(q + 1):
            a = i * (q + 1) + j
            nb = 2 * (0 < i < p) + (i in (0, p)) * 1
            nb_j = 2 * (0 < j < q) + (j in (0, q)) * 1
            # vertex angle sum / (2 pi): interior 1, edge 1/2, corner 1/4
            assert M[a] == pytest.approx(h * h * nb * nb_j / 4.0, rel=1e-12)
            if i < p:  # horizontal edge: weight 1 inside, 1/2 on a boundary row
                b = (i + 1) * (q + 1) + j
                assert -L[a, b] == pytest.approx(1.0 if 0 < j < q else 0.5, abs=1e-12)
            if i < p and j < q:  # both diagonals of the cell carry weight 0
                assert abs(L[a, (i + 1) * (q + 1) + j + 1]) < 1e-12
                assert abs(L[(i + 1) * (q + 1) + j, a + 1]) < 1e-12


def test_degenerate_triangles_are_clamped_and_psd() -> None:
    """A sliver and a collinear triangle: finite entries, bounded, still PSD."""
    V = np.array(
        [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0],  # a normal square
         [2, 0.5, 0], [0.5, 1e-12, 0],  # a far point and a near-collinear apex
         [3, 0.5, 0]],
        dtype=float,
    )  # fmt: skip
    F = np.array([[0, 1, 3], [0, 3, 2], [1, 4, 3], [0, 5, 1], [1, 4, 6], [4, 6, 4]])
    cot = lap.cotangents(V, F)
    assert np.isfinite(cot).all()
    # the clamp bounds the cotangent sum of every triangle
    assert cot.sum(axis=1).max() <= lap.COT_SUM_MAX * (1 + 1e-12)
    L = lap.cotangent_stiffness(V, F)
    assert np.isfinite(L.data).all()
    # |cot_i| <= the triangle's cot sum, so an entry is bounded by the clamp times the
    # number of triangles that touch it (at most 3 here)
    assert abs(L).max() <= 1.5 * lap.COT_SUM_MAX
    _check_algebra(L)
    M = lap.mass_matrix(V, F)
    assert np.isfinite(M).all() and np.all(M >= 0)
    # near-collinear triangle (0, 5, 1): obtuse at 5, gets A/2 = 2.5e-13, i.e. ~nothing
    assert M[5] == pytest.approx(0.0, abs=1e-12)


def test_clamp_is_uniform_scaling_of_the_element() -> None:
    """A sliver's three cotangents are scaled by the same factor A / A_eff."""
    eps = 1e-9
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, eps, 0]], float)
    F = np.array([[0, 1, 2]])
    l2 = np.array([0.25 + eps**2, 0.25 + eps**2, 1.0])
    area = 0.5 * eps
    exact = (l2.sum() - 2 * l2) / (4 * area)
    got = lap.cotangents(V, F)[0]
    a_eff = l2.sum() / (4 * lap.COT_SUM_MAX)
    np.testing.assert_allclose(got, exact * area / a_eff, rtol=1e-6)
    # a uniform scaling keeps cot_0 cot_1 + cot_1 cot_2 + cot_2 cot_0 = (A / A_eff)^2 >= 0,
    # i.e. the element matrix stays PSD (the products cancel to ~1e-6 out of ~1e11, so
    # check the element's eigenvalues rather than the sum in floating point)
    K = lap.cotangent_stiffness(V, F).toarray()
    w = np.linalg.eigvalsh(K)
    assert w.min() >= -1e-12 * abs(w).max()
    # a per-corner clip to [-c, c] would have broken it: an indefinite element
    clip = np.clip(exact, -1e3, 1e3)
    K_clip = np.zeros((3, 3))
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        K_clip[j, k] = K_clip[k, j] = -0.5 * clip[i]
    K_clip -= np.diag(K_clip.sum(axis=1))
    assert np.linalg.eigvalsh(K_clip).min() < -1.0


def test_bad_input_errors() -> None:
    with pytest.raises(MeshError):
        lap.cotangent_stiffness(np.zeros((3, 3)), np.zeros((0, 3), int))
    with pytest.raises(MeshError):
        lap.cotangent_stiffness(np.zeros((3, 3)), np.array([[0, 1, 5]]))
    with pytest.raises(MeshError):
        lap.mass_matrix(np.array([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))
    with pytest.raises(ValueError):
        lap.mass_matrix(np.eye(3), np.array([[0, 1, 2]]), "full")  # type: ignore[arg-type]


def test_combinatorial_laplacian_matches_definition(shapes) -> None:
    m = shapes.icosahedron()
    n = m.n_vertices
    A = np.zeros((n, n))
    for f in m.faces:
        for a, b in ((0, 1), (1, 2), (2, 0)):
            A[f[a], f[b]] = A[f[b], f[a]] = 1
    D = A.sum(axis=1)
    rw = lap.combinatorial_laplacian(m.faces, n, "random-walk").toarray()
    np.testing.assert_allclose(rw, np.eye(n) - A / D[:, None], atol=1e-15)
    sym = lap.combinatorial_laplacian(m.faces, n, "symmetric").toarray()
    np.testing.assert_allclose(sym, np.eye(n) - A / np.sqrt(np.outer(D, D)), atol=1e-15)
    op = lap.operator(m, "combinatorial")
    np.testing.assert_allclose(op.L.toarray(), np.diag(D) - A)
    np.testing.assert_allclose(op.mass, D)
    # the generalized form (D - A, D) is the paper's 1 - D^-1 A
    np.testing.assert_allclose(op.L.toarray() / op.mass[:, None], rw, atol=1e-15)


def test_unreferenced_vertices_get_empty_rows(knight: Mesh) -> None:
    V = np.vstack([knight.vertices, [[5.0, 5.0, 5.0], [6.0, 6.0, 6.0]]])
    m = Mesh(V, knight.faces)
    for kind in ("cotangent", "combinatorial", "robust"):
        op = lap.operator(m, kind)  # type: ignore[arg-type]
        assert op.mass[-2:].tolist() == [0.0, 0.0]
        assert np.all(op.mass[:-2] > 0)
        assert op.L[-2:].nnz == 0 or abs(op.L[-2:]).max() == 0
        assert op.referenced.sum() == knight.n_vertices


def test_robust_laplacian_is_symmetric_psd(shapes) -> None:
    m = shapes.shared("libigl-tutorial-data/decimated-knight.off")
    op = lap.operator(m, "robust")
    _check_algebra(op.L)
    # on a decent mesh the intrinsic Delaunay mass is close to the surface area
    assert op.mass.sum() == pytest.approx(face_areas(m.vertices, m.faces).sum(), rel=1e-3)


def test_scale_changes_mass_not_stiffness(knight: Mesh) -> None:
    s = 1000.0  # metres -> millimetres
    L1 = lap.cotangent_stiffness(knight.vertices, knight.faces)
    L2 = lap.cotangent_stiffness(knight.vertices * s, knight.faces)
    assert _rel(L2, L1) < 1e-12
    M1 = lap.mass_matrix(knight.vertices, knight.faces)
    M2 = lap.mass_matrix(knight.vertices * s, knight.faces)
    np.testing.assert_allclose(M2, s * s * M1, rtol=1e-12)
