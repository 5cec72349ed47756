"""The feature slide: vertices slid along the input until its features match the family's
(measured, **off**: ``pipeline.FEATURE_SLIDE``; docs/fit.md, *The feature slide*).

The fit's remaining error on the Umetani cars is a smooth tangential slide that no
surface distance sees. Sharp creases and high-curvature lines (window outlines, wheel
arches, bumper and shoulder lines) are places a surface *does* show; if a template
vertex sat at a fixed place relative to them on every member, the input's feature
field would tell where along the surface the vertex belongs. This module measures one
scale-free feature at every vertex of every prior member, and slides the fit's vertices
tangentially on the input to match the members' mean.

**The feature** at a point ``x`` of a surface, at scale ``r`` (a fraction ``rho`` of the
surface's bounding-box diagonal, so that it does not depend on the unit or the car's
size), from dense area-weighted samples ``(p_j, n_j)`` of the surface (so that it does
not depend on the triangulation either: the input's and the members' meshes differ),
with Gaussian weights ``w_j = exp(-|p_j - x|^2 / (2 (r/2)^2))`` over ``|p_j - x| < r``
and ``nbar`` the normalised weighted mean normal:

    h(x) = r * sum_j w_j nbar . (p_j - x) / sum_j w_j |p_j - x|^2

the *signed bending*. For a sphere of radius ``R`` (convex, normals out) a point at
distance ``d`` along the surface lies ``d^2 / (2 R)`` below the tangent plane, so
``h = -r / (2 R)``: a scale-normalised mean curvature, negative on a ridge (a convex
crease), positive in a valley, exactly 0 on a plane. The normal spread
``1 - |sum_j w_j n_j| / sum_j w_j`` (0 on a plane, growing across a crease) is returned
alongside for the diagnostics.

**The slide** (Gauss-Newton, tangential). With ``f_i`` the members' mean of ``h`` at
vertex ``i`` and ``s_i`` their standard deviation, the weight ``w_i = 1 / (s_i^2 + s0^2)``
(a vertex whose feature the members agree on counts; ``s0`` keeps a weight finite), and
each vertex's displacement in its tangent plane ``d_i = T_i u_i`` (``T_i`` two unit
tangents of the input's normal at the vertex), every step solves

    min_u  sum_i w_i (h_in(x_i) - f_i + g_i . u_i)^2 + lam D^T (K (x) I_3) D + mu |u|^2

with ``g_i`` the tangential gradient of the input's ``h`` (central differences on the
surface), ``D = (x - x_0) + T u`` the total displacement from the start and ``K = L M^-1
L`` the bi-Laplacian of :mod:`.nonrigid` (a smooth slide is cheap, a jittery one is
not: the error to fix is smooth, docs/fit.md), ``lam`` set by the cut-off wavelength
rule of :mod:`.nonrigid` and a small Levenberg-Marquardt damping ``mu`` (relative to
each unknown's own curvature ``w_i g_i g_i^T`` plus the mean one); each step is cut to
0.3 ``r`` (the probes' spacing: where the linear model was read off), then every vertex goes
to its closest input point. The caller untangles the result against the fit it
started from (:func:`.project.untangle`), so no triangle turns or collapses.

Measured, why it is off: on the held-out Umetani cars the true vertices match the
members' mean feature *worse* than the fit does, at every scale tried, so the slide
lowers its objective by moving away from the truth (car 4: 0.63 -> 0.68 % mean).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from .nonrigid import bilaplacian
from .surface import Surface, sample_surface

#: The feature's scale, a fraction of the bounding-box diagonal: above the Umetani
#: members' edge length (~1.4 %), below the features' spacing.
RHO = 0.02
#: The slide's cut-off wavelength (fraction of the diagonal; :mod:`.nonrigid`'s rule).
WAVELENGTH = 0.04
#: Gauss-Newton steps of the slide.
ITERATIONS = 5
#: ``s0``: the floor of the members' spread of the feature in the weights.
FLOOR = 0.02
#: Area-weighted samples of each surface for the feature estimate.
SAMPLES = 80_000
#: Levenberg-Marquardt damping, relative to each unknown's own data curvature.
DAMPING = 1e-3


@dataclass(frozen=True)
class Samples:
    """Dense area-weighted samples ``(points, normals)`` of a surface and their k-d tree."""

    points: np.ndarray
    normals: np.ndarray
    tree: cKDTree

    @classmethod
    def of(cls, V: np.ndarray, F: np.ndarray, count: int = SAMPLES, seed: int = 0) -> Samples:
        P, N, _ = sample_surface(np.asarray(V, dtype=np.float64), np.asarray(F), count, seed)
        return cls(P, N, cKDTree(P))


def bending(S: Samples, X: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """The signed bending ``h`` and the normal spread at the points ``X`` (module
    docstring), from the samples within ``radius``; 0 and 0 where there are none."""
    D = cKDTree(X).sparse_distance_matrix(S.tree, radius, output_type="coo_matrix")
    i, j, d = D.row, D.col, D.data
    w = np.exp(-0.5 * (d / (0.5 * radius)) ** 2)
    n = len(X)
    nsum = np.stack([np.bincount(i, w * S.normals[j, k], minlength=n) for k in range(3)], 1)
    wsum = np.bincount(i, w, minlength=n)
    norm = np.linalg.norm(nsum, axis=1)
    spread = np.where(wsum > 0, 1.0 - norm / np.maximum(wsum, 1e-300), 0.0)
    nbar = nsum / np.maximum(norm, 1e-300)[:, None]
    dp = S.points[j] - X[i]
    num = np.bincount(i, w * np.einsum("ij,ij->i", nbar[i], dp), minlength=n)
    den = np.bincount(i, w * np.einsum("ij,ij->i", dp, dp), minlength=n)
    h = np.where(den > 0, radius * num / np.maximum(den, 1e-300), 0.0)
    return h, spread


def _diagonal(V: np.ndarray) -> float:
    return float(np.linalg.norm(np.ptp(V, axis=0)))


def member_features(
    members: Sequence[np.ndarray], faces: np.ndarray, rho: float = RHO
) -> tuple[np.ndarray, np.ndarray]:
    """Per vertex the members' mean and standard deviation of ``h`` at their own vertex,
    each at ``rho`` of its own diagonal (scale-free)."""
    H = np.stack([bending(Samples.of(M, faces), np.asarray(M, dtype=np.float64),
                          rho * _diagonal(M))[0] for M in members])
    return H.mean(axis=0), H.std(axis=0)


def tangents(N: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents orthogonal to each unit normal and to each other."""
    a = np.where(np.abs(N[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(N, a)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(N, t1)


def _tangent_operator(t1: np.ndarray, t2: np.ndarray) -> sp.csr_matrix:
    """``T`` (3n x 2n): ``T u`` is the 3-D displacement of the tangential ``u``
    (interleaved ``x, y, z`` per vertex, as ``kron(K, I_3)`` expects)."""
    n = len(t1)
    T = np.stack([t1, t2], axis=2)  # (n, 3, 2)
    rows = np.broadcast_to(3 * np.arange(n)[:, None, None] + np.arange(3)[None, :, None],
                           (n, 3, 2))
    cols = np.broadcast_to(2 * np.arange(n)[:, None, None] + np.arange(2)[None, None, :],
                           (n, 3, 2))
    return sp.csr_matrix((T.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * n, 2 * n))


def _gradient(S: Samples, surf: Surface, X: np.ndarray, t1: np.ndarray, t2: np.ndarray,
              radius: float) -> np.ndarray:
    """The tangential gradient ``(n, 2)`` of the input's ``h`` at ``X`` by central
    differences, each probe put back on the surface (step 0.3 ``radius``: inside the
    Gaussian's width, so the difference sees the field, not the samples)."""
    eps = 0.3 * radius
    cols = []
    for t in (t1, t2):
        _, Cp, _ = surf.closest(X + eps * t)
        _, Cm, _ = surf.closest(X - eps * t)
        cols.append((bending(S, Cp, radius)[0] - bending(S, Cm, radius)[0]) / (2 * eps))
    return np.stack(cols, axis=1)


@dataclass(frozen=True)
class Target:
    """What the slide matches: the members' mean feature per vertex and its weight."""

    mean: np.ndarray
    weight: np.ndarray

    @classmethod
    def from_members(cls, members: Sequence[np.ndarray], faces: np.ndarray,
                     rho: float = RHO, floor: float = FLOOR) -> Target:
        mean, sd = member_features(members, faces, rho)
        return cls(mean, 1.0 / (sd**2 + floor**2))


def _step(X: np.ndarray, X0: np.ndarray, r: np.ndarray, G: np.ndarray, target: Target,
          Tm: sp.csr_matrix, K3: sp.csr_matrix, lam_unit: float) -> np.ndarray:
    """One Gauss-Newton step's 3-D displacement (module docstring)."""
    n = len(X)
    w = target.weight
    a = w[:, None, None] * G[:, :, None] * G[:, None, :]  # (n, 2, 2) blocks
    idx = 2 * np.arange(n)
    rows = np.broadcast_to(idx[:, None, None] + np.arange(2)[None, :, None], (n, 2, 2))
    cols = np.broadcast_to(idx[:, None, None] + np.arange(2)[None, None, :], (n, 2, 2))
    A = sp.csr_matrix((a.ravel(), (rows.ravel(), cols.ravel())), shape=(2 * n, 2 * n))
    scale = max(float(np.mean(w * np.einsum("ni,ni->n", G, G))) / 2, 1e-300)
    lam = scale * lam_unit
    D0 = (X - X0).ravel()
    # Levenberg-Marquardt: each unknown's own curvature plus the mean one, so that a
    # vertex on a flat stretch of the field (g ~ 0: no information) does not take a
    # step -r / g
    damp = DAMPING * (A.diagonal() + scale)
    system = A + lam * (Tm.T @ K3 @ Tm) + sp.diags(damp)
    rhs = -(w[:, None] * G * r[:, None]).ravel() - lam * (Tm.T @ (K3 @ D0))
    u = splu(system.tocsc()).solve(rhs)
    return (Tm @ u).reshape(n, 3)


def slide(
    Y: np.ndarray,
    faces: np.ndarray,
    surf: Surface,
    target: Target,
    *,
    rho: float = RHO,
    wavelength: float = WAVELENGTH,
    iterations: int = ITERATIONS,
    samples: Samples | None = None,
) -> np.ndarray:
    """``Y`` slid on ``surf`` towards the members' features (module docstring); the
    result lies on ``surf``. The caller untangles it against ``Y``.

    ``lam = mean(w |g|^2) / 2 * n * (wavelength * diag)^4 / area``: the cut-off
    wavelength rule of :mod:`.nonrigid` with the data term's mean curvature.
    """
    _, X0, _ = surf.closest(Y)  # the start on the surface: no jitter for K to amplify
    S = samples or Samples.of(surf.vertices, surf.faces)
    diag = _diagonal(X0)
    radius = rho * diag
    K, area = bilaplacian(X0, faces)
    K3 = sp.kron(K, sp.eye(3)).tocsr()
    lam_unit = len(X0) * (wavelength * diag) ** 4 / area
    X = X0.copy()
    for _ in range(iterations):
        _, X, N = surf.closest(X)
        t1, t2 = tangents(N)
        r = bending(S, X, radius)[0] - target.mean
        G = _gradient(S, surf, X, t1, t2, radius)
        d = _step(X, X0, r, G, target, _tangent_operator(t1, t2), K3, lam_unit)
        # trust region: the linear model was read off probes 0.3 radius apart
        m = np.linalg.norm(d, axis=1, keepdims=True)
        X = X + d * np.minimum(1.0, 0.3 * radius / np.maximum(m, 1e-300))
    return surf.closest(X)[1]
