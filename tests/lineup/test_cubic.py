"""Cubic stylization (Liu & Jacobson 2019) against known answers and naive loops."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from lineup.cubic import (
    CubicParams,
    _best_rotations,
    _energies,
    _setup,
    cubic_stylize,
    vertex_normals,
)
from lineup.mesh import Mesh
from lineup.neural import metrics as qm


def _sphere(sub: int = 3) -> Mesh:
    s = trimesh.creation.icosphere(subdivisions=sub)
    return Mesh(np.array(s.vertices), np.array(s.faces), "sphere")


def _cube() -> Mesh:
    b = trimesh.creation.box()
    v, f = trimesh.remesh.subdivide(b.vertices, b.faces)
    v, f = trimesh.remesh.subdivide(v, f)
    return Mesh(v, f, "cube")


def test_lambda_zero_gives_the_input_back() -> None:
    # rest pose: ARAP energy 0; S_i = sum w d d^T is symmetric PSD, so the Procrustes
    # rotation is the identity and the global step reproduces the rest positions
    m = _sphere(2)
    res = cubic_stylize(m, CubicParams(cubeness=0.0))
    np.testing.assert_allclose(res.mesh.vertices, m.vertices, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(res.mesh.faces, m.faces)


def test_a_cube_stays_a_cube() -> None:
    # every face normal is already an axis (|n|_1 = 1, the minimum); only the diagonal
    # vertex normals of edges and corners pull, and ARAP holds the flat faces rigid
    m = _cube()
    res = cubic_stylize(m)
    assert qm.normal_l1(m.vertices, m.faces) == pytest.approx(1.0, abs=1e-12)
    assert res.metrics["normal_l1"] < 1.01
    assert np.abs(res.mesh.vertices - m.vertices).max() < 0.01 * m.diagonal
    assert res.metrics["flipped_faces"] == 0


def test_sphere_cubeness_drops_with_lambda() -> None:
    m = _sphere(3)
    # a sphere's unit normals are uniform on S^2: E|n|_1 = 3 E|n_x| = 3/2
    assert qm.normal_l1(m.vertices, m.faces) == pytest.approx(1.5, abs=0.01)
    l1 = [cubic_stylize(m, CubicParams(cubeness=lam)).metrics["normal_l1"]
          for lam in (0.05, 0.2, 0.8)]
    assert 1.5 > l1[0] > l1[1] > l1[2] >= 1.0


def test_energy_decreases_every_iteration() -> None:
    # the global step is an exact solve and lowers the energy; the local step is exact
    # up to the ADMM's stopping rule: a primal residual |z - R n| below rel_tol |R n|
    # moves lambda a_i |R n|_1 by at most lambda a_i sqrt(3) rel_tol, summed over the
    # unit-area mesh: lambda sqrt(3) rel_tol is the most one iteration may go up
    p = CubicParams(cubeness=0.2)
    res = cubic_stylize(_sphere(3), p)
    e = np.array([r["total"] for r in res.energies])
    assert len(e) > 3
    assert np.all(np.diff(e) <= p.cubeness * np.sqrt(3) * p.rel_tol)
    assert e[-1] < e[0]


def test_energy_matches_a_naive_loop() -> None:
    rng = np.random.default_rng(0)
    m = _sphere(1)
    V, F = m.vertices, m.faces
    s = _setup(V, F)
    U = V + 0.05 * rng.standard_normal(V.shape)
    R = _best_rotations(rng.standard_normal((V.shape[0], 3, 3)))
    arap, l1 = _energies(s, U, R)
    # naive: for every vertex, every edge of every face around it (spokes and rims)
    cot = {}
    for f in F:
        for c in range(3):
            a, b, o = f[(c + 1) % 3], f[(c + 2) % 3], f[c]
            u, w = V[a] - V[o], V[b] - V[o]
            cot[(tuple(f), c)] = np.dot(u, w) / np.linalg.norm(np.cross(u, w))
    naive = 0.0
    for i in range(V.shape[0]):
        for f in F:
            if i not in f:
                continue
            for c in range(3):
                j, k = f[(c + 1) % 3], f[(c + 2) % 3]
                w = 0.5 * cot[(tuple(f), c)]
                r = R[i] @ (V[k] - V[j]) - (U[k] - U[j])
                naive += 0.5 * w * r @ r
    assert arap == pytest.approx(naive, rel=1e-10)
    n = vertex_normals(V, F)
    area = np.zeros(V.shape[0])
    for f in F:
        area[f] += 0.5 * np.linalg.norm(np.cross(V[f[1]] - V[f[0]], V[f[2]] - V[f[0]])) / 3
    assert l1 == pytest.approx(sum(area[i] * np.abs(R[i] @ n[i]).sum()
                                   for i in range(V.shape[0])), rel=1e-10)


def test_best_rotations_are_rotations_and_optimal() -> None:
    rng = np.random.default_rng(1)
    S = rng.standard_normal((200, 3, 3))
    R = _best_rotations(S)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    best = np.einsum("nij,nji->n", R, S)
    for _ in range(20):  # no random rotation does better
        Q = _best_rotations(rng.standard_normal((200, 3, 3)))
        assert np.all(np.einsum("nij,nji->n", Q, S) <= best + 1e-12)


def test_scale_and_translation_equivariant() -> None:
    # both energy terms scale as length^2, so lambda is scale-free
    m = _sphere(2)
    big = Mesh(m.vertices * 250.0 + np.array([10.0, -3.0, 7.0]), m.faces, "big")
    a = cubic_stylize(m).mesh.vertices
    b = cubic_stylize(big).mesh.vertices
    np.testing.assert_allclose(b, a * 250.0 + np.array([10.0, -3.0, 7.0]), atol=1e-6 * 250)


def test_user_mesh_kept_deterministic_and_stray_vertices_stay() -> None:
    m = _sphere(2)
    V = np.vstack([m.vertices, [[5.0, 5.0, 5.0]]])  # an unreferenced vertex at the end
    m2 = Mesh(V, m.faces, "with-stray")
    a = cubic_stylize(m2)
    b = cubic_stylize(m2)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    assert a.mesh.n_vertices == m2.n_vertices
    np.testing.assert_array_equal(a.mesh.faces, m2.faces)
    np.testing.assert_array_equal(a.mesh.vertices[-1], V[-1])
    # the result keeps the rest centroid (area-weighted) of its component
    w = qm._normals_areas(V, m.faces)[1]
    c0 = (V[m.faces].mean(1) * w[:, None]).sum(0) / w.sum()
    c1 = (a.mesh.vertices[m.faces].mean(1) * w[:, None]).sum(0) / w.sum()
    assert np.linalg.norm(c1 - c0) < 0.02


def test_progress_and_energies() -> None:
    seen: list[str] = []
    res = cubic_stylize(_sphere(1), CubicParams(iterations=3, convergence_tolerance=0.0),
                        progress=lambda f, s, i: seen.append(s))
    assert seen[0] == "prepare" and seen[-1] == "done" and seen.count("optimize") == 3
    assert [r["iteration"] for r in res.energies] == [0, 1, 2]


def test_fast_energy_equals_the_direct_sum() -> None:
    from lineup.cubic import _energies_fast

    rng = np.random.default_rng(2)
    m = _sphere(1)
    s = _setup(m.vertices, m.faces)
    U = m.vertices + 0.05 * rng.standard_normal(m.vertices.shape)
    R = _best_rotations(rng.standard_normal((m.n_vertices, 3, 3)))
    F = m.faces
    Rsum = R[F[:, 0]] + R[F[:, 1]] + R[F[:, 2]]
    r = s.weights[..., None] * np.einsum("fij,fej->fei", Rsum, s.rest_d)
    a1, l1 = _energies(s, U, R)
    a2, l2 = _energies_fast(s, U, R, r)
    assert a2 == pytest.approx(a1, rel=1e-10) and l2 == pytest.approx(l1, rel=1e-12)


def test_old_tolerance_key_still_validates_and_warns() -> None:
    """``tolerance`` is the deprecated key of ``convergence_tolerance`` (one release):
    stored job params and old dicts still validate, with a DeprecationWarning."""
    with pytest.warns(DeprecationWarning, match="use convergence_tolerance"):
        old = CubicParams.model_validate({"tolerance": 0.25, "iterations": 3})
    assert old == CubicParams(convergence_tolerance=0.25, iterations=3)
    with pytest.warns(DeprecationWarning):
        assert old.tolerance == 0.25
    assert "tolerance" not in CubicParams().model_dump()
    # still a field, so callers filtering stored params by the field names keep it
    assert "tolerance" in CubicParams.model_fields
