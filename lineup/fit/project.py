"""The final projection onto the input surface, and the guard against bad triangles.

After the smooth fit the template is close to the surface but not on it; the last
step moves each vertex to its closest surface point (on the *full-resolution* input,
not the decimated copy the fit used) with a light bi-Laplacian prior on the added
displacement, so that small-scale noise of the input is not copied vertex by vertex.

Closest-point projection alone collapses triangles where the surface is thinner than
the template's spacing (two sides of a thin part project onto one line) and flips
triangles in concave corners; the issue measured zero-area triangles that make the
mass matrix singular. :func:`untangle` therefore blends every vertex between the
smooth reference ``R`` (valid by construction) and the projection ``P``,
``x_i = r_i + t_i (p_i - r_i)``, starting at ``t = 1`` and halving ``t`` on the
vertices of any triangle that is flipped against its reference normal or shrinks
below ``MIN_AREA_RATIO`` of its reference area. Triangles all of whose vertices reach
``t = 0`` *are* reference triangles, so the loop ends with no bad triangle at all:
the result never has a flipped or degenerate triangle that the reference did not.
"""

from __future__ import annotations

import numpy as np

from .nonrigid import bilaplacian, solve_regularised
from .surface import Surface, face_normals

#: A triangle whose area falls below this fraction of its reference area is "collapsed".
MIN_AREA_RATIO = 0.05
#: ... or whose normal turns more than this from the reference normal is "flipped".
MAX_TURN_DEGREES = 75.0


def bad_faces(
    X: np.ndarray, R: np.ndarray, F: np.ndarray, surface: Surface | None = None
) -> np.ndarray:
    """Faces of ``X`` flipped or collapsed relative to the reference ``R``.

    With ``surface`` (the input), a face turned from its reference counts only where it
    also faces against the input at its centre (the normal of the input's closest
    point more than 90 degrees from its own): the reference is a guess, the input the
    evidence. The family's construction replayed on the input (:mod:`.replay`) gives
    the held-out Umetani cars' own triangles, 79-166 of which are turned more than 75
    degrees from the prior's -- where the prior folds along the cube's edges -- and not
    one of which faces against the input (docs/fit.md).
    """
    n, a = face_normals(X, F)
    nr, ar = face_normals(R, F)
    turned = np.einsum("ij,ij->i", n, nr) < np.cos(np.radians(MAX_TURN_DEGREES))
    if surface is not None:
        turned = facing_against(surface, X, F, n, turned)
    return (turned | (a < MIN_AREA_RATIO * ar)) & (ar > 0)


def facing_against(
    surface: Surface, X: np.ndarray, F: np.ndarray, normals: np.ndarray, among: np.ndarray
) -> np.ndarray:
    """Which of the faces ``among`` (a mask) of ``(X, F)``, with unit ``normals``, face
    against ``surface``: their normal more than 90 degrees from that of the surface's
    point closest to their centre."""
    out = among.copy()
    if out.any():
        _, _, normal = surface.closest(X[F[out]].mean(axis=1))
        out[out] = np.einsum("ij,ij->i", normals[out], normal) < 0
    return out


def untangle(
    P: np.ndarray, R: np.ndarray, F: np.ndarray, reference: np.ndarray | None = None,
    max_rounds: int = 40, surface: Surface | None = None,
) -> np.ndarray:
    """Blend ``P`` back towards ``R`` where triangles go bad; see the module docstring.

    Faces are judged against ``reference`` (default ``R``) and, given, the input
    ``surface`` (:func:`bad_faces`); ``R`` itself must pass that judgement (it does when
    it came out of an earlier ``untangle`` against the same reference: a face sound
    against the reference is sound with a surface too), which is what makes the loop
    end with no bad face.
    """
    ref = R if reference is None else reference
    t = np.ones(len(P))
    X = P.copy()
    for rounds in range(max_rounds + len(P)):
        bad = bad_faces(X, ref, F, surface)
        if not bad.any():
            return X
        idx = np.unique(F[bad])
        t[idx] = 0.0 if rounds >= max_rounds else 0.5 * t[idx]
        t[t < 1e-3] = 0.0
        X = R + t[:, None] * (P - R)
    return R.copy()


def project(
    X: np.ndarray,
    F: np.ndarray,
    surface: Surface,
    *,
    iterations: int = 2,
    wavelength: float = 0.004,
    reference: np.ndarray | None = None,
) -> np.ndarray:
    """Closest-point projection with a light prior, then :func:`untangle` back to ``X``
    (faces judged against ``reference``, default ``X``).

    ``wavelength`` (fraction of the diagonal) is the smallest displacement wavelength
    kept: below the template's vertex spacing, so it removes only per-vertex jitter.
    """
    diag = float(np.linalg.norm(X.max(0) - X.min(0)))
    K, area = bilaplacian(X, F)
    n = len(X)
    Y = X.copy()
    for _ in range(iterations):
        _, C, _ = surface.closest(Y)
        W = np.ones(n)
        lam = n * (wavelength * diag) ** 4 / area
        Y = solve_regularised(K, lam, W, C, X)
    return untangle(Y, X, F, reference)
