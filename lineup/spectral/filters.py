"""Chebyshev polynomial filters of ``A = M^-1 L`` (the fast route, Hammond et al. 2011).

A spectral filter ``h(A) X = sum_i h(lambda_i) e_i e_i^T M X`` needs every eigenpair if
done exactly. Hammond, Vandergheynst & Gribonval ("Wavelets on graphs via spectral
graph theory", ACHA 2011) approximate ``h`` on ``[0, lambda_max]`` by a truncated
Chebyshev series and apply it with the three-term recurrence

    T_0 = X,  T_1 = B X,  T_{j+1} = 2 B T_j - T_{j-1},   B = (2 / lambda_max) A - I,

which costs one sparse product per degree and no eigenvectors at all. Here ``h`` is
the low-pass step "keep eigenvalues <= lambda_cut" (the upper end of a style band),
whose Chebyshev coefficients are closed-form (``c_0 = (pi - t)/pi``,
``c_j = -2 sin(j t) / (pi j)``, ``t = arccos x_cut``), multiplied by the Jackson damping
factors (Jackson kernel, Weisse et al. 2006) so the polynomial is a *smooth*,
overshoot-free roll-off rather than a Gibbs-ringing step: that roll-off is the ramp of
the paper's non-binary weights.

Two ingredients come from cheap iterations instead of a solve:

* ``lambda_max``: :func:`spectral_bound`, a few Lanczos steps on the symmetric form
  ``S = M^-1/2 L M^-1/2`` (largest Ritz value plus the last residual norm, capped by the
  Gershgorin bound);
* ``lambda_cut`` for a *mode index* (the paper's "3000"): :func:`eigenvalue_at_index`
  estimates the eigenvalue counting function with the kernel polynomial method
  (stochastic trace of the same damped step with Rademacher probes, Weisse et al.
  2006 / Di Napoli, Polizzi & Saad 2016) and inverts it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

#: Default polynomial degree of the fast route's step filter.
DEFAULT_DEGREE = 300
#: Rademacher probe vectors for the eigenvalue-count estimate.
DEFAULT_PROBES = 24


def jackson(degree: int) -> np.ndarray:
    """Jackson damping factors ``g_0..g_p`` (Weisse et al. 2006, Eq. 71)."""
    p = degree + 2  # N + 1 with N = degree + 1 moments
    j = np.arange(degree + 1)
    a = np.pi / p
    return ((p - j) * np.cos(a * j) + np.sin(a * j) / np.tan(a)) / p


def step_coefficients(x_cut: float, degree: int, *, damped: bool = True) -> np.ndarray:
    """Chebyshev coefficients of ``h(x) = 1 for x <= x_cut, 0 above`` on ``[-1, 1]``.

    Returned as ``a_j`` with ``h(x) ~ sum_j a_j T_j(x)`` (``a_0`` already halved).
    """
    t = float(np.arccos(np.clip(x_cut, -1.0, 1.0)))
    j = np.arange(1, degree + 1)
    a = np.empty(degree + 1)
    a[0] = (np.pi - t) / np.pi
    a[1:] = -2.0 * np.sin(j * t) / (np.pi * j)
    if damped:
        a *= jackson(degree)
    return a


def evaluate_series(coeffs: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``sum_j a_j T_j(x)`` for scalar ``x`` values (what the filter does to a mode)."""
    x = np.asarray(x, dtype=np.float64)
    return np.polynomial.chebyshev.chebval(x, coeffs)


@dataclass(frozen=True, eq=False)
class SymmetricForm:
    """``A = M^-1 L`` restricted to vertices with mass, and its symmetric twin ``S``."""

    L: sp.csr_matrix
    mass: np.ndarray

    @property
    def n(self) -> int:
        return int(self.mass.shape[0])

    def apply_a(self, X: np.ndarray) -> np.ndarray:
        return (self.L @ X) / self.mass.reshape((-1,) + (1,) * (X.ndim - 1))

    def apply_s(self, X: np.ndarray) -> np.ndarray:
        d = (1.0 / np.sqrt(self.mass)).reshape((-1,) + (1,) * (X.ndim - 1))
        return d * (self.L @ (d * X))


def spectral_bound(form: SymmetricForm, iters: int = 30, seed: int = 0) -> float:
    """An upper bound of ``lambda_max(M^-1 L)`` from ``iters`` Lanczos steps.

    ``theta_max + beta_m`` (largest Ritz value plus the norm of the last Lanczos
    residual) bounds the spectrum from above in practice (Zhou & Saad 2007); it is
    capped by the Gershgorin bound ``max_i (L_ii + sum_j |L_ij|) / M_i``, which is
    rigorous.
    """
    n = form.n
    absrow = np.asarray(abs(form.L).sum(axis=1)).ravel()
    gersh = float(np.max((absrow + form.L.diagonal()) / form.mass))
    m = min(iters, n)
    rng = np.random.default_rng(seed)
    Q = np.zeros((n, m + 1))
    q = rng.standard_normal(n)
    Q[:, 0] = q / np.linalg.norm(q)
    alpha = np.zeros(m)
    beta = np.zeros(m)
    for j in range(m):
        w = form.apply_s(Q[:, j])
        alpha[j] = Q[:, j] @ w
        # full re-orthogonalisation: m is tiny, and it keeps the Ritz values honest
        w -= Q[:, : j + 1] @ (Q[:, : j + 1].T @ w)
        beta[j] = np.linalg.norm(w)
        if beta[j] < 1e-12 * max(abs(alpha[j]), 1.0):
            m = j + 1
            break
        Q[:, j + 1] = w / beta[j]
    T = np.diag(alpha[:m]) + np.diag(beta[: m - 1], 1) + np.diag(beta[: m - 1], -1)
    theta = float(np.linalg.eigvalsh(T)[-1])
    return min(theta + float(beta[m - 1]), gersh)


def apply_series(form: SymmetricForm, X: np.ndarray, coeffs: np.ndarray, lmax: float) -> np.ndarray:
    """``sum_j a_j T_j(B) X`` with ``B = (2/lmax) M^-1 L - I`` (three-term recurrence)."""
    X = np.asarray(X, dtype=np.float64)

    def b_op(Y: np.ndarray) -> np.ndarray:
        return (2.0 / lmax) * form.apply_a(Y) - Y

    t_prev = X
    out = coeffs[0] * X
    if len(coeffs) == 1:
        return out
    t_cur = b_op(X)
    out = out + coeffs[1] * t_cur
    for a in coeffs[2:]:
        t_next = 2.0 * b_op(t_cur) - t_prev
        out += a * t_next
        t_prev, t_cur = t_cur, t_next
    return out


def chebyshev_moments(
    form: SymmetricForm, lmax: float, degree: int, probes: int = DEFAULT_PROBES, seed: int = 0
) -> np.ndarray:
    """Stochastic moments ``mu_j ~ trace(T_j(B))`` for ``j = 0..degree`` (KPM).

    Uses the symmetric form and the doubling identities ``T_{2j} = 2 T_j^2 - 1`` and
    ``T_{2j+1} = 2 T_{j+1} T_j - T_1`` so only ``degree / 2`` block products are needed.
    """
    n = form.n
    rng = np.random.default_rng(seed)
    Z = rng.choice([-1.0, 1.0], size=(n, probes))

    def b_op(Y: np.ndarray) -> np.ndarray:
        return (2.0 / lmax) * form.apply_s(Y) - Y

    half = degree // 2 + 1
    mu = np.zeros(2 * half + 2)
    t_prev, t_cur = Z, b_op(Z)
    dots = [np.einsum("ij,ij->", Z, Z), np.einsum("ij,ij->", t_cur, Z)]
    mu[0], mu[1] = dots
    for j in range(1, half + 1):
        # here t_prev = T_{j-1} Z, t_cur = T_j Z
        mu[2 * j] = 2.0 * np.einsum("ij,ij->", t_cur, t_cur) - mu[0]
        t_next = 2.0 * b_op(t_cur) - t_prev
        mu[2 * j + 1] = 2.0 * np.einsum("ij,ij->", t_next, t_cur) - mu[1]
        t_prev, t_cur = t_cur, t_next
    return mu[: degree + 1] / probes


def eigenvalue_count(mu: np.ndarray, lmax: float, lam: np.ndarray) -> np.ndarray:
    """Estimated number of eigenvalues ``<= lam`` from KPM moments (Jackson damped)."""
    degree = len(mu) - 1
    x = np.clip(2.0 * np.asarray(lam, dtype=np.float64) / lmax - 1.0, -1.0, 1.0)
    t = np.arccos(x)
    j = np.arange(1, degree + 1)
    g = jackson(degree)
    count = g[0] * mu[0] * (np.pi - t) / np.pi
    count = count - (2.0 / np.pi) * (np.sin(np.outer(t, j)) / j) @ (g[1:] * mu[1:])
    return count


def eigenvalue_at_index(
    form: SymmetricForm,
    index: int,
    lmax: float,
    *,
    degree: int = DEFAULT_DEGREE,
    probes: int = DEFAULT_PROBES,
    seed: int = 0,
) -> float:
    """Estimate the eigenvalue with ``index`` eigenvalues below it (0-based mode index).

    The counting function is estimated on a fine grid and inverted by linear
    interpolation; its stochastic error is about ``sqrt(2 index / probes)`` modes.
    """
    mu = chebyshev_moments(form, lmax, degree, probes, seed)
    grid = np.linspace(0.0, lmax, 4 * degree + 1)
    counts = np.maximum.accumulate(eigenvalue_count(mu, lmax, grid))
    target = float(index)
    if target <= counts[0]:
        return float(grid[0])
    if target >= counts[-1]:
        return float(lmax)
    pos = int(np.searchsorted(counts, target))
    c0, c1 = counts[pos - 1], counts[pos]
    frac = 0.0 if c1 == c0 else (target - c0) / (c1 - c0)
    return float(grid[pos - 1] + frac * (grid[pos] - grid[pos - 1]))


def lowpass_filter(
    form: SymmetricForm,
    X: np.ndarray,
    lam_cut: float,
    lmax: float,
    degree: int = DEFAULT_DEGREE,
) -> np.ndarray:
    """``h(A) X`` with ``h`` the Jackson-damped step keeping eigenvalues ``<= lam_cut``."""
    coeffs = step_coefficients(2.0 * lam_cut / lmax - 1.0, degree)
    return apply_series(form, X, coeffs, lmax)
