"""The rings over a tyre stand on it: a ring family's rule, kept on the fit.

On the built-in family (:mod:`lineup.cars`) the lower body wraps each tyre down to the
ground. On every ring (:mod:`.rings`) whose station lies over a tyre -- within the
tyre's radius of its axle -- the lowest vertex outside the floor, on each side, stands
on the tyre's lower arc, and the vertices above it on the outside, up to the axle's
height, are spread over the tyre's side. *Which* vertex of the ring stands on the arc
depends on the car (its sill's height against the tyre's): at the rear axle the
template's vertex 4553 is 0.4 cm up the sedan's tyre, 22 cm up the SUV's and 39 cm up
the van's. A prior is a blend of members, so none of its vertices need be at the
bottom: the SUV-centred prior of the built-in offroad stands 7 cm above the ground
there, the fit 4 cm (its lowest vertex over the rear tyre: 4.9 cm against the truth's
0.4 cm), and nothing moves it down -- the surface distance is small, the refinement
moves each vertex along the normal of the tyre's side. Surface-wise the fit is right;
its vertices are not where the style car's are, and that is what the style band of a
spectral mix carries (the offroad with a 10 % lower roof: style fidelity 0.587, of
which 0.23 goes when its 60 worst vertices, these, are put right).

The input's tyres say where the arc is (:func:`.axles.axle_stations`: each axle's
station, radius and ground, read off the tyres' lower arcs to a few millimetres). On
each ring over a tyre, each side, where the fit's lowest outer vertex (outside
:data:`OUTSIDE` of the half width) stands more than :data:`GAP` above the arc, ``b = g
+ r - sqrt(r^2 - dz^2)`` at the ring's station ``dz`` from the axle, the vertex
laterally nearest the bottom of the input's own cross-section there
(:func:`section_bottom`) goes onto that point, and the outer vertices outside it follow
a linear remap of their heights ``[u_0, g + r] -> [b, g + r]`` (that vertex to the
bottom, the axle's height fixed), then onto the input surface at their own station
(:func:`ground_tyre_rings`). The vertices inside it, on the floor's side, keep their
places: the fit's lowest is often an inner vertex the truth has higher up, and brought
down it folded over the tread (measured). Like the planes of :mod:`.rings`, the rule is
read off the members, never assumed: it is applied only to a family it leaves as it is,
member by member, each with its own tyres (:func:`holds_on_members`, from
:func:`tyre_ring_gaps`); a family without tyres (the Umetani cars, no tyres in the
surface) or a car without its wheels (an axle read off an arch's opening has no ground)
is left alone.

Measured on the built-in style cars re-meshed onto the sedan and deformed outside the
family (``bench/fit.py --outside``, docs/fit.md *The rings over a tyre*): style
fidelity of the offroad with a lower roof 0.587 -> 0.391, all three at once 0.540 ->
0.494, the luxury with a lower roof 0.570 -> 0.539, the undeformed offroad 0.444 ->
0.301; no row worse.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .axles import AxleStations, axle_stations
from .frame import FORWARD, LATERAL, UP
from .rings import RingPlanes
from .surface import Surface

__all__ = ["GAP", "OUTSIDE", "ground_tyre_rings", "holds_on_members", "section_bottom",
           "tyre_ring_gaps"]

#: A ring vertex is outside the floor, on the tyre's side of the car, beyond this
#: fraction of the half width from the centre (the built-in tyres' inner faces stand at
#: 68-77 %; the floor between the wheels within about half)
OUTSIDE = 0.6
#: A ring's lowest outer vertex more than this fraction of the diagonal above the arc is
#: brought down (on the members every one is within it: :func:`holds_on_members`)
GAP = 0.002


def _tyres(axles: AxleStations) -> list[tuple[float, float, float]]:
    """``(station, radius, ground)`` of each axle that stands on tyres."""
    ends = ((axles.front, axles.radius[0], axles.ground[0]),
            (axles.rear, axles.radius[1], axles.ground[1]))
    return [(z, r, g) for z, r, g in ends if g is not None and r > 0]


@dataclass(frozen=True)
class _Side:
    """One side of one ring over a tyre: its outer vertices below the axle's height
    (``outer``), the lowest of them and those outside it (``chain``, the lowest first),
    the arc's height at the ring's station (``bottom``) and the axle's (``top``)."""

    outer: np.ndarray
    chain: np.ndarray
    bottom: float
    top: float


def _sides(rings: RingPlanes, X: np.ndarray, axles: AxleStations) -> list[_Side]:
    centre = 0.5 * (X[:, LATERAL].min() + X[:, LATERAL].max())
    half = 0.5 * float(np.ptp(X[:, LATERAL]))
    stations = np.array([np.median(X[r, FORWARD]) for r in rings.rings])
    out = []
    for za, r, g in _tyres(axles):
        top = g + r
        for k in np.flatnonzero(np.abs(stations - za) < r):
            ids = rings.rings[k]
            bottom = top - float(np.sqrt(r * r - (stations[k] - za) ** 2))
            for side in (1.0, -1.0):
                lateral = (X[ids, LATERAL] - centre) * side
                keep = (lateral > OUTSIDE * half) & (X[ids, UP] < top)
                outer, lateral = ids[keep], lateral[keep]
                if not len(outer):
                    continue
                low = int(np.argmin(X[outer, UP]))
                # the lowest and what lies outside it: the tyre's side, not its inner
                # face (the floor side keeps its heights, as on the members)
                chain = outer[lateral >= lateral[low]]
                chain = np.r_[outer[low], chain[chain != outer[low]]]
                out.append(_Side(outer, chain, bottom, top))
    return out


def tyre_ring_gaps(rings: RingPlanes, Y: np.ndarray, axles: AxleStations) -> np.ndarray:
    """How far the lowest outer vertex of each side of each ring over a tyre of
    ``axles`` stands above the tyre's lower arc, in the units of ``Y`` (negative:
    below it); empty where no axle stands on tyres."""
    X = np.asarray(Y, dtype=np.float64)
    return np.array([X[s.chain[0], UP] - s.bottom for s in _sides(rings, X, axles)])


def section_bottom(surface: Surface, station: float, centre: float, half: float,
                   side: float, faces: np.ndarray | None = None) -> np.ndarray | None:
    """The lowest point of the cross-section ``z = station`` of ``surface`` on ``side``
    (``+1.0`` / ``-1.0``: the sign of ``x - centre``) outside :data:`OUTSIDE` of the half
    width ``half``, from where each edge of the faces crossing the plane meets it;
    ``None`` where the section does not reach that side. ``faces``: the ones to look at
    (default all; :func:`ground_tyre_rings` passes those round the tyres, once)."""
    V = surface.vertices
    F = surface.faces if faces is None else faces
    z = V[F][:, :, FORWARD]
    crossing = F[(z.min(axis=1) <= station) & (z.max(axis=1) >= station)]
    a = V[crossing[:, [0, 1, 2]].reshape(-1)]
    b = V[crossing[:, [1, 2, 0]].reshape(-1)]
    dz = b[:, FORWARD] - a[:, FORWARD]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (station - a[:, FORWARD]) / dz
    ok = (dz != 0) & (t >= 0) & (t <= 1)
    P = a[ok] + t[ok, None] * (b[ok] - a[ok])
    P = P[(P[:, LATERAL] - centre) * side > OUTSIDE * half]
    return P[np.argmin(P[:, UP])] if len(P) else None


def _tyre_faces(surface: Surface, axles: AxleStations) -> np.ndarray:
    """The faces of ``surface`` that reach below an axle's height within a tyre's radius
    of it along the length: all a section over a tyre can cross below the axle. Picked
    once, one column at a time -- a section through every face of a 4M-face input costs
    0.1 s and 300 MB, and a fit takes some 40 of them."""
    V, F = surface.vertices, surface.faces
    keep = np.zeros(len(F), dtype=bool)
    z = [V[F[:, k], FORWARD] for k in range(3)]
    low = np.minimum.reduce([V[F[:, k], UP] for k in range(3)])
    z_lo, z_hi = np.minimum.reduce(z), np.maximum.reduce(z)
    for za, r, g in _tyres(axles):
        keep |= (low < g + r) & (z_lo <= za + r) & (z_hi >= za - r)
    return F[keep]


def ground_tyre_rings(
    rings: RingPlanes, Y: np.ndarray, surface: Surface, axles: AxleStations,
    fixed: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """``Y`` with the rings over each tyre of ``axles`` standing on it (the module
    docstring); ``(vertices, share of them moved)``.

    Every ring within the tyre's radius ``r`` of its axle, on each side, whose lowest
    vertex outside :data:`OUTSIDE` of the half width stands more than :data:`GAP` of the
    diagonal above the tyre's lower arc: of those outer vertices below the axle's height
    ``g + r``, the one laterally nearest the bottom of the input's cross-section at the
    ring's station (:func:`section_bottom`: the tyre's tread there, height ``b``) goes
    onto that point, and those outside it, from its height ``u_0``, take ``u' = b + (u -
    u_0)(g + r - b) / (g + r - u_0)``, then the surface point closest to that place at
    their own station. The vertices inside it (the floor's side) keep their places: the
    fit's lowest vertex is often an inner one that the truth has higher up (the
    offroad's, 2-5 cm), which brought down folded over the tread. ``fixed`` (a vertex
    mask: the user's landmarks, the vertices the input does not support) stay put. The
    triangles are the caller's to untangle.
    """
    X = np.array(Y, dtype=np.float64)
    gap = GAP * float(np.linalg.norm(np.ptp(X, axis=0)))
    centre = 0.5 * (X[:, LATERAL].min() + X[:, LATERAL].max())
    half = 0.5 * float(np.ptp(X[:, LATERAL]))
    moved = np.zeros(len(X), dtype=bool)
    placed = np.zeros(len(X), dtype=bool)  # put on the section's bottom itself
    near = _tyre_faces(surface, axles)
    for s in _sides(rings, X, axles):
        if X[s.chain[0], UP] - s.bottom <= gap:
            continue
        station = float(np.median(X[s.outer, FORWARD]))
        side = 1.0 if X[s.chain[0], LATERAL] >= centre else -1.0
        bottom = section_bottom(surface, station, centre, half, side, near)
        if bottom is None:
            continue
        lateral = (X[s.outer, LATERAL] - centre) * side
        pivot = int(np.argmin(np.abs(lateral - (bottom[LATERAL] - centre) * side)))
        chain = s.outer[lateral >= lateral[pivot]]
        u0, b = X[s.outer[pivot], UP], min(float(bottom[UP]), X[s.outer[pivot], UP])
        X[chain, UP] = b + (X[chain, UP] - u0) * (s.top - b) / max(s.top - u0, 1e-12)
        X[s.outer[pivot], [LATERAL, UP]] = bottom[[LATERAL, UP]]
        placed[s.outer[pivot]] = True
        moved[chain] = True
    if fixed is not None:
        moved &= ~fixed
    project = moved & ~placed
    if project.any():
        _, closest, _ = surface.closest(X[project])
        closest[:, FORWARD] = X[project, FORWARD]  # the ring keeps its plane
        X[project] = closest
    X[~moved] = np.asarray(Y, dtype=np.float64)[~moved]
    return X, float(moved.mean())


def holds_on_members(rings: RingPlanes, members: Sequence[np.ndarray], faces: np.ndarray
                     ) -> bool:
    """Whether every member stands on its own tyres as :func:`ground_tyre_rings` asks:
    each read with :func:`.axles.axle_stations`, the lowest outer vertex of no ring over
    a tyre more than :data:`GAP` of the diagonal above its arc (:func:`tyre_ring_gaps`;
    below it is where the sill, lower than the arc near its ends, is the lowest: the
    built-in sport's by 0.9 %); ``False`` where a member shows no tyres or no ring over
    them."""
    for m in members:
        V = np.asarray(m, dtype=np.float64)
        axles = axle_stations(V, faces)
        if axles is None:
            return False
        gaps = tyre_ring_gaps(rings, V, axles)
        limit = GAP * float(np.linalg.norm(np.ptp(V, axis=0)))
        if not len(gaps) or gaps.max() > limit:
            return False
    return True
