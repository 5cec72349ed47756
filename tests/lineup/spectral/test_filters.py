"""Chebyshev filters: the recurrence against the eigen-expansion, bounds, KPM counts."""

from __future__ import annotations

import numpy as np
import pytest

from lineup.mesh import Mesh
from lineup.spectral import filters as fl
from lineup.spectral import project
from lineup.spectral.laplacian import operator


@pytest.fixture(scope="module")
def setup(knight: Mesh, knight_full):
    b = knight_full
    op = operator(knight)
    return knight, b, fl.SymmetricForm(op.L, op.mass)


def test_recurrence_equals_eigen_expansion(setup) -> None:
    """sum_j a_j T_j(B) X == E diag(p(x_i)) E^T M X for any coefficients."""
    mesh, b, form = setup
    lmax = 1.05 * b.eigenvalues[-1]
    rng = np.random.default_rng(0)
    coeffs = rng.normal(size=25) / np.arange(1, 26)
    X = rng.normal(size=(mesh.n_vertices, 3))
    got = fl.apply_series(form, X, coeffs, lmax)
    p = fl.evaluate_series(coeffs, 2 * b.eigenvalues / lmax - 1)
    expect = b.eigenvectors @ (p[:, None] * project(b, X))
    np.testing.assert_allclose(got, expect, atol=1e-9 * np.abs(expect).max())


def test_chebyshev_polynomials_are_cosines() -> None:
    x = np.linspace(-1, 1, 7)
    for j in range(6):
        e = np.zeros(j + 1)
        e[j] = 1
        np.testing.assert_allclose(fl.evaluate_series(e, x), np.cos(j * np.arccos(x)), atol=1e-13)


def test_damped_step_is_a_monotone_roll_off() -> None:
    deg = 300
    coeffs = fl.step_coefficients(0.2, deg)
    x = np.linspace(-1, 1, 4001)
    h = fl.evaluate_series(coeffs, x)
    # Jackson damping = convolution with a positive kernel: no Gibbs overshoot
    assert h.min() >= -1e-9 and h.max() <= 1 + 1e-9
    far = 20 * np.pi / deg
    assert np.all(np.abs(h[x < 0.2 - far] - 1) < 1e-3)
    assert np.all(np.abs(h[x > 0.2 + far]) < 1e-3)
    assert h[np.searchsorted(x, 0.2)] == pytest.approx(0.5, abs=0.05)
    # undamped coefficients are the plain Fourier-Chebyshev series (they ring)
    raw = fl.evaluate_series(fl.step_coefficients(0.2, deg, damped=False), x)
    assert raw.max() > 1.05


def test_spectral_bound_is_an_upper_bound(setup) -> None:
    _, b, form = setup
    lmax = b.eigenvalues[-1]
    bound = fl.spectral_bound(form)
    assert bound >= lmax
    absrow = np.asarray(abs(form.L).sum(axis=1)).ravel()
    assert bound <= np.max((absrow + form.L.diagonal()) / form.mass) * (1 + 1e-12)


def test_moments_and_eigenvalue_count(setup) -> None:
    mesh, b, form = setup
    lmax = fl.spectral_bound(form)
    mu = fl.chebyshev_moments(form, lmax, 60, probes=32)
    assert mu[0] == mesh.n_vertices  # z^T z = n for Rademacher probes
    exact = np.cos(np.arange(61)[:, None] * np.arccos(2 * b.eigenvalues / lmax - 1)).sum(axis=1)
    # Hutchinson error ~ sqrt(2 ||T_j||_F^2 / probes) <= sqrt(2 n / probes)
    assert np.all(np.abs(mu - exact) <= 5 * np.sqrt(2 * mesh.n_vertices / 32))
    for index in (50, 200, 400):
        lam = fl.eigenvalue_at_index(form, index, lmax)
        count = int((b.eigenvalues <= lam).sum())
        assert abs(count - index) <= 4 * np.sqrt(2 * index / fl.DEFAULT_PROBES) + 5, index
