"""A morphable model of the prototype set, fitted first (the shape prior).

The members of a prototype set share one connectivity *and* its vertex semantics, so
their vertex arrays are points of one linear space; principal component analysis of
them (Blanz & Vetter 1999's morphable model, here over car bodies) gives the mean car
``mu`` and modes ``B_k`` with standard deviations ``sigma_k``. We fit

    X(alpha, s, t) = s * (mu + sum_k alpha_k B_k) + t        (s: per-axis scale)

to the input by ICP (:mod:`.targets`), alternating two linear least-squares problems:
``(alpha, t)`` for fixed ``s`` and ``(s, t)`` per axis for fixed ``alpha``, with the
Tikhonov prior ``rho * sum_k (alpha_k / sigma_k)^2`` (a Gaussian prior on the
coefficients). (Independent coefficients per axis, which would make the model
linear, fitted the surface better and the correspondence worse: measured.)
The per-axis scale is what lets five prototypes describe a car of any
length, width and height; the modes carry the rest (cabin position, hood length,
roof shape). The result is a plausible member of the family near the input: its
vertices already sit on the right parts (wheel arches on the wheels), which is what
keeps the vertex semantics through the free non-rigid stage that follows.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..errors import LineupInputError
from .surface import Surface
from .targets import icp_targets, with_landmarks

#: Centre the model at the nearest member only when it is this much nearer than the next.
NEAREST_RATIO = 0.55


@dataclass(frozen=True)
class MorphableModel:
    """Mean ``(n, 3)``, modes ``(k, n, 3)`` (unit norm) and their std devs ``(k,)``."""

    mean: np.ndarray
    modes: np.ndarray
    sigma: np.ndarray
    faces: np.ndarray
    members: tuple[np.ndarray, ...] = ()

    @classmethod
    def from_members(cls, members: Sequence[np.ndarray], faces: np.ndarray,
                     energy: float = 0.999) -> MorphableModel:
        """PCA of the members' vertex arrays, keeping ``energy`` of the variance."""
        if len(members) == 0:
            raise LineupInputError("a morphable model needs at least one member",
                                   code="empty-prototype-set")
        A = np.stack([np.asarray(m, dtype=np.float64) for m in members])
        mean = A.mean(axis=0)
        n = mean.shape[0]
        kept = tuple(A)
        if len(members) == 1:
            return cls(mean, np.zeros((0, n, 3)), np.zeros(0), faces, kept)
        X = (A - mean).reshape(len(members), -1)
        _, s, Vt = np.linalg.svd(X, full_matrices=False)
        var = s**2
        keep = var > 1e-12 * max(var.max(), 1e-300)
        cum = np.cumsum(var) / var.sum() if var.sum() > 0 else np.ones_like(var)
        keep &= np.arange(len(var)) <= np.searchsorted(cum, energy)
        k = int(keep.sum())
        sigma = s[:k] / np.sqrt(max(len(members) - 1, 1))
        return cls(mean, Vt[:k].reshape(k, n, 3), sigma, faces, kept)

    @property
    def k(self) -> int:
        return int(self.sigma.shape[0])

    def shape(self, alpha: np.ndarray) -> np.ndarray:
        return self.mean + np.tensordot(alpha, self.modes, axes=1)

    def centred_at(self, index: int) -> MorphableModel:
        """The same modes around member ``index`` instead of the mean."""
        return replace(self, mean=self.members[index])

    def scale_only(self, index: int) -> MorphableModel:
        """Member ``index`` alone (per-axis scale and translation, no modes)."""
        m = self.members[index]
        return MorphableModel(m, np.zeros((0, *m.shape)), np.zeros(0), self.faces, (m,))


@dataclass
class MorphFit:
    """Coefficients ``(k,)``, per-axis scale, translation and the fitted vertices."""

    alpha: np.ndarray
    scale: np.ndarray
    translation: np.ndarray
    vertices: np.ndarray
    residual: float  # mean forward distance in the last iteration


def fit_morph(
    model: MorphableModel,
    surface: Surface,
    samples: np.ndarray,
    sample_normals: np.ndarray,
    *,
    iterations: int = 20,
    prior: float = 1e-3,
    landmarks: tuple[np.ndarray, np.ndarray, float] | None = None,
) -> MorphFit:
    """ICP fit of the model; ``landmarks = (vertex ids, points, weight)`` pull hard.

    ``prior`` is ``rho`` relative to the total data weight (dimensionless).
    """
    lo, hi = samples.min(axis=0), samples.max(axis=0)
    mlo, mhi = model.mean.min(axis=0), model.mean.max(axis=0)
    s = (hi - lo) / np.maximum(mhi - mlo, 1e-12)
    t = 0.5 * (lo + hi) - s * 0.5 * (mlo + mhi)
    alpha = np.zeros(model.k)
    floor = 0.05 * float(np.linalg.norm(hi - lo))
    X = model.shape(alpha) * s + t
    res = np.inf
    for it in range(iterations):
        tg = icp_targets(X, model.faces, surface, samples, sample_normals,
                         floor=floor if it < iterations // 2 else floor / 3)
        W, T = with_landmarks(tg.weight, tg.point, landmarks)
        res = float(tg.forward_distance.mean())
        shape = model.shape(alpha)
        if model.k:  # (alpha, t) for fixed s: one linear least-squares problem
            A = np.zeros((3 * len(W), model.k + 3))
            b = np.zeros(3 * len(W))
            for c in range(3):
                rows = slice(c * len(W), (c + 1) * len(W))
                A[rows, : model.k] = s[c] * model.modes[:, :, c].T
                A[rows, model.k + c] = 1.0
                b[rows] = T[:, c] - s[c] * model.mean[:, c]
            w3 = np.tile(W, 3)
            reg = np.zeros(model.k + 3)
            reg[: model.k] = prior * W.sum() / np.maximum(model.sigma, 1e-12) ** 2
            AtW = A.T * w3
            sol = np.linalg.solve(AtW @ A + np.diag(reg), AtW @ b)
            alpha, t = sol[: model.k], sol[model.k:]
            shape = model.shape(alpha)
        for c in range(3):  # (s_c, t_c) per axis for fixed alpha
            a = shape[:, c]
            M = np.array([[np.sum(W * a * a), np.sum(W * a)], [np.sum(W * a), W.sum()]])
            r = np.array([np.sum(W * a * T[:, c]), np.sum(W * T[:, c])])
            s[c], t[c] = np.linalg.solve(M, r)
        X = shape * s + t
    return MorphFit(alpha, s, t, X, res)


def fit_nearest_member(
    model: MorphableModel,
    surface: Surface,
    samples: np.ndarray,
    sample_normals: np.ndarray,
    *,
    prior: float = 1e-3,
    landmarks: tuple[np.ndarray, np.ndarray, float] | None = None,
    nearest_ratio: float = NEAREST_RATIO,
) -> tuple[MorphFit, int, list[float]]:
    """The model centred at the member that fits best when only scaled, then fitted.

    The Gaussian prior pulls the coefficients towards the *centre* of the model; around
    the set's mean that centre is an average car that none of the members is, so a
    style car built on one of the prototypes was pulled away from it (measured: the
    built-in ``gt`` on the ``sport`` body, correspondence error 0.66 % -> 0.20 % of the
    diagonal by centring at the nearest member; re-meshed Umetani car 0.88 % -> 0.73 %).
    But when no member is clearly nearest (re-meshed Umetani cars: best/second-best
    score ratios 0.84-0.98) the nearest one is a worse centre than the mean (0.84 % ->
    1.79 % on one car), so we centre at a member only when its score is below
    ``nearest_ratio`` (:data:`NEAREST_RATIO`) times the second best (built-in style
    cars: 0.17-0.35), else at the mean; a ratio above 1 always centres at the nearest
    member. Each member is scored by a short scale-only ICP (its mean forward distance).
    Returns the fit, the centre (member index or -1 for the mean) and the scores.
    """
    if len(model.members) < 2:
        fit = fit_morph(model, surface, samples, sample_normals, prior=prior,
                        landmarks=landmarks)
        return fit, -1, [fit.residual]
    scores = [fit_morph(model.scale_only(i), surface, samples, sample_normals,
                        iterations=8).residual for i in range(len(model.members))]
    order = np.argsort(scores)
    best = int(order[0]) if scores[order[0]] < nearest_ratio * scores[order[1]] else -1
    centred = model.centred_at(best) if best >= 0 else model
    fit = fit_morph(centred, surface, samples, sample_normals, prior=prior,
                    landmarks=landmarks)
    return fit, best, [float(x) for x in scores]
