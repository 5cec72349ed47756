"""Non-rigid refinement: ICP with a bi-Laplacian prior on the displacement.

Starting from the morphable-model fit ``X0`` we solve, per ICP step,

    min_X  sum_i W_i |x_i - T_i|^2  +  lam * tr((X - X0)^T L M^-1 L (X - X0))

(the data term of :mod:`.targets`; the thin-plate / bi-Laplacian energy
``int |Delta D|^2 dA`` of the displacement ``D = X - X0`` with the cotangent ``L`` and
Voronoi mass ``M`` of ``X0``, as in Botsch & Sorkine 2008's survey of linear surface
deformation). Penalising the *displacement* rather than the positions keeps every
detail the prior already has; the bi-Laplacian (rather than Amberg et al. 2007's
per-edge affine stiffness) needs only one sparse SPD solve with three right-hand sides
per step. The weight is set by a cut-off wavelength ``l``: a displacement of
wavelength ``l`` costs about ``|D|^2 A / l^4`` against ``mean(W) n |D|^2`` in the data
term, so ``lam = mean(W) n l^4 / A`` lets wavelengths above ``l`` through and damps
shorter ones; the schedule goes coarse to fine (stiff to soft), the classic
non-rigid ICP annealing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from ..spectral.laplacian import cotangent_stiffness, mass_matrix
from .surface import Surface
from .targets import icp_targets, with_landmarks

#: Cut-off wavelengths as fractions of the bounding-box diagonal, coarse to fine.
SCHEDULE: tuple[float, ...] = (0.25, 0.15, 0.09, 0.06, 0.04)


def bilaplacian(X: np.ndarray, F: np.ndarray) -> tuple[sp.csc_matrix, float]:
    """``K = L M^-1 L`` of the mesh ``(X, F)`` and its surface area."""
    L = cotangent_stiffness(X, F)
    m = mass_matrix(X, F)
    m = np.maximum(m, 1e-12 * max(m.max(), 1e-300))
    K = (L @ sp.diags(1.0 / m) @ L).tocsc()
    return K, float(m.sum())


def solve_regularised(
    K: sp.csc_matrix, lam: float, W: np.ndarray, T: np.ndarray, X0: np.ndarray
) -> np.ndarray:
    """``(diag(W) + lam K) X = W T + lam K X0`` (SPD; one LU, three right-hand sides)."""
    A = (sp.diags(W) + lam * K).tocsc()
    # tiny ridge: vertices with no target and no neighbours (unreferenced) stay put
    A = A + sp.diags(np.full(len(W), 1e-12 * max(W.max(), 1.0)))
    rhs = W[:, None] * T + lam * (K @ X0) + 1e-12 * max(W.max(), 1.0) * X0
    return splu(A).solve(rhs)


def refine(
    X0: np.ndarray,
    F: np.ndarray,
    surface: Surface,
    samples: np.ndarray,
    sample_normals: np.ndarray,
    *,
    schedule: Sequence[float] = SCHEDULE,
    steps_per_level: int = 3,
    landmarks: tuple[np.ndarray, np.ndarray, float] | None = None,
    progress: Callable[[float], None] | None = None,
) -> np.ndarray:
    """Refine ``X0`` onto the surface; see the module docstring."""
    diag = float(np.linalg.norm(X0.max(0) - X0.min(0)))
    K, area = bilaplacian(X0, F)
    X = X0.copy()
    n = len(X0)
    total = len(schedule) * steps_per_level
    done = 0
    for level, wavelength in enumerate(schedule):
        floor = diag * (0.02 if level == 0 else 0.01)
        for _ in range(steps_per_level):
            tg = icp_targets(X, F, surface, samples, sample_normals, floor=floor)
            W, T = with_landmarks(tg.weight, tg.point, landmarks)
            lam = W.mean() * n * (wavelength * diag) ** 4 / area
            X = solve_regularised(K, lam, W, T, X0)
            done += 1
            if progress:
                progress(done / total)
    return X
