"""Eigenbases: identities, closed-form spectra, solver agreement, conventions."""

from __future__ import annotations

import numpy as np
import pytest

from lineup.errors import BandError
from lineup.mesh import Mesh
from lineup.spectral import compute_basis, project, reconstruct
from lineup.spectral.basis import basis_key, choose_solver


def _gram_error(b) -> float:
    E = b.eigenvectors.astype(np.float64)
    return float(np.abs(E.T @ (b.mass[:, None] * E) - np.eye(b.k)).max())


def test_full_basis_reconstructs_exactly(knight: Mesh, knight_full) -> None:
    b = knight_full  # all 502 modes
    assert b.k == knight.n_vertices == b.n_modes
    assert _gram_error(b) < 1e-8
    V = reconstruct(b, project(b, knight.vertices))
    assert np.abs(V - knight.vertices).max() < 1e-9 * knight.diagonal
    assert np.all(np.diff(b.eigenvalues) >= 0)


def test_first_mode_is_constant_with_zero_eigenvalue(knight: Mesh) -> None:
    b = compute_basis(knight, 10, eigensolver="eigsh")
    assert b.eigenvalues[0] == 0.0
    area = b.mass.sum()
    np.testing.assert_allclose(b.eigenvectors[:, 0], 1.0 / np.sqrt(area), rtol=1e-12)
    assert b.eigenvalues[1] > 1e-6 * b.eigenvalues[-1]  # connected: one zero only
    # the constant mode's coefficient is sqrt(area) * centroid (area-weighted)
    C = project(b, knight.vertices, 1)
    centroid = (b.mass[:, None] * knight.vertices).sum(0) / area
    np.testing.assert_allclose(C[0] / np.sqrt(area), centroid, rtol=1e-12)


def test_eigsh_and_dense_agree_including_signs(knight: Mesh) -> None:
    k = 40
    a = compute_basis(knight, k, eigensolver="eigsh")
    d = compute_basis(knight, k, eigensolver="dense")
    assert (a.solver, d.solver) == ("eigsh", "dense")
    np.testing.assert_allclose(a.eigenvalues, d.eigenvalues, rtol=1e-9, atol=1e-12)
    lam = d.eigenvalues
    gap = np.minimum(np.diff(lam, prepend=-np.inf), np.diff(lam, append=np.inf)) / lam[-1]
    simple = gap > 1e-6
    assert simple.sum() >= k - 2
    np.testing.assert_allclose(a.eigenvectors[:, simple], d.eigenvectors[:, simple], atol=1e-7)
    assert _gram_error(a) < 1e-8 and _gram_error(d) < 1e-8


def test_sign_convention(knight: Mesh) -> None:
    b = compute_basis(knight, 30, eigensolver="eigsh")
    E = b.eigenvectors[:, 1:]
    a = np.abs(E)
    first_max = np.argmax(a >= (1 - 1e-6) * a.max(axis=0), axis=0)
    assert np.all(E[first_max, np.arange(E.shape[1])] > 0)
    again = compute_basis(knight, 30, eigensolver="eigsh")
    assert np.array_equal(b.eigenvectors, again.eigenvectors)  # deterministic start vector


def test_grid_spectrum_closed_form(shapes) -> None:
    """Right-isosceles grid: L = K x M1 + M1 x K, M = M1 x M1 of 1D Neumann chains.

    The 1D chain with lumped end masses 1/2 has eigenvectors cos(pi a i / p) and
    eigenvalues 4 sin^2(pi a / (2p)) / h^2 exactly, so the grid's are the sums.
    """
    p, q, h = 7, 4, 0.25
    g = shapes.grid(p, q, h=h, flip=True)
    b = compute_basis(g, None)
    a_idx, b_idx = np.meshgrid(np.arange(p + 1), np.arange(q + 1), indexing="ij")
    lam = 4 * np.sin(np.pi * a_idx / (2 * p)) ** 2 + 4 * np.sin(np.pi * b_idx / (2 * q)) ** 2
    lam = lam / h**2
    np.testing.assert_allclose(b.eigenvalues, np.sort(lam.ravel()), atol=1e-9 * lam.max())
    # mode (1, 0) is the lowest non-zero one and simple: cos(pi i / p), up to scale/sign
    i, _ = np.meshgrid(np.arange(p + 1), np.arange(q + 1), indexing="ij")
    expect = np.cos(np.pi * i.ravel() / p)
    e1 = b.eigenvectors[:, 1]
    cos_angle = abs(expect @ (b.mass * e1)) / np.sqrt(expect @ (b.mass * expect))
    assert cos_angle == pytest.approx(1.0, abs=1e-10)


def _icosa_expected() -> np.ndarray:
    # adjacency spectrum of the icosahedron: 5, sqrt5 (x3), -1 (x5), -sqrt5 (x3)
    mu = np.array([5] + [5**0.5] * 3 + [-1] * 5 + [-(5**0.5)] * 3)
    return np.sort(1 - mu / 5)


def test_icosahedron_spectra(shapes) -> None:
    """Combinatorial 1 - D^-1 A and (equilateral!) cotangent/Voronoi give 1 - mu/5."""
    m = shapes.icosahedron()
    for lap in ("combinatorial", "cotangent"):
        b = compute_basis(m, None, laplacian=lap)
        np.testing.assert_allclose(b.eigenvalues, _icosa_expected(), atol=1e-12)
        assert _gram_error(b) < 1e-12


def test_octahedron_combinatorial(shapes) -> None:
    b = compute_basis(shapes.octahedron(), None, laplacian="combinatorial")
    # K_{2,2,2}: adjacency 4, 0 (x3), -2 (x2) -> 1 - mu/4
    np.testing.assert_allclose(b.eigenvalues, [0, 1, 1, 1, 1.5, 1.5], atol=1e-12)


def test_two_components_two_zero_modes(shapes) -> None:
    ico, octa = shapes.icosahedron(), shapes.octahedron()
    V = np.vstack([octa.vertices + 10.0, ico.vertices])
    F = np.vstack([octa.faces, ico.faces + octa.n_vertices])
    m = Mesh(V, F)
    b = compute_basis(m, None, laplacian="combinatorial")
    assert b.eigenvalues[:2].tolist() == [0.0, 0.0]
    assert b.eigenvalues[2] > 0.1
    expected = np.sort(np.r_[_icosa_expected(), [0, 1, 1, 1, 1.5, 1.5]])
    np.testing.assert_allclose(b.eigenvalues, expected, atol=1e-12)
    # null space = M-normalised indicators, the component of vertex 0 first
    ind0 = np.r_[np.ones(6), np.zeros(12)]
    np.testing.assert_allclose(b.eigenvectors[:, 0], ind0 / np.sqrt(b.mass @ ind0))
    assert _gram_error(b) < 1e-12
    cot = compute_basis(m, 5, laplacian="cotangent", eigensolver="eigsh")
    assert cot.eigenvalues[:2].tolist() == [0.0, 0.0] and cot.eigenvalues[2] > 0


def test_unreferenced_vertices_are_left_out(knight: Mesh) -> None:
    extra = np.array([[3.0, 3.0, 3.0], [4.0, 4.0, 4.0], [5.0, 5.0, 5.0]])
    m = Mesh(np.vstack([knight.vertices[:100], extra, knight.vertices[100:]]),
             np.where(knight.faces >= 100, knight.faces + 3, knight.faces))  # fmt: skip
    ref = np.ones(m.n_vertices, bool)
    ref[100:103] = False
    b = compute_basis(m, 20, eigensolver="eigsh")
    base = compute_basis(knight, 20, eigensolver="eigsh")
    assert b.n == knight.n_vertices + 3 and b.n_modes == knight.n_vertices
    np.testing.assert_allclose(b.eigenvalues, base.eigenvalues, rtol=1e-9, atol=1e-12)
    assert np.all(b.eigenvectors[~ref] == 0)
    full = compute_basis(m, None)
    assert full.k == knight.n_vertices
    V = reconstruct(full, project(full, m.vertices), fill=m.vertices)
    assert np.abs(V - m.vertices).max() < 1e-9 * m.diagonal
    with pytest.raises(BandError):
        compute_basis(m, knight.n_vertices + 1)


def test_scale_invariance_mm_vs_m(knight: Mesh) -> None:
    """Scaling by s: L unchanged, M -> s^2 M, so lambda -> lambda/s^2 and E -> E/s.

    E^T M E = I fixes the eigenvector norm in the *mass* inner product, which carries
    units of area: the M-orthonormal vectors shrink by 1/s, their directions (and the
    sign convention) are identical, and reconstructions scale exactly with the mesh.
    """
    s = 1000.0
    mm = knight.with_vertices(knight.vertices * s)
    a = compute_basis(knight, 25, eigensolver="eigsh")
    b = compute_basis(mm, 25, eigensolver="eigsh")
    np.testing.assert_allclose(b.eigenvalues * s * s, a.eigenvalues, rtol=1e-8)
    lam = a.eigenvalues
    gap = np.minimum(np.diff(lam, prepend=-np.inf), np.diff(lam, append=np.inf)) / lam[-1]
    simple = gap > 1e-6
    assert simple.sum() >= 23
    np.testing.assert_allclose(b.eigenvectors[:, simple] * s, a.eigenvectors[:, simple], atol=1e-7)
    La = reconstruct(a, project(a, knight.vertices))
    Lb = reconstruct(b, project(b, mm.vertices))
    np.testing.assert_allclose(Lb, s * La, atol=1e-8 * mm.diagonal)


def test_combinatorial_basis_identical_across_family(umetani_paths) -> None:
    from lineup.meshio import load_mesh

    a, b = (load_mesh(p) for p in umetani_paths[:2])
    assert a.topology_id == b.topology_id and a.geometry_hash != b.geometry_hash
    ba = compute_basis(a, 8, laplacian="combinatorial")
    bb = compute_basis(b, 8, laplacian="combinatorial")
    assert ba.key == bb.key
    assert np.array_equal(ba.eigenvectors, bb.eigenvectors)
    assert np.array_equal(ba.mass, bb.mass)
    # while the cotangent bases differ (they see the geometry)
    assert basis_key(a, 8, "cotangent", "voronoi") != basis_key(b, 8, "cotangent", "voronoi")


def test_robust_basis(knight: Mesh) -> None:
    b = compute_basis(knight, 12, laplacian="robust", eigensolver="eigsh")
    assert b.eigenvalues[0] == 0.0 and b.eigenvalues[1] > 0
    assert _gram_error(b) < 1e-8
    cot = compute_basis(knight, 12, eigensolver="eigsh")
    # a decent mesh is nearly Delaunay already: the low spectrum barely changes
    np.testing.assert_allclose(b.eigenvalues[1:], cot.eigenvalues[1:], rtol=0.05)


def test_solver_choice_and_bad_k(knight: Mesh) -> None:
    assert choose_solver(100, 6146) == "eigsh"
    assert choose_solver(300, 6146) == "eigsh"
    assert choose_solver(3000, 6146) == "dense"
    assert choose_solver(3000, 43243) == "eigsh"  # dense would need 15 GB per matrix
    with pytest.raises(BandError):
        compute_basis(knight, 0)
    with pytest.raises(ValueError):
        compute_basis(knight, 5, eigensolver="lobpcg")  # type: ignore[arg-type]


def test_progress_is_reported(knight: Mesh) -> None:
    seen: list[tuple[float, str]] = []
    compute_basis(knight, 5, progress=lambda f, s: seen.append((f, s)))
    fr = [f for f, _ in seen]
    assert fr[0] == 0.0 and fr[-1] == 1.0 and fr == sorted(fr)
    assert all(isinstance(s, str) and s for _, s in seen)


def test_eigsh_beyond_its_memory_estimate_is_refused(knight, monkeypatch) -> None:
    """The estimate is checked before ARPACK allocates: a 4xx, not a dead worker."""
    import lineup.spectral.basis as basis_mod

    need = basis_mod.eigsh_bytes(knight.n_vertices, 20, 7 * knight.n_vertices)
    # 2 n ncv + n k doubles of Lanczos work and vectors, at least (ncv = k + 32 = 52)
    assert need >= 8 * (2 * knight.n_vertices * 52 + knight.n_vertices * 20)
    monkeypatch.setattr(basis_mod, "EIGSH_MAX_BYTES", 1000)
    with pytest.raises(BandError) as ei:
        compute_basis(knight, 20, eigensolver="eigsh")
    assert ei.value.code == "basis-too-large" and ei.value.extra["estimated_bytes"] > 1000


def test_deprecated_solver_keyword_is_the_eigensolver(knight: Mesh) -> None:
    """``compute_basis(solver=)`` (and the cache's) warn and mean ``eigensolver=``."""
    new = compute_basis(knight, 8, eigensolver="dense")
    with pytest.warns(DeprecationWarning, match="use eigensolver="):
        old = compute_basis(knight, 8, solver="dense")
    np.testing.assert_array_equal(old.eigenvectors, new.eigenvectors)
    assert old.eigensolver == old.solver == "dense"
    with pytest.raises(TypeError, match="both solver="), pytest.warns(DeprecationWarning):
        compute_basis(knight, 8, solver="dense", eigensolver="eigsh")
