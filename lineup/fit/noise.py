"""How noisy the input is: the standard deviation of its surface along the normals.

A scan or a photogrammetry model is the car's surface plus measurement noise along the
normals. The fit lands on the noisy surface, which costs about the noise itself, and
reads the cube's corners off it, which costs more: where the car is flat across a
diagonal a bump moves the farthest vertex far along the surface. Measured on Umetani
cars 0 and 4 (docs/fit.md, *Not done*): noise 0.1 % of the diagonal 0.11-0.18 %
correspondence, 0.2 % 0.44-0.61 %, 0.3 % 0.69-0.88 % -- over the 0.5 % target from about
0.2 %. No estimator of the corners tried was better on noisy inputs without being worse on
clean ones, so the fit does not act on the noise; it measures it and says so
(``FitReport.input_noise``; the CLI and the studio warn above :data:`NOISE_WARN`).
"""

from __future__ import annotations

import numpy as np

from ..mesh import vertex_normals
from ..spectral.laplacian import combinatorial_laplacian

__all__ = ["MEASURED_MAX", "NOISE_WARN", "noise_level"]

#: Above this noise (fraction of the diagonal) the fit's correspondence is measurably
#: worse than on a clean input (0.1 %: 0.11-0.18 % against 0.008-0.05 %; 0.2 %: over the
#: targets). Clean inputs measure 0.4e-4 to 7e-4: the built-in cars with their creases
#: and pockets 0.4-2.7e-4 (re-meshed 1.3-3.6e-4), the Umetani cars 3.5-3.9e-4 (decimated
#: to 3k vertices 6.5-7e-4, CAD-like 2.4-2.6e-4).
NOISE_WARN = 1e-3

#: At most this many vertices are measured (spread evenly over the vertex order): the
#: estimate's own scatter is ~1 % there, and a large scan costs two sparse products over
#: all its vertices and nothing more.
MEASURED_MAX = 20_000


def noise_level(V: np.ndarray, F: np.ndarray) -> float:
    """The normal-direction noise of the surface ``(V, F)``: its standard deviation as a
    fraction of the bounding-box diagonal (0.0 with fewer than 10 vertices in faces).

    With ``A`` the mean over a vertex's neighbours (``I - A`` is
    :func:`lineup.spectral.laplacian.combinatorial_laplacian`), the umbrella
    ``d = n . (I - A) V`` of a smooth surface is its curvature times the squared edge
    length, which varies slowly; one more difference, ``e = (I - A) d``, cancels it to
    the next order, while independent noise ``eps`` along the normals passes as
    ``e = (I - A)^2 eps``, so that ``var(e_i) = sigma^2 c_i`` with ``c_i`` the squared
    norm of row ``i`` of
    ``(I - A)^2`` (1.847 on a regular valence-6 grid: ``(7/6)^2 + 6 (5/18)^2 + 6 (1/36)^2
    + 6 (2/36)^2``). A robust scale of ``e / sqrt(c)`` -- 1.4826 times the median absolute
    deviation, the standard deviation for Gaussian noise, blind to the creases' few large
    values -- is ``sigma``. Exact for a plane with Gaussian noise along its normal (up to
    the tilt the noise gives the normals); on a clean curved surface what is left is the
    sampling's irregularity (:data:`NOISE_WARN`).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    used = np.unique(F)
    if len(used) < 10:
        return 0.0
    # I - A, the random-walk graph Laplacian (the spectral paper's Eq. 3)
    D = combinatorial_laplacian(F, len(V))
    d = np.einsum("ij,ij->i", vertex_normals(V, F), D @ V)
    rows = used[np.linspace(0, len(used) - 1, min(len(used), MEASURED_MAX)).astype(np.int64)]
    e = D[rows] @ d
    D2 = D[rows] @ D  # the measured rows of (I - A)^2
    c = np.asarray(D2.multiply(D2).sum(axis=1)).ravel()
    z = e / np.sqrt(np.maximum(c, 1e-300))
    sigma = 1.4826 * float(np.median(np.abs(z - np.median(z))))
    diag = float(np.linalg.norm(np.ptp(V[used], axis=0)))
    return sigma / diag if diag > 0 else 0.0
