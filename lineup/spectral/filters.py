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
  2006 / Di Napoli, Polizzi & Saad 2016) and inverts it -- where a sparse ``LDL^T`` is
  not affordable. Where it is, :func:`locate_cut` makes the cut *exact*: by Sylvester's
  law of inertia the number of negative pivots of ``L - sigma M`` is the number of
  eigenvalues below ``sigma`` (Parlett, "The Symmetric Eigenvalue Problem", Sec. 3.3),
  so a root search on that count puts the cut between the eigenvalues of modes
  ``index - 1`` and ``index``, exactly where the exact route cuts.

**Rational variant** (:class:`StepFilter` ``kind="rational"``). A polynomial in ``A``
resolves eigenvalues near the cut to about ``(pi / p) sqrt(lam_c (lam_max - lam_c))``;
meshes with a few tiny triangles have ``lam_max`` thousands of times the cut (the
built-in cars: 8.5e6 against 1.2e3 at mode 3000), where that needs tens of thousands of
degrees. The same Chebyshev step in ``T = (L + s M)^-1 M`` -- same eigenvectors,
eigenvalues ``mu = 1 / (lambda + s)`` in ``(0, 1/s]`` for ``lambda >= 0``, so the range is
known exactly -- with ``s = lam_c`` puts the cut at the middle of the range and
resolves ``2 pi lam_c / p`` whatever ``lam_max`` is, at the price of one sparse
Cholesky-like factorisation and two triangular solves per degree (about 5x a sparse
product on the car). :func:`step_filter` picks the rational form when
``lam_max / lam_c > RATIONAL_RATIO`` (where the two resolutions per unit of work cross)
and the factorisation is affordable.

**A-posteriori error** (:meth:`StepFilter.bound`). The damped step ``h`` is a
convolution of the step with the positive Jackson kernel: ``0 <= h <= 1``, monotone,
``h = 1/2`` at the cut. So for every eigenvalue, with ``chi`` the hard cut,
``|h - chi| = min(h, 1 - h) <= 2 h (1 - h)``, and for ``y = h(A) r``

    ||h(A) r - chi(A) r||_M^2 = sum_i (h_i - chi_i)^2 c_i^2
                              <= sum_i (2 h_i (1 - h_i))^2 c_i^2 = ||2 (y - h(A) y)||_M^2,

one more filter pass. The bound is rigorous when the cut is located exactly (the
inertia count); with the stochastic KPM cut the modes within its uncertainty are
added as the energy of a band-pass around the cut.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only; scipy is imported where it is used
    import scipy.sparse as sp

#: Default polynomial degree of the fast route's step filter.
DEFAULT_DEGREE = 300
#: Rademacher probe vectors for the eigenvalue-count estimate.
DEFAULT_PROBES = 24
#: Largest n for which the cut is located exactly by sparse LDL^T inertia counts
#: (fill of the car, n = 6146: 0.27 M entries, 12 ms per count).
COUNT_MAX_N = 60_000
#: ``lam_max / lam_cut`` above which the rational filter resolves the cut better per
#: unit of work (resolution ratio ``sqrt(lam_max / lam_c) / 2`` against a solve costing
#: ~5 sparse products, measured on the car).
RATIONAL_RATIO = 100.0
#: Starting degree of the rational filter (built-in car at mode 3000: estimate 1.9e-4
#: of the diagonal at 50, 1.3e-4 at 100, 8.7e-5 at 200); ``route="auto"`` raises it
#: from there as its estimate requires.
RATIONAL_DEGREE = 60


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

    return _recurrence(b_op, X, coeffs)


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
    return _invert_count(grid, counts, float(index), lmax)


def count_below(form: SymmetricForm, sigma: float) -> int:
    """Exact number of eigenvalues of ``L e = lambda M e`` below ``sigma`` (Sylvester).

    ``L - sigma M = P^T L D L^T P`` by a sparse factorisation with *diagonal* pivots
    only (SuperLU in symmetric mode, ``diag_pivot_thresh=0``), so ``D = diag(U)`` is
    congruent to ``L - sigma M`` and its negative entries count the eigenvalues below
    ``sigma``. Raises ``RuntimeError`` if SuperLU pivoted off the diagonal anyway.
    """
    import scipy.sparse as sp  # lazy: a cached basis's line-up never needs scipy
    import scipy.sparse.linalg as spla  # lazy: as scipy.sparse

    A = (form.L - sp.diags(sigma * form.mass)).tocsc()
    lu = spla.splu(
        A,
        permc_spec="MMD_AT_PLUS_A",
        diag_pivot_thresh=0.0,
        options={"SymmetricMode": True},
    )
    if not np.array_equal(lu.perm_r, lu.perm_c):
        raise RuntimeError("LDL^T inertia count: SuperLU pivoted off the diagonal")
    return int(np.count_nonzero(lu.U.diagonal() < 0.0))


@dataclass(frozen=True)
class Cut:
    """Where the fast route cuts: ``lam`` with ``index`` eigenvalues below it.

    ``exact``: located by inertia counts (``lam`` lies strictly between the eigenvalues
    of modes ``index - 1`` and ``index``); otherwise the KPM estimate, uncertain by
    about ``spread`` modes, bracketed by ``[lam_lo, lam_hi]``.
    """

    lam: float
    index: int
    exact: bool
    lam_lo: float
    lam_hi: float
    counts: int = 0


def locate_cut(
    form: SymmetricForm,
    index: int,
    lmax: float,
    *,
    degree: int = DEFAULT_DEGREE,
    probes: int = DEFAULT_PROBES,
    exact: bool | None = None,
    max_counts: int = 40,
) -> Cut:
    """The eigenvalue cut below mode ``index``: inertia counts, or a KPM estimate.

    ``exact=None`` counts exactly when ``n <= COUNT_MAX_N``: regula falsi on the
    integer count ``N(sigma)`` (Illinois variant), started from Weyl's law
    ``N(lambda) ~ area lambda / (4 pi)`` and stopped when ``N(sigma) == index`` --
    ~4-8 factorisations on the cars, where bisection from a KPM bracket took 15 and
    the KPM moments themselves cost as much again. Otherwise the KPM estimate,
    uncertain by ``sqrt(2 index / probes)`` modes (one sigma), with a +-3 sigma bracket.
    """
    if exact is None:
        exact = form.n <= COUNT_MAX_N
    if not exact:
        mu = chebyshev_moments(form, lmax, degree, probes, 0)
        grid = np.linspace(0.0, lmax, 4 * degree + 1)
        counts = np.maximum.accumulate(eigenvalue_count(mu, lmax, grid))
        guess = _invert_count(grid, counts, float(index), lmax)
        spread = 3.0 * np.sqrt(2.0 * max(index, 1) / probes) + 2.0
        lam_lo = _invert_count(grid, counts, max(index - spread, 0.0), lmax)
        lam_hi = _invert_count(grid, counts, index + spread, lmax)
        return Cut(guess, index, False, lam_lo, lam_hi)
    target = index + 0.5  # aim at the middle of the interval where N == index
    used = 0

    def count(sig: float) -> int:
        nonlocal used
        used += 1
        return count_below(form, sig)

    lam = min(4.0 * np.pi * max(index, 1) / float(form.mass.sum()), 0.5 * lmax)
    c = count(lam)
    if c == index:
        return Cut(lam, index, True, lam, lam, used)
    lo, c_lo, hi, c_hi = (lam, c, lmax, form.n) if c < index else (0.0, 0, lam, c)
    # the second point by proportionality (N roughly linear in lambda from 0)
    lam = float(np.clip(lam * target / max(c, 1), 0.0, lmax))
    side = 0
    while used < max_counts:
        if not lo < lam < hi:
            lam = 0.5 * (lo + hi)
        c = count(lam)
        if c == index:
            return Cut(lam, index, True, lo, hi, used)
        if c < index:
            lo, c_lo = lam, c
            if side == -1:
                c_hi = c_lo + 0.5 * (c_hi - c_lo)  # Illinois: halve the stale end's weight
            side = -1
        else:
            hi, c_hi = lam, c
            if side == 1:
                c_lo = c_hi - 0.5 * (c_hi - c_lo)
            side = 1
        frac = (target - c_lo) / max(c_hi - c_lo, 1e-12)
        lam = lo + float(np.clip(frac, 0.02, 0.98)) * (hi - lo)
    return Cut(lam, index, False, lo, hi, used)


def _invert_count(grid: np.ndarray, counts: np.ndarray, target: float, lmax: float) -> float:
    if target <= counts[0]:
        return float(grid[0])
    if target >= counts[-1]:
        return float(lmax)
    pos = int(np.searchsorted(counts, target))
    c0, c1 = counts[pos - 1], counts[pos]
    frac = 0.0 if c1 == c0 else (target - c0) / (c1 - c0)
    return float(grid[pos - 1] + frac * (grid[pos] - grid[pos - 1]))


def m_norm(mass: np.ndarray, X: np.ndarray) -> float:
    """``||X||_M = sqrt(sum_i m_i |x_i|^2)`` (rows of ``X`` are vertices)."""
    X = X.reshape(X.shape[0], -1)
    return float(np.sqrt(np.einsum("i,ij,ij->", mass, X, X)))


def _recurrence(b_op: Callable[[np.ndarray], np.ndarray], X: np.ndarray,
                coeffs: np.ndarray) -> np.ndarray:
    """``sum_j a_j T_j(B) X`` for an operator ``B`` with spectrum in ``[-1, 1]``."""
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


@dataclass(eq=False)
class StepFilter:
    """The Jackson-damped low-pass ``h(A)`` "keep ``lambda < lam_cut``", ready to apply.

    ``kind="polynomial"``: a series in ``B = (2 / lam_max) A - I``; ``"rational"``: a
    series in ``B = 2 s (L + s M)^-1 M - I`` with ``s = lam_cut`` (see the module
    docstring). Both are functions of ``A``: same eigenvectors, ``0 <= h <= 1``,
    ``h(lam_cut) = 1/2``.
    """

    form: SymmetricForm
    coeffs: np.ndarray
    b_op: Callable[[np.ndarray], np.ndarray]
    kind: str
    lam_cut: float
    lmax: float = 0.0

    @property
    def degree(self) -> int:
        return len(self.coeffs) - 1

    def apply(self, X: np.ndarray) -> np.ndarray:
        return _recurrence(self.b_op, np.asarray(X, dtype=np.float64), self.coeffs)

    def transfer(self, lam: np.ndarray) -> np.ndarray:
        """``h(lambda)`` for eigenvalues ``lam`` (what the filter does to each mode)."""
        lam = np.asarray(lam, dtype=np.float64)
        if self.kind == "rational":
            x = 2.0 * self.lam_cut / (lam + self.lam_cut) - 1.0
        else:
            x = 2.0 * lam / self.lmax - 1.0
        return evaluate_series(self.coeffs, x)

    def bound(self, y: np.ndarray) -> float:
        """``||2 (y - h(A) y)||_M``, which bounds ``||h(A) r - chi(A) r||_M`` for ``y = h(A) r``."""
        return 2.0 * m_norm(self.form.mass, y - self.apply(y))


def step_filter(
    form: SymmetricForm,
    lam_cut: float,
    lmax: float,
    degree: int | None = None,
    kind: str | None = None,
) -> StepFilter:
    """The low-pass at ``lam_cut``: polynomial, or rational for stiff spectra (see above)."""
    import scipy.sparse as sp  # lazy: a cached basis's line-up never needs scipy
    import scipy.sparse.linalg as spla  # lazy: as scipy.sparse

    if kind is None:
        stiff = lmax > RATIONAL_RATIO * max(lam_cut, 1e-300)
        kind = "rational" if stiff and form.n <= COUNT_MAX_N else "polynomial"
    if kind == "rational":
        deg = RATIONAL_DEGREE if degree is None else int(degree)
        s = float(lam_cut)
        K = (form.L + sp.diags(s * form.mass)).tocsc()
        # L + s M is symmetric positive definite: diagonal pivots in a fill-reducing
        # symmetric order are stable
        lu = spla.splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
        mass = form.mass

        def b_rat(Y: np.ndarray) -> np.ndarray:
            MY = Y * mass.reshape((-1,) + (1,) * (Y.ndim - 1))
            return 2.0 * s * lu.solve(MY) - Y

        # keep mu = 1 / (lambda + s) >= 1 / (2 s), i.e. x >= 0: one minus the low step
        coeffs = -step_coefficients(0.0, deg)
        coeffs[0] += 1.0
        return StepFilter(form, coeffs, b_rat, "rational", s, 0.0)
    deg = DEFAULT_DEGREE if degree is None else int(degree)
    coeffs = step_coefficients(2.0 * lam_cut / lmax - 1.0, deg)

    def b_poly(Y: np.ndarray) -> np.ndarray:
        return (2.0 / lmax) * form.apply_a(Y) - Y

    return StepFilter(form, coeffs, b_poly, "polynomial", float(lam_cut), float(lmax))
