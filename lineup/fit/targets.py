"""Per-vertex targets of one ICP step, from both directions (the symmetric ICP data term).

A one-sided fit is blind: template -> input closest points alone let the template
shrink onto part of the input (a car fitted onto half a car would look perfect), and
input -> template alone lets template vertices float off the surface. We use both and
reduce them to one weighted target per template vertex, which is what every solver here
consumes:

* forward: template vertex ``i`` -> its closest input surface point ``c_i`` (libigl AABB);
* backward: input sample ``q_s`` -> its nearest template vertex ``j(s)``.

Because ``sum_s w_s |x_j - q_s|^2 = W_j |x_j - mean_j|^2 + const``, all pairs that land on
vertex ``j`` collapse to their weighted mean ``T_j`` with weight ``W_j``; the backward
weights are rescaled so both directions weigh the same in total. Robustness: pairs
farther than ``reject`` (``max(3 median, floor)``) or whose normals disagree by more than
90 degrees are dropped (Rusinkiewicz & Levoy 2001's rejection rules).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .surface import Surface, vertex_normals


@dataclass
class Targets:
    """One weighted target per vertex: ``weight (n,)`` and ``point (n, 3)``."""

    weight: np.ndarray
    point: np.ndarray
    forward_distance: np.ndarray


def _reject(d: np.ndarray, floor: float) -> float:
    return max(3.0 * float(np.median(d)), floor)


def icp_targets(
    X: np.ndarray,
    F: np.ndarray,
    surface: Surface,
    samples: np.ndarray,
    sample_normals: np.ndarray,
    *,
    floor: float,
    backward_share: float = 0.5,
) -> Targets:
    """Targets for the current template positions ``X``; see the module docstring."""
    NX = vertex_normals(X, F)
    d, C, NC = surface.closest(X)
    ok = (d <= _reject(d, floor)) & (np.einsum("ij,ij->i", NX, NC) > 0.0)
    wf = ok.astype(np.float64)
    W = wf.copy()
    S = C * wf[:, None]
    db, j = cKDTree(X).query(samples)
    okb = (db <= _reject(db, floor)) & (np.einsum("ij,ij->i", NX[j], sample_normals) > 0.0)
    if okb.any() and backward_share > 0:
        scale = backward_share / (1 - backward_share) * wf.sum() / okb.sum()
        wb = okb * scale
        np.add.at(W, j, wb)
        np.add.at(S, j, samples * wb[:, None])
    T = np.where(W[:, None] > 0, S / np.maximum(W, 1e-300)[:, None], X)
    return Targets(W, T, d)


#: landmarks as the fit stages take them: template vertex ids ``(l,)``, their target
#: points ``(l, 3)`` and a weight relative to the mean data weight
Landmarks = tuple[np.ndarray, np.ndarray, float]


def with_landmarks(
    weight: np.ndarray, point: np.ndarray, landmarks: Landmarks | None
) -> tuple[np.ndarray, np.ndarray]:
    """The per-vertex targets with landmark pulls merged in (new arrays when there are any).

    A landmark vertex's target becomes the weighted mean of its data target and its
    landmark point, with the landmark weighing ``lw`` times the mean data weight (so the
    pull does not depend on the number or density of the samples), and its weight grows
    by that much: the least-squares term ``W_i |x_i - T_i|^2 + w_l |x_i - p_i|^2`` equals
    ``(W_i + w_l) |x_i - T'_i|^2`` plus a constant.
    """
    if landmarks is None:
        return weight, point
    ids, pts, lw = landmarks
    wl = lw * weight.mean()
    W, T = weight.copy(), point.copy()
    T[ids] = (W[ids, None] * T[ids] + wl * pts) / (W[ids] + wl)[:, None]
    W[ids] += wl
    return W, T
