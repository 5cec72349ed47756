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


def test_inertia_count_equals_the_dense_count(setup) -> None:
    """Sylvester: negative pivots of L - sigma M == eigenvalues below sigma."""
    _, b, form = setup
    vals = b.eigenvalues
    for i in (1, 7, 100, 250, 499):
        for sigma in (vals[i] * (1 - 1e-7), vals[i] * (1 + 1e-7), 0.5 * (vals[i] + vals[i + 1])):
            assert fl.count_below(form, sigma) == int((vals < sigma).sum())


@pytest.mark.parametrize("index", [1, 50, 250, 400])
def test_locate_cut_is_exact(setup, index) -> None:
    _, b, form = setup
    lmax = fl.spectral_bound(form)
    cut = fl.locate_cut(form, index, lmax)
    assert cut.exact and int((b.eigenvalues < cut.lam).sum()) == index
    approx = fl.locate_cut(form, index, lmax, exact=False)
    assert not approx.exact and approx.lam_lo <= approx.lam <= approx.lam_hi


@pytest.mark.parametrize(("kind", "degree"), [("polynomial", 20), ("polynomial", 80),
                                             ("polynomial", 300), ("rational", 20),
                                             ("rational", 100)])
def test_transition_bound_bounds_the_hard_cut_error(setup, kind, degree) -> None:
    """||h(A) r - chi(A) r||_M <= ||2 (h(A) r - h(A)^2 r)||_M, with chi the hard cut.

    Pointwise ``|h - chi| <= 2 h (1 - h)`` needs ``h >= 1/2`` exactly below the cut and
    ``<= 1/2`` above it: checked on the knight's whole spectrum, then the norms, with
    the true ``chi(A) r`` from the full eigenbasis. The filter itself equals the
    eigen-expansion of its transfer function (both kinds).
    """
    mesh, b, form = setup
    lmax = fl.spectral_bound(form)
    cut = fl.locate_cut(form, 250, lmax)
    filt = fl.step_filter(form, cut.lam, lmax, degree, kind)
    assert filt.kind == kind and filt.degree == degree
    h = filt.transfer(b.eigenvalues)
    chi = (b.eigenvalues < cut.lam).astype(float)
    assert np.all(np.abs(h - chi) <= 2 * h * (1 - h) + 1e-12)
    rng = np.random.default_rng(1)
    for R in (mesh.vertices, rng.normal(size=(mesh.n_vertices, 3))):
        y = filt.apply(R)
        C = project(b, R)
        np.testing.assert_allclose(y, b.eigenvectors @ (h[:, None] * C),
                                   atol=1e-9 * np.abs(y).max())
        hard = b.eigenvectors @ (chi[:, None] * C)
        true = fl.m_norm(form.mass, y - hard)
        bound = filt.bound(y)
        assert true <= bound * (1 + 1e-9)
        # and it is not vacuous: within a small factor of the truth
        assert bound <= 3 * true


def test_stiff_spectra_get_the_rational_filter(setup) -> None:
    """lam_max / lam_cut above RATIONAL_RATIO (a mesh with tiny triangles) -> rational."""
    _, b, form = setup
    lmax = fl.spectral_bound(form)
    lam = float(b.eigenvalues[250])
    assert fl.step_filter(form, lam, lmax).kind == "polynomial"  # knight: ratio ~ 4
    assert fl.step_filter(form, lmax / (2 * fl.RATIONAL_RATIO), lmax).kind == "rational"
