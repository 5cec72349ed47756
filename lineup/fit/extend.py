"""Template vertices the input does not support, placed by a smooth spatial extension.

A car without its wheels (or with any part missing) leaves some of the template with
nothing to land on. The projection (:mod:`.project`) still moves every vertex to its
closest input point: a template wheel over the empty arch is dragged towards the rim
of the hole, the guard blends it part of the way back, and it ends neither where the
prior put it nor anywhere meaningful (issue 19: the offroad's wheel vertices 1.4 % of
the diagonal off the truth, docs/fit.md *Wheels absent*). Such vertices should instead
follow the smooth deformation of the supported vertices around them.

*Unsupported* (:func:`unsupported`): a fitted vertex farther than :data:`UNSUPPORTED`
of the diagonal from the input after the projection (a supported vertex is on the
input: the bench's cars with all their parts leave at most 0.5 %), grown by
:data:`GROW_RINGS` rings of the template -- the vertices at the edge of a hole have
their closest point on its rim, at a small distance, and their place is as wrong.

*Extension* (:func:`extend`): with ``D(p) = Y(p) - p`` the displacement from the prior
``p`` to the fitted ``Y``, the unsupported vertices get ``p_u + f(p_u)``, ``f`` the
polyharmonic spline of order 1 in 3-D (the kernel ``phi(r) = r``, the fundamental
solution of the biharmonic operator in R^3: ``Delta^2 r = -8 pi delta``) with a
degree-1 polynomial,

    f(x) = sum_s lambda_s |x - p_s| + A x + b,   f(p_s) = D_s,   sum_s lambda_s (1, p_s) = 0,

through the supported vertices ``s`` (``scipy.interpolate.RBFInterpolator``,
``kernel="linear"``, ``degree=1``). It is the interpolant of least bending energy
``int |nabla^2 f|^2`` of all space (Duchon 1977), so it reaches parts that are
separate components (a mesh Laplacian would not), and it reproduces any affine
displacement exactly: an affine ``D`` is met by ``lambda = 0`` and the polynomial,
which the side conditions make the unique solution. A wheel follows its arch: a
bigger arch gives a bigger wheel. Sources within :data:`BAND_RINGS` rings of the
unsupported vertices are left out (they keep their place: their displacement carries
the pull towards the hole's rim) and only those within :data:`REACH` of the diagonal
beyond that band are used (the surroundings; also what keeps the dense solve small: at most
:data:`MAX_SOURCES`). The result is
blended back where triangles go bad (:func:`.project.untangle`, against the prior),
so the guarantee of no flipped or degenerate triangle holds.

Where every vertex is supported nothing happens: the result *is* the input array.
No part labels are used: the family a user brings has none.

*At the prior* (:func:`at_prior`, ``pipeline.EXTEND_AT_PRIOR``, off): the unsupported
vertices simply where the prior has them, untangled the same way. Measured against the
spline (docs/fit.md, *A scan without its underside*): a scan without its floor pan
0.16-0.40 % mean / p95 0.58-1.55 % on the six held-out Umetani cars against 0.25-0.53 /
0.83-2.06 % (the spline carries the sills' tangential slides into the floor), the
built-in cars without wheels the same or better (wheels 0.32-0.57 % against 0.37-0.62
%, style fidelity within 0.004) -- but the floor pan's style fidelity worse (car 4 0.46
-> 0.67: the step where the prior's floor meets the fitted sills), so not the default.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import RBFInterpolator
from scipy.spatial import cKDTree

from .project import untangle
from .surface import Surface

#: A fitted vertex farther than this fraction of the diagonal from the input is
#: unsupported (the supported ones end on it: <= 0.5 % in every bench case with all
#: its parts, docs/fit.md).
UNSUPPORTED = 0.01
#: ... and so are the template vertices this many rings around it (the edge of a hole).
GROW_RINGS = 1
#: Vertices this many rings further out keep their place and are no sources.
BAND_RINGS = 3
#: Sources are the vertices within this fraction of the diagonal beyond the band.
REACH = 0.1
#: At most this many sources (a fixed random subset beyond): the spline's solve is
#: dense, ``O(m^3)`` time and ``O(m^2)`` memory (72 MB here); any subset of an affine
#: displacement is affine, so the exactness holds. The bench's cars use 1.2-1.4k.
MAX_SOURCES = 3000


def rings(F: np.ndarray, n: int) -> sp.csr_matrix:
    """The template's vertex adjacency (``n x n``, symmetric, nonzero where an edge is)."""
    i = F[:, [0, 1, 2, 1, 2, 0]].ravel()
    j = F[:, [1, 2, 0, 0, 1, 2]].ravel()
    return sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n))


def grown(mask: np.ndarray, adjacency: sp.csr_matrix, count: int) -> np.ndarray:
    """``mask`` with ``count`` rings of neighbours added."""
    out = mask.copy()
    for _ in range(count):
        out |= (adjacency @ out.astype(np.float64)) > 0
    return out


def unsupported(Y: np.ndarray, F: np.ndarray, surface: Surface,
                keep: np.ndarray | None = None) -> np.ndarray:
    """Vertices of ``(Y, F)`` with no input near them (see the module docstring);
    ``keep`` (vertex ids, e.g. the user's landmarks) are never unsupported."""
    far = surface.closest(Y)[0] > UNSUPPORTED * surface.diagonal
    out = grown(far, rings(F, len(Y)), GROW_RINGS) if far.any() else far
    if keep is not None:
        out[keep] = False
    return out


def at_prior(Y: np.ndarray, prior: np.ndarray, F: np.ndarray, placed: np.ndarray,
             surface: Surface | None = None) -> np.ndarray:
    """The ``placed`` vertices of ``Y`` moved to the ``prior``'s places, then untangled
    against the prior (and, given, the input ``surface``) as :func:`extend`'s are: a
    face between a placed vertex and a fitted one that goes bad is blended back towards
    ``Y``. ``Y`` itself where nothing is to be placed."""
    if not placed.any():
        return Y
    Z = Y.copy()
    Z[placed] = prior[placed]
    return untangle(Z, Y, F, reference=prior, surface=surface)


def extend(Y: np.ndarray, prior: np.ndarray, F: np.ndarray,
           placed: np.ndarray, surface: Surface | None = None) -> np.ndarray:
    """The ``placed`` vertices of ``Y`` moved by the spline of the displacement
    ``Y - prior`` through their supported surroundings, then untangled against the
    prior (and, given, the input ``surface``: :func:`.project.bad_faces`; ``Y`` must pass
    the same judgement) (see the module docstring). ``Y`` itself where nothing is to
    be placed or too few sources are left for an affine map (4)."""
    if not placed.any():
        return Y
    diag = float(np.linalg.norm(np.ptp(prior, axis=0)))
    band = grown(placed, rings(F, len(Y)), BAND_RINGS)
    # the reach counts from the band's edge: a coarse template's band is no wider
    # than it, and a source is always left where the surface goes on
    near = cKDTree(prior[band]).query(prior, distance_upper_bound=REACH * diag)[0]
    source = ~band & np.isfinite(near)
    if source.sum() < 4:
        return Y
    if source.sum() > MAX_SOURCES:  # a large template or a large missing part
        keep = np.random.default_rng(0).choice(np.flatnonzero(source), MAX_SOURCES,
                                               replace=False)
        source = np.zeros_like(source)
        source[keep] = True
    try:
        f = RBFInterpolator(prior[source], (Y - prior)[source], kernel="linear", degree=1)
    except np.linalg.LinAlgError:  # sources on one plane: no affine map to reproduce
        return Y
    Z = Y.copy()
    Z[placed] = prior[placed] + f(prior[placed])
    # ``Y`` is sound against the prior (it came out of the projection's guard), so the
    # blend between them ends with no flipped or collapsed triangle
    return untangle(Z, Y, F, reference=prior, surface=surface)
