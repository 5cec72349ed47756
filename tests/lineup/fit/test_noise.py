"""The input's noise along its normals (:mod:`lineup.fit.noise`), against noise of a
known standard deviation put on a plane and on re-meshed cars; the smoothing along the
normals against Taubin's transfer function on a plane and a sphere; the smoothed support
points against an ellipsoid's closed-form ones."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh

from lineup import cars
from lineup.fit import synthetic
from lineup.fit.cage import DIAGONALS, support_points
from lineup.fit.noise import (
    DENOISE_ABOVE,
    DENOISE_STEPS,
    NOISE_WARN,
    corner_points,
    denoise,
    noise_level,
    smoothed_support_points,
    smooths,
    vertex_spacing,
)
from lineup.mesh import vertex_normals
from lineup.spectral.laplacian import combinatorial_laplacian
from tests.lineup.fit.heldout import correspondence, held_out_fit


def grid(n: int = 120) -> tuple[np.ndarray, np.ndarray]:
    """A unit square of ``n x n`` vertices, every vertex of valence 6 inside."""
    x, y = np.meshgrid(np.linspace(0.0, 1.0, n), np.linspace(0.0, 1.0, n))
    V = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1)
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    return V, np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])


def test_a_plane_with_gaussian_noise_along_its_normal() -> None:
    V, F = grid()
    assert noise_level(V, F) == 0.0  # a plane has no curvature to leave behind
    sigma = 1e-3  # of the diagonal: 0.17 of the vertex spacing
    W = V.copy()
    W[:, 2] = np.random.default_rng(1).normal(0.0, sigma * np.sqrt(2.0), len(W))
    # the second difference's variance is sigma^2 times its rows' squared norms, exactly;
    # what is left is the median absolute deviation's own scatter on 14 400 vertices
    # (~1 %) and the tilt the noise gives the normals (a few %)
    assert noise_level(W, F) == pytest.approx(sigma, rel=0.05)


@pytest.mark.parametrize("sigma", [0.001, 0.002])
def test_noise_put_on_a_remeshed_car_is_read_back(sigma: float) -> None:
    case = synthetic.remesh(cars.car("sedan"), f"subdivide,decimate:0.3,noise:{sigma}")
    # the car's own sampling adds in quadrature (the clean re-mesh reads 1.3e-4)
    plain = synthetic.remesh(cars.car("sedan"), "subdivide,decimate:0.3")
    clean = noise_level(plain.vertices, plain.faces)
    got = noise_level(case.vertices, case.faces)
    assert np.sqrt(max(got**2 - clean**2, 0.0)) == pytest.approx(sigma, rel=0.15)


@pytest.mark.parametrize("name", ["sedan", "gt", "offroad", "luxury"])
def test_clean_cars_are_below_the_warning(name: str) -> None:
    car = cars.car(name)  # creases, grille and lamp pockets included
    assert noise_level(car.vertices, car.faces) < 0.5 * NOISE_WARN


def test_vertex_spacing_of_a_grid_is_its_closed_form() -> None:
    # n x n vertices on the unit square: area 1, diagonal sqrt(2), sqrt(1 / n^2) / sqrt(2)
    V, F = grid(50)
    assert vertex_spacing(V, F) == pytest.approx(1.0 / (50 * np.sqrt(2.0)), rel=1e-12)
    assert vertex_spacing(V * 1000.0, F) == pytest.approx(vertex_spacing(V, F), rel=1e-12)
    assert vertex_spacing(V, F[:0]) == 0.0


def test_only_a_noisy_input_as_fine_as_the_template_is_smoothed() -> None:
    noisy, clean = 1.01 * DENOISE_ABOVE, 0.99 * DENOISE_ABOVE
    assert smooths(noisy, 0.010, 0.012) and smooths(noisy, 0.012, 0.012)
    assert not smooths(noisy, 0.013, 0.012)  # coarser than the template
    assert not smooths(clean, 0.010, 0.012)


def test_too_little_to_measure() -> None:
    V, F = grid(3)
    assert noise_level(V, F[:2]) == 0.0


def test_denoise_keeps_a_plane_exactly() -> None:
    V, F = grid()
    # every umbrella of a planar mesh lies in the plane: no component along the normal
    assert np.array_equal(denoise(V, F), V)


def test_denoise_damps_noise_on_a_plane_as_taubins_filter_does() -> None:
    V, F = grid()
    W = V.copy()
    W[:, 2] = np.random.default_rng(3).normal(0.0, 1e-3, len(W))
    X = denoise(W, F)
    # on a plane the normal is z (up to the noise's tilt), so each step is the linear
    # filter I - f (I - A) on the heights: the output's variance is sigma^2 times the
    # mean squared row norm of the product of the steps
    L = combinatorial_laplacian(F, len(V))
    eye = sp.identity(len(V), format="csr")
    T = eye.copy()
    for _ in range(DENOISE_STEPS):
        for f in (0.5, -0.53):
            T = (eye - f * L) @ T
    predicted = 1e-3 * np.sqrt(T.multiply(T).sum() / len(V))
    assert X[:, 2].std() == pytest.approx(predicted, rel=0.03)
    assert X[:, 2].std() < 0.6e-3  # about half the noise is left after 3 steps


def test_denoise_hardly_moves_a_sphere() -> None:
    s = trimesh.creation.icosphere(5)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    # the umbrella of a sphere is along the normal, n . (A - I) V = -c < 0; a step
    # moves a vertex by -f c along it: the lam step in by 0.5 c, the mu step out by
    # 0.53 c, so each pair *out* by 0.03 c (Taubin's low shrinkage), to first order
    c = np.einsum("ij,ij->i", vertex_normals(V, F), combinatorial_laplacian(F, len(V)) @ V)
    r = np.linalg.norm(denoise(V, F), axis=1)
    assert (r - 1.0).mean() == pytest.approx(DENOISE_STEPS * 0.03 * c.mean(), rel=0.05)


def ellipsoid() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A car-proportioned ellipsoid (40 962 vertices) and its 8 support points along the
    cube diagonals in closed form: ``argmax x.d`` on ``sum (x_i / a_i)^2 = 1`` is
    ``A d / sqrt(d^T A d)``, ``A = diag(a^2)``."""
    a = np.array([1.0, 0.6, 2.2])
    s = trimesh.creation.icosphere(6)
    d = DIAGONALS / np.sqrt(3.0)
    top = (a**2 * d) / np.sqrt((a**2 * d * d).sum(axis=1))[:, None]
    return np.asarray(s.vertices) * a, np.asarray(s.faces), top


def test_smoothed_support_points_of_a_clean_ellipsoid_are_its_own() -> None:
    V, F, top = ellipsoid()
    # a quadratic cap keeps its top under a symmetric kernel: the smoothed points are
    # the exact ones, which lie within a vertex spacing of the closed form
    got = smoothed_support_points(V)
    assert np.array_equal(got, support_points(V))
    edge = np.linalg.norm(V[F[:, 0]] - V[F[:, 1]], axis=1).mean()
    assert np.linalg.norm(V[got] - top, axis=1).max() < edge


def test_smoothed_support_points_are_nearer_on_a_noisy_ellipsoid() -> None:
    V, F, top = ellipsoid()
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    N = vertex_normals(V, F)
    rng = np.random.default_rng(0)
    raw, smoothed = [], []
    for _ in range(4):
        W = V + N * rng.normal(0.0, 0.002 * diag, len(V))[:, None]
        raw.append(np.linalg.norm(W[support_points(W)] - top, axis=1))
        smoothed.append(np.linalg.norm(V[smoothed_support_points(W)] - top, axis=1))
    # a bump of the noise moves the farthest vertex along the flat cap (1.6 % of the
    # diagonal on average); the averaged heights' top moves about half as far
    assert np.mean(smoothed) < 0.7 * np.mean(raw)


def test_corner_points_smooth_only_a_noisy_input() -> None:
    V, F, _ = ellipsoid()
    W = V + vertex_normals(V, F) * np.random.default_rng(5).normal(0.0, 0.01, len(V))[:, None]
    assert np.array_equal(corner_points(W, 0.99 * DENOISE_ABOVE), support_points(W))
    assert np.array_equal(corner_points(W, 1.01 * DENOISE_ABOVE), smoothed_support_points(W))
    assert DENOISE_ABOVE > NOISE_WARN  # warned of before anything is done about it


@pytest.mark.slow
def test_a_coarse_decimation_is_not_taken_for_noise(umetani_paths) -> None:  # noqa: ANN001
    # a fifth of the car's vertices (1 230, fewer than the template's 6 146): clean, but
    # the shape between the sparse vertices reads as noise over the gate
    r, case = held_out_fit(umetani_paths, 4, "decimate:0.2,shuffle,zup_mm")
    assert r.report.input_noise > DENOISE_ABOVE
    assert not r.report.input_denoised  # coarser than the template: left as it is
    # issue 19's target (smoothed, as before this rule, it ended at 0.60 % / p95 2.06 %)
    e = correspondence(r, case)
    assert e.mean() < 0.005 and np.percentile(e, 95) < 0.015
    assert r.report.passed and r.report.flipped_faces == 0
