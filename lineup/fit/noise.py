"""How noisy the input is, and what the fit does about it.

A scan or a photogrammetry model is the car's surface plus measurement noise along the
normals. The fit lands on the noisy surface, which costs about the noise itself, and
reads the cube's corners off it, which costs more: where the car is flat across a
diagonal a bump moves the farthest vertex far along the surface. Measured on the six
Umetani cars (docs/fit.md, *Noisy inputs*): noise 0.2 % of the diagonal cost 0.20-0.70 %
correspondence on the raw input, 0.3 % 0.30-0.88 %.

So the noise is measured (:func:`noise_level`, ``FitReport.input_noise``), warned of
above :data:`NOISE_WARN` and, above :data:`DENOISE_ABOVE`, acted on: the fit works on a
copy smoothed along its normals (:func:`denoise`) and reads the corners off heights
smoothed over space (:func:`smoothed_support_points`); below it nothing changes (a clean
input's corners are exact support points, and every smoothing tried moved them). Nor
does it on an input sampled more coarsely than the template (:func:`smooths`): there the
estimate reads the car's own shape between the sparse vertices, and the smoothing,
a filter at the input's own spacing, takes off shape the fit would have kept.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..mesh import face_areas, vertex_normals
from ..spectral.laplacian import combinatorial_laplacian
from .cage import DIAGONALS, support_points

__all__ = [
    "CORNER_BANDWIDTH",
    "DENOISE_ABOVE",
    "DENOISE_STEPS",
    "MEASURED_MAX",
    "NOISE_WARN",
    "corner_points",
    "denoise",
    "noise_level",
    "smoothed_support_points",
    "smooths",
    "vertex_spacing",
]

#: Above this noise (fraction of the diagonal) the fit's correspondence is measurably
#: worse than on a clean input (0.1 %: 0.11-0.18 % against 0.008-0.05 %; 0.2 %: over the
#: targets). Clean inputs measure 0.4e-4 to 7e-4: the built-in cars with their creases
#: and pockets 0.4-2.7e-4 (re-meshed 1.3-3.6e-4), the Umetani cars 3.5-3.9e-4 (decimated
#: to 3k vertices 6.5-7e-4, CAD-like 2.4-2.6e-4).
NOISE_WARN = 1e-3

#: Above this noise the fit works on a smoothed copy of the input (:func:`denoise`,
#: :func:`smoothed_support_points`). Measured on the six Umetani cars (docs/fit.md,
#: *Noisy inputs*): with 0.1 % put on (read back as 0.113-0.120 %: the re-mesh's own
#: sampling adds to it) the raw input is inside the targets on every car (0.09-0.18 %
#: mean) and the smoothing moved car 4's corner along its flat ridge (0.18 -> 0.42 %);
#: with 0.15 % (read 0.158-0.167 %) it helps every car (0.15-0.59 -> 0.11-0.44 %). The
#: gate lies between the two readings.
DENOISE_ABOVE = 1.4e-3

#: Above :data:`DENOISE_ABOVE` the fit's copy of the input is smoothed by this many
#: Taubin steps along the normals (:func:`denoise`). Measured on the six Umetani cars at
#: 0.2 % noise (docs/fit.md): 3 steps with the smoothed corners 0.13-0.45 % mean against
#: 0.20-0.70 % raw; 5 steps moved car 4's corner along its flat ridge (0.45 -> 0.88 %).
DENOISE_STEPS = 3

#: The width (a fraction of the diagonal) of the Gaussian that smooths the heights along
#: each cube diagonal before its maximum is taken (:func:`smoothed_support_points`):
#: the corners' mean error at 0.2 % noise 0.47 -> 0.34 % of the diagonal (six cars, two
#: noise draws each), 0.25 % and 1 % both worse.
CORNER_BANDWIDTH = 0.005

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


def vertex_spacing(V: np.ndarray, F: np.ndarray) -> float:
    """The mean spacing of the vertices that faces use, scale-free: ``sqrt(A / n) / d``
    with ``A`` the surface area, ``n`` the vertices and ``d`` the bounding-box diagonal
    (0.0 for an empty or flat-less surface). Two meshes of one car with the same value
    sample it equally finely, whatever their units."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    used = np.unique(F)
    if len(used) == 0:
        return 0.0
    diag = float(np.linalg.norm(np.ptp(V[used], axis=0)))
    area = float(face_areas(V, F).sum())
    return float(np.sqrt(area / len(used)) / diag) if diag > 0 else 0.0


def smooths(noise: float, spacing: float, template_spacing: float) -> bool:
    """Whether the fit works on the smoothed input (:func:`denoise`): its ``noise``
    (:func:`noise_level`) is above :data:`DENOISE_ABOVE` *and* it samples the car at
    least as finely as the template does (``spacing <= template_spacing``,
    :func:`vertex_spacing`).

    Why the second test: :func:`noise_level` cannot tell noise from shape between
    sparse vertices -- the Umetani cars decimated to 1 230 vertices (a fifth of the
    template's) read 1.4-1.5e-3 clean, over the gate -- and Taubin's filter works at the
    mesh's own spacing, so on a coarse input it takes off shape the template resolves.
    Measured on the six held-out Umetani cars (``bench/fit.py --coarse``, docs/fit.md,
    *Noisy inputs*; correspondence mean, smoothed against raw): clean at 1 230 vertices
    (spacing 2.25 times the template's) the three read over the gate 0.47-0.60 % against
    0.08-0.12 %; with 0.15 % noise at 1 230 vertices better raw on 5 of 6, at 3 074
    (1.43 times) on 4 of 6 (the worst car's p95 0.73 against 0.61 %), at 4 917 (1.13
    times) a draw (the mean of six 0.15 against 0.17 %, the worst car 0.24 against
    0.23 %); at 7 374 vertices (0.92 times: the bench's noisy cases) smoothing is what
    brings 0.15-0.2 % noise inside the targets. The template's own spacing is the line:
    the fit resolves nothing finer, and finer than it the smoothing was measured to help.
    """
    return noise > DENOISE_ABOVE and spacing <= template_spacing


def denoise(V: np.ndarray, F: np.ndarray, steps: int = DENOISE_STEPS) -> np.ndarray:
    """``V`` smoothed along its normals by ``steps`` Taubin steps (a copy).

    Each step is the pair ``V += lam n n^T (A - I) V``, then the same with ``mu``
    (Taubin 1995, *A signal processing approach to fair surface design*: with
    ``lam = 0.5``, ``mu = -0.53`` the pair passes the frequencies below ``k_PB = 1/lam +
    1/mu = 0.11`` and damps the higher ones, so the surface does not shrink the way plain
    Laplacian smoothing does). Only the umbrella's component along the vertex normal
    moves a vertex: the noise is along the normals, and a tangential move would slide the
    sampling over the surface (a decimated input's dense creases would drift). A plane is
    fixed exactly (its umbrella lies in it). Unreferenced vertices stay where they are.
    """
    X = np.array(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    D = combinatorial_laplacian(F, len(X))  # I - A
    for _ in range(int(steps)):
        for factor in (0.5, -0.53):
            u = -(D @ X)
            n = vertex_normals(X, F)
            X += factor * np.einsum("ij,ij->i", u, n)[:, None] * n
    return X


#: The corners' candidates lie within this many bandwidths of the highest vertex along
#: their diagonal; at most this many candidates and smoothing points are used (spread
#: evenly), so a 2M-vertex scan costs what a 200k one does.
CANDIDATE_DEPTH = 6.0
MAX_CANDIDATES = 4000
MAX_SMOOTHING_POINTS = 200_000


def smoothed_support_points(points: np.ndarray,
                            bandwidth: float = CORNER_BANDWIDTH) -> np.ndarray:
    """The indices of ``points`` of greatest *smoothed* height along the 8 cube diagonals
    (``cage.DIAGONALS`` order), for a noisy surface.

    The height ``h = x . d / |d|`` is averaged over space with the Gaussian of width
    ``b = bandwidth`` times the diagonal (the Nadaraya-Watson estimate, ``h~_i = sum_j
    w_ij h_j / sum_j w_ij``, ``w_ij = exp(-|x_i - x_j|^2 / 2 b^2)`` over the points within
    ``3 b``), and the point of greatest ``h~`` is taken: the noise's ``sigma`` in height
    is averaged down over the ~``(b / spacing)^2`` points in the kernel, and a cap that is
    quadratic about its top keeps its top (the average of a quadratic under a symmetric
    kernel is the same quadratic lowered by a constant). A cap that is not -- a long flat
    ridge, a kink where the roof meets the side -- has its top moved by the kernel, which
    is why a clean input keeps the exact support point (:func:`corner_points`).
    """
    P = np.asarray(points, dtype=np.float64)
    diag = float(np.linalg.norm(np.ptp(P, axis=0)))
    b = max(bandwidth * diag, 1e-300)
    pool = np.arange(len(P))[:: max(1, -(-len(P) // MAX_SMOOTHING_POINTS))]
    tree = cKDTree(P[pool])
    out = support_points(P)
    for k, d in enumerate(DIAGONALS / np.sqrt(3.0)):
        h = P @ d
        cand = np.flatnonzero(h >= h.max() - CANDIDATE_DEPTH * b)
        cand = cand[:: max(1, -(-len(cand) // MAX_CANDIDATES))]
        pairs = cKDTree(P[cand]).sparse_distance_matrix(tree, 3.0 * b, output_type="ndarray")
        if len(pairs) == 0:
            continue
        w = np.exp(-0.5 * (pairs["v"] / b) ** 2)
        num = np.bincount(pairs["i"], w * h[pool[pairs["j"]]], minlength=len(cand))
        den = np.bincount(pairs["i"], w, minlength=len(cand))
        ok = den > 0
        if ok.any():
            smooth = np.where(ok, num / np.where(ok, den, 1.0), -np.inf)
            out[k] = cand[int(np.argmax(smooth))]
    return out


def corner_points(points: np.ndarray, noise: float) -> np.ndarray:
    """The support points along the cube diagonals (indices of ``points``): the exact
    ones (:func:`.cage.support_points`) on an input no noisier than
    :data:`DENOISE_ABOVE`, the smoothed ones (:func:`smoothed_support_points`) on a
    noisier one."""
    return smoothed_support_points(points) if noise > DENOISE_ABOVE else support_points(points)
