"""Rings that lie in one cross-section plane on every member, kept in one plane on the fit.

The built-in family is made that way (:mod:`lineup.cars`: ring ``i`` of every car sits
at one station ``z_i`` of its own, all its vertices with exactly that ``z``), and it is
read off the members here, never assumed: vertices whose length coordinate is equal on
every member, member by member, form a *ring* (:meth:`RingPlanes.from_members`). A
family made another way (the Umetani cars: a cube subdivided and cast onto each car,
:mod:`.replay`) has no such classes and gets ``None``.

On such a family the fit's remaining error on a style car is mostly a slide along the
length that scatters a ring's vertices over several centimetres of ``z`` (the built-in
rally onto the sedan: ``|dz|`` 0.078 % of the diagonal on average); the truth's ring
keeps one station up to the style's own details (displacements along the normal, a
few millimetres of ``z`` except on the front and rear faces). So each fitted ring is
brought to the median of its vertices' ``z`` -- the estimate of its station the fit
itself gives, robust to the few vertices that slid farthest -- and each vertex to the
input surface point closest to its place on that plane (:func:`planar_rings`), where
the surface runs along the length (:data:`FACING`; on the front and rear faces ``z`` is
the place along the normal) and the input supports the vertex. What it does not do:
move a ring as a whole along the length (the station is the fit's; the built-in
luxury's error, a slide of every ring together, stays, docs/fit.md).

Measured on the built-in style cars re-meshed onto the sedan (``bench/fit.py
--outside``, docs/fit.md *Rings kept planar*): style fidelity gt 0.379 -> 0.324, rally
0.561 -> 0.487, offroad 0.490 -> 0.443, luxury 0.614 -> 0.607, without wheels 0.396 ->
0.341, 0.602 -> 0.544, 0.532 -> 0.4996, 0.658 -> 0.650; the correspondence mean within
0.01 points either way.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .surface import Surface

__all__ = ["RingPlanes", "planar_rings"]

#: The template frame's length axis (x lateral, y up, z forward): the planes are
#: cross-sections ``z = const``
LENGTH_AXIS = 2
#: A class of equal length coordinate needs this many vertices to be a ring (two: a
#: mirror pair of a symmetric family, which is not a cross-section)
MIN_RING = 3
#: ... and the rings must hold this share of the template's vertices (the built-in
#: family: 89 stations of 64 or 256 vertices, all but the two poles)
MIN_COVER = 0.9
#: Only vertices whose surface runs along the length are moved: the length axis is at
#: most this cosine from their tangent plane (``|n_z| <=`` it; 60 degrees from the
#: axis). Where the surface faces the length axis (the flat front and rear faces, a
#: grille, the poles) a vertex's ``z`` is its place *along the normal* -- the style's
#: recesses live there -- and planarizing it there pinched triangles of the front face
#: to a few per cent of their area (bench: 7-20 per built-in case)
FACING = 0.5
#: A vertex is not moved farther than this (fraction of the diagonal): a ring whose
#: median is far from one of its vertices is one the fit did not settle there
MAX_MOVE = 0.02


@dataclass(frozen=True)
class RingPlanes:
    """The family's rings: each an array of template vertex ids."""

    rings: tuple[np.ndarray, ...]

    @classmethod
    def from_members(cls, members: Sequence[np.ndarray]) -> RingPlanes | None:
        """The rings of ``members`` (two or more, one vertex order), or ``None`` where
        fewer than :data:`MIN_COVER` of the vertices lie in rings of :data:`MIN_RING`
        or more."""
        if len(members) < 2:
            return None
        Z = np.stack([np.asarray(m, dtype=np.float64)[:, LENGTH_AXIS] for m in members])
        # exact equality on purpose: the generator writes one number per ring, and a
        # tolerance would join neighbouring rings of a dense family
        _, inverse, counts = np.unique(Z.T, axis=0, return_inverse=True, return_counts=True)
        inverse = inverse.reshape(-1)
        big = np.flatnonzero(counts >= MIN_RING)
        if counts[big].sum() < MIN_COVER * Z.shape[1]:
            return None
        order = np.argsort(inverse, kind="stable")
        groups = np.split(order, np.cumsum(counts)[:-1])
        return cls(tuple(groups[i] for i in big))


def planar_rings(
    rings: RingPlanes, Y: np.ndarray, surface: Surface, normals: np.ndarray,
    fixed: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """``Y`` with each ring at the median of its length coordinate, each vertex the
    surface point closest to its place on that plane; ``(vertices, share moved)``.

    Only the vertices whose unit ``normals (n, 3)`` (the prior's) are within
    :data:`FACING` of perpendicular to the length axis take part, in the median and in
    the move; so do none of ``fixed`` (a vertex mask: the user's landmarks, the vertices
    with no input near them, which the extension places and which a move onto the
    closest surface point would hide from it); a vertex whose move would exceed
    :data:`MAX_MOVE` of the diagonal keeps its place. The moved vertices lie on
    ``surface``; the triangles are the caller's to untangle.
    """
    X = np.array(Y, dtype=np.float64)
    along = np.abs(np.asarray(normals)[:, LENGTH_AXIS]) <= FACING
    if fixed is not None:
        along &= ~fixed
    rings_along = [r[along[r]] for r in rings.rings]
    rings_along = [r for r in rings_along if len(r)]
    if not rings_along:
        return X, 0.0
    ids = np.concatenate(rings_along)
    target = X[ids].copy()
    target[:, LENGTH_AXIS] = np.concatenate(
        [np.full(len(r), np.median(X[r, LENGTH_AXIS])) for r in rings_along])
    _, closest, _ = surface.closest(target)
    ok = np.linalg.norm(closest - X[ids], axis=1) <= MAX_MOVE * surface.diagonal
    X[ids[ok]] = closest[ok]
    return X, float(ok.sum()) / len(X)
