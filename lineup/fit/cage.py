"""A cage-based morphable prior: a trilinear free-form deformation of the family.

The morphable model of :mod:`.morph` places the family's shape space with a per-axis
scale and translation (6 degrees of freedom). Cars differ by more than that at the
large scale -- a taller cabin over a shorter nose, a tapered rear -- and the fit's
correspondence error is almost all there: on re-meshed Umetani cars 81-82 % of the
error's energy lies in the first 10 Laplacian eigenmodes of the car (measured,
docs/fit.md), a global tangential slide of the vertices that a surface distance
cannot see. This model replaces the per-axis scale with a *trilinear cage* (the
free-form deformation of Sederberg & Parry 1986), 8 corners and 24 degrees of
freedom, and puts the family's modes in the cage's parameter space:

    X_i = H_C(mu_i + sum_k b_k M_ki),   H_C(q) = sum_c w_c(q) C_c,
    w_c(q) = prod_a (q_a if bit_a(c) else 1 - q_a)

``C`` are the cage corners, ``mu`` and ``M_k`` the mean and the principal modes of the
members' parameter coordinates (each member's vertices through the inverse of *its
own* cage), ``b`` the mode coefficients with the Gaussian prior of :mod:`.morph`.
The cage corners of a member are its vertices at the 8 corners of the family: the
vertices of the mean shape that reach farthest along the 8 cube diagonals
``(+-1, +-1, +-1)`` of the template frame (its support points in those directions), so
the corners mean the same spot on every member.

Where those vertices are, on *every* member, that member's own support points
(``CageModel.anchored``), the corners are a property of the surface alone and are read
off the input: the input's points farthest along the same diagonals, found without any
correspondence. That is the case of the Umetani cars (a quad cube wrapped onto each
car; its 8 corners, vertices 0-7, are the car's support points along the diagonals on
all 6 cars, exactly), and it matters because ICP cannot place the corners: a
tangential slide changes the distances only at second order, and the fitted corners
were 0.6-6 % of the diagonal off (docs/fit.md).

ICP alternates two linear least-squares problems on the weighted targets of
:mod:`.targets`: the corners for fixed ``b`` (``X`` is linear in ``C``; skipped when
the corners are given), and ``b`` for fixed corners by one Gauss-Newton step
(``dX_i / db_k = J_i M_ki``, ``J_i`` the cage's Jacobian at the vertex's parameter
point).

After the fit, :func:`along_lines` uses the same parameter space once more: each
vertex's members lie almost on one line of it (:class:`VertexLines`), and with the
corners read off the input each vertex is moved along its line to where the line
crosses the input -- a place found without correspondence (docs/fit.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .morph import MorphFit
from .roots import illinois
from .surface import Surface
from .targets import icp_targets, with_landmarks

#: The 8 corners as bits (lateral, up, forward), in the order of ``corner_weights``.
BITS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=bool)


def corner_weights(Q: np.ndarray) -> np.ndarray:
    """Trilinear weights ``(n, 8)`` of parameter points ``Q (n, 3)``."""
    f = np.where(BITS[None], Q[:, None, :], 1.0 - Q[:, None, :])  # (n, 8, 3)
    return f.prod(axis=2)


def cage_jacobian(C: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``dH_C / dq`` at ``Q``: ``(n, 3, 3)``, rows the world axes."""
    f = np.where(BITS[None], Q[:, None, :], 1.0 - Q[:, None, :])  # (n, 8, 3)
    sgn = np.where(BITS, 1.0, -1.0)  # d f_a / d q_a
    J = np.empty((len(Q), 3, 3))
    for a in range(3):
        others = [b for b in range(3) if b != a]
        dw = sgn[None, :, a] * f[:, :, others[0]] * f[:, :, others[1]]  # (n, 8)
        J[:, :, a] = dw @ C
    return J


def invert_cage(C: np.ndarray, X: np.ndarray, iterations: int = 30) -> np.ndarray:
    """Parameter points ``Q`` with ``H_C(Q) = X`` (Newton; the cage must not fold)."""
    Q = np.full((len(X), 3), 0.5)
    tol = 1e-13 * max(float(np.linalg.norm(np.ptp(C, axis=0))), 1e-300)
    for _ in range(iterations):
        r = corner_weights(Q) @ C - X
        if not np.abs(r).max() > tol:  # converged (quadratically); NaN goes on and fails
            break
        Q = Q - np.linalg.solve(cage_jacobian(C, Q), r[..., None])[..., 0]
    return Q


#: The 8 cube diagonals ``(+-1, +-1, +-1)`` in the template frame, in the order of BITS.
DIAGONALS = 2.0 * BITS - 1.0


def support_points(points: np.ndarray) -> np.ndarray:
    """The indices of ``points`` farthest along the 8 cube diagonals (``DIAGONALS``)."""
    return np.argmax(np.asarray(points) @ DIAGONALS.T, axis=0).astype(np.int64)


def corner_vertices(mean: np.ndarray) -> np.ndarray:
    """The vertices of ``mean`` farthest along the 8 cube diagonals of the template
    frame (its support points in those directions; see :class:`CageModel`)."""
    return support_points(mean)


def anchored(members: np.ndarray, ids: np.ndarray, rtol: float = 1e-9) -> bool:
    """Whether the corner vertices ``ids`` are, on *every* member ``(m, n, 3)``, that
    member's own support points along the cube diagonals (to ``rtol`` of its size).

    Then the corners are a property of the surface alone -- the point of the surface
    farthest along each diagonal -- and can be read off a new car without any
    correspondence (:func:`fit_cage`'s ``corners``).
    """
    for m in members:
        h = m @ DIAGONALS.T  # (n, 8) heights along the diagonals
        size = float(np.linalg.norm(np.ptp(m, axis=0)))
        if (h.max(axis=0) - h[ids, np.arange(8)] > rtol * size).any():
            return False
    return True


@dataclass(frozen=True)
class CageModel:
    """Corner vertex ids ``(8,)``, mean parameter points ``(n, 3)``, modes ``(k, n, 3)``
    and their standard deviations ``(k,)``."""

    corners: np.ndarray
    mean: np.ndarray
    modes: np.ndarray
    sigma: np.ndarray
    faces: np.ndarray
    anchored: bool = False

    @classmethod
    def from_members(
        cls, members: Sequence[np.ndarray], faces: np.ndarray, energy: float = 0.999
    ) -> CageModel | None:
        """PCA of the members' parameter points; ``None`` when the cage is unusable
        (fewer than two members, repeated corners, or a member whose cage folds)."""
        if len(members) < 2:
            return None
        A = np.stack([np.asarray(m, dtype=np.float64) for m in members])
        ids = corner_vertices(A.mean(axis=0))
        if len(np.unique(ids)) < 8:
            return None
        Q = []
        for m in A:
            q = invert_cage(m[ids], m)
            size = float(np.linalg.norm(np.ptp(m, axis=0)))
            if (
                not np.isfinite(q).all()
                or np.abs(corner_weights(q) @ m[ids] - m).max() > 1e-6 * size
            ):
                return None
            Q.append(q)
        P = np.stack(Q)
        mean = P.mean(axis=0)
        X = (P - mean).reshape(len(P), -1)
        _, s, Vt = np.linalg.svd(X, full_matrices=False)
        var = s**2
        cum = np.cumsum(var) / max(var.sum(), 1e-300)
        # parameter points are dimensionless (the cage is the unit cube): below 1e-8 per
        # vertex a mode is rounding noise, not a shape difference
        keep = (s > 1e-8 * np.sqrt(X.shape[1])) & (
            np.arange(len(var)) <= np.searchsorted(cum, energy)
        )
        k = int(keep.sum())
        sigma = s[:k] / np.sqrt(len(P) - 1)
        return cls(ids, mean, Vt[:k].reshape(k, len(mean), 3), sigma, faces, anchored(A, ids))

    @property
    def k(self) -> int:
        return int(self.sigma.shape[0])

    def shape(self, b: np.ndarray) -> np.ndarray:
        """Parameter points for coefficients ``b``."""
        return self.mean + np.tensordot(b, self.modes, axes=1)


def fit_cage(
    model: CageModel,
    surface: Surface,
    samples: np.ndarray,
    sample_normals: np.ndarray,
    start: np.ndarray,
    *,
    iterations: int = 20,
    prior: float = 1e-3,
    landmarks: tuple[np.ndarray, np.ndarray, float] | None = None,
    corners: np.ndarray | None = None,
) -> MorphFit:
    """ICP fit of the cage model from the vertices ``start`` (the morphable fit).

    The corners start at the least-squares cage of ``start`` at ``b = 0``, or are
    ``corners (8, 3)`` and stay there (the input's support points of an anchored
    model: the corner vertices' parameter points are the unit cube's corners in every
    member, so the modes do not move them and ``X[model.corners] == corners``). ``prior`` is
    the Gaussian prior's weight relative to the total data weight, as in
    :func:`.morph.fit_morph`; ``landmarks = (vertex ids, points, weight)`` pull as
    there. Returns a :class:`.morph.MorphFit` whose ``scale`` is the
    cage ``(8, 3)`` and ``translation`` zeros.
    """
    b = np.zeros(model.k)
    Q = model.shape(b)
    Wc = corner_weights(Q)
    C = (
        np.linalg.lstsq(Wc, start, rcond=None)[0]
        if corners is None
        else np.array(corners, dtype=np.float64)
    )
    X = Wc @ C
    floor = 0.05 * float(np.linalg.norm(np.ptp(samples, axis=0)))
    res = np.inf
    for it in range(iterations):
        tg = icp_targets(
            X,
            model.faces,
            surface,
            samples,
            sample_normals,
            floor=floor if it < iterations // 2 else floor / 3,
        )
        W, T = with_landmarks(tg.weight, tg.point, landmarks)
        res = float(tg.forward_distance.mean())
        if corners is None:
            AtW = Wc.T * W  # corners for fixed b: X = Wc C is linear in C
            C = np.linalg.solve(AtW @ Wc + 1e-12 * max(W.sum(), 1.0) * np.eye(8), AtW @ T)
            X = Wc @ C
        if model.k:  # b for fixed corners: one Gauss-Newton step
            G = np.einsum("ijk,mik->ijm", cage_jacobian(C, Q), model.modes).reshape(-1, model.k)
            w3 = np.repeat(W, 3)
            rhs = (T - X).reshape(-1) + G @ b
            reg = prior * W.sum() / np.maximum(model.sigma, 1e-12) ** 2
            GtW = G.T * w3
            b = np.linalg.solve(GtW @ G + np.diag(reg), GtW @ rhs)
            Q = model.shape(b)
            Wc = corner_weights(Q)
            X = Wc @ C
    return MorphFit(b, C, np.zeros(3), X, res)


@dataclass(frozen=True)
class VertexLines:
    """Each vertex's line in the cage's parameter space: the members' mean parameter
    point ``mean (n, 3)``, the principal direction of their spread ``direction (n, 3)``
    (unit) and the standard deviation along it ``sd (n,)``.

    On the Umetani cars a vertex's parameter points across the members lie almost on
    one line (3 % of their variance off it, docs/fit.md): a vertex is placed by one
    number along a line of the cage. The per-vertex covariance of the members' parameter
    points is ``sum_k sigma_k^2 M_ki M_ki^T`` (the PCA of :class:`CageModel` keeps 99.9 %
    of it), and its leading eigenvector is the line.
    """

    mean: np.ndarray
    direction: np.ndarray
    sd: np.ndarray

    @classmethod
    def from_model(cls, model: CageModel) -> VertexLines:
        if model.k == 0:
            n = len(model.mean)
            return cls(model.mean, np.tile([1.0, 0.0, 0.0], (n, 1)), np.zeros(n))
        cov = np.einsum("k,kni,knj->nij", model.sigma**2, model.modes, model.modes)
        w, v = np.linalg.eigh(cov)  # ascending: the last is the principal direction
        return cls(model.mean, v[:, :, -1], np.sqrt(np.maximum(w[:, -1], 0.0)))


def along_lines(
    lines: VertexLines,
    corners: np.ndarray,
    X: np.ndarray,
    surface: Surface,
    *,
    span: float = 6.0,
    count: int = 13,
    refine: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """Move each vertex along its line (in the cage ``corners``) onto ``surface``.

    A vertex of ``X`` has the parameter point ``q = H_C^-1(x)`` and the line coordinate
    ``s0 = (q - mean) . direction``; its line is the curve ``s -> H_C(mean + s
    direction)`` in the world (straight where the cage is a parallelepiped). The signed
    distance to the surface is sampled at ``count`` points ``s0 + t sd``, ``t`` in
    ``[-span, span]``; of the sign changes the one nearest ``s0`` is taken and refined by
    ``refine`` steps of regula falsi (Illinois; exact on a plane through an affine
    cage, superlinear elsewhere). So a vertex keeps the family's one-number placement
    along its line and lands on the surface: where ``X`` slid tangentially (the prior's
    error: global, tangential, docs/fit.md) the line, fixed by the read-off corners,
    does not.

    Returns the moved vertices and ``ok (n,)``: whether a crossing was found (the others
    are returned as they were).
    """
    n = len(X)
    C = np.asarray(corners, dtype=np.float64)
    q = invert_cage(C, X)
    s0 = np.einsum("ni,ni->n", q - lines.mean, lines.direction)
    s0 = np.where(np.isfinite(s0), s0, 0.0)
    t = np.linspace(-span, span, count)
    S = s0[:, None] + t[None, :] * lines.sd[:, None]  # (n, count)
    r = np.arange(n)
    f = surface.signed_distance(_on_line(lines, C, np.repeat(r, count), S.reshape(-1)))
    f = f.reshape(n, count)
    a, b = f[:, :-1], f[:, 1:]
    cross = (np.sign(a) != np.sign(b)) & (lines.sd[:, None] > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(a != b, a / (a - b), 0.0)
    guess = S[:, :-1] + frac * (S[:, 1:] - S[:, :-1])
    j = np.argmin(np.where(cross, np.abs(guess - s0[:, None]), np.inf), axis=1)
    ok = cross[r, j]
    lo, hi, flo, fhi = S[r, j], S[r, j + 1], a[r, j], b[r, j]
    s = illinois(lambda idx, sm: surface.signed_distance(_on_line(lines, C, idx, sm)),
                 np.where(ok, guess[r, j], s0), lo, hi, flo, fhi, ok, refine)
    Z = np.where(ok[:, None], _on_line(lines, C, r, s), X)
    return Z, ok


def blend_crossings(Z: np.ndarray, X: np.ndarray, keep: float) -> np.ndarray:
    """``(1 - keep) Z + keep X``: the crossings ``Z`` of :func:`along_lines` pulled back
    towards the vertices ``X`` they started from.

    Two estimates of a vertex's place on the surface with errors ``e_Z`` (the line's:
    the input car off the members' line) and ``e_X`` (the prior's tangential slide, what
    the line step corrects): where the two are independent with variances ``v_Z`` and
    ``v_X``, the convex combination of least variance keeps ``v_Z / (v_Z + v_X)`` of
    ``X``. On a planar piece of the surface the blend stays on it; elsewhere it is off by
    the sagitta of the chord, which the projection after the line step removes.
    """
    return (1.0 - keep) * np.asarray(Z, dtype=np.float64) + keep * np.asarray(X, dtype=np.float64)


def _on_line(lines: VertexLines, C: np.ndarray, idx: np.ndarray, s: np.ndarray) -> np.ndarray:
    """World points ``H_C(mean_i + s direction_i)`` of vertices ``idx``."""
    return corner_weights(lines.mean[idx] + s[:, None] * lines.direction[idx]) @ C
