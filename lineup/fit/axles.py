"""The axles read off a car's tyres, and the prior's wheelbase matched to them.

A prior centred at one member (:mod:`.morph`: the built-in style cars are variations of
one prototype) carries that member's wheelbase, scaled with its length. A style car
whose axles sit elsewhere -- the built-in luxury, a sedan 0.3 m longer with a longer
front overhang, is fitted nearest the compact, whose rear overhang is 15 % of its length
against the luxury's 20 % -- keeps the member's rings at the member's stations: the
refinement moves vertices along the surface normal, and nothing on a flat flank pulls
them along the length. Measured: the prior's rear axle 6.4 cm forward of the input's,
correspondence 0.61 % (docs/fit.md, *The wheelbase, read off the tyres*).

The tyres say where the axles are. Below the sill a tyre is a circle standing on the
ground: its lowest points, seen from the side, lie on ``(z - z_a)^2 + (u - r)^2 = r^2``
with ``u`` the height over the ground. That is linear in ``(z_a, r)`` and one constant,
so a least-squares fit of the lower envelope gives the axle station ``z_a`` -- to
2.5 mm (0.05 % of the diagonal) on the built-in cars, whatever their flares do to the
radius. A car without its wheels has a hole where each tyre was, centred on its axle:
the centre of the circle fitted to that boundary loop, seen from the side (to 2 cm).
The prior is measured the same way and warped along its length (a monotone cubic
through its two ends, fixed, and its axles, moved onto the input's) before the
refinement starts from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import PchipInterpolator
from scipy.sparse.csgraph import connected_components

from ..meshio.validation import edge_counts
from .frame import FORWARD, LATERAL, UP

__all__ = ["AxleStations", "axle_stations", "boundary_loops", "circle", "matched_wheelbase",
           "tangent_circle"]

#: The part of the car a tyre's lower arc is looked for in: below this fraction of the
#: car's height over the tyre's lowest point (the built-in cars' sills, away from the
#: tyres, sit at 8.7-15.4 % of the height) and outside this fraction of the half width
#: from the centre (the floor between the wheels is higher anyway; the tyres' inner
#: faces stand at 68-77 %).
ARC_HEIGHT = 0.06
ARC_OUTSIDE = 0.3
#: A tyre's radius lies within this range of the car's length (the built-in family:
#: 6.5-8.2 %); a flat sill fitted as a circle has a radius of metres, an empty arch none.
RADIUS_RANGE = (0.04, 0.12)
#: The arc's points are within this fraction of its radius of the circle (the built-in
#: tyres: 0-0.7 %, their flares included).
ARC_RMS = 0.02
#: ... and within this fraction where the arc is read through points sampled on the
#: lowest faces (:func:`_low_band_samples`): a coarse CAD-like re-mesh's facets put the
#: envelope 1.3-2.8 % of the radius off the tyre (the built-in cars with panel gaps,
#: decimated to ~30k faces: 9 of 24 rear arcs over 2 %, no axles read), where what else
#: passes the radius and the position tests -- the Umetani cars' shrink-wrapped bottoms,
#: which show no tyres -- is 19 % or more off a circle
ARC_RMS_SAMPLED = 0.04
#: A wheel arch's opening (a car without its wheels) is read where at least this many
#: boundary vertices lie within this fraction of their circle's radius of it, in the
#: side view (the built-in cars' openings: 12-19 %, the disc lies on the curved lower
#: body; their centres 0-16 mm from the axle, against 0-2.5 mm for the tyres' arcs).
OPENING_MIN = 8
OPENING_RMS = 0.25
#: An axle whose two sides disagree by more than this fraction of the length: the side
#: with the smaller residual is taken.
SIDES_AGREE = 0.01
#: An input axle farther than this fraction of the length from the prior's is not a
#: tyre of the car the prior was fitted to (the built-in style cars' priors: at most
#: 1.3 %, the luxury's rear axle): no warp.
MAX_MOVE = 0.05


def tangent_circle(z: np.ndarray, u: np.ndarray) -> tuple[float, float, float]:
    """The circle standing on the ground ``u = 0`` through the points ``(z, u)``:
    ``(z_a, r, rms)`` -- its centre's station, its radius and the points' root-mean-
    square distance from it.

    ``(z - z_a)^2 + (u - r)^2 = r^2`` is ``z^2 + u^2 = 2 z_a z + 2 r u - z_a^2``: linear
    in ``(2 z_a, 2 r, -z_a^2)`` taken as three free unknowns (the algebraic circle fit,
    Kasa 1976, with the tangency to the ground built in); exact for points on such a
    circle.
    """
    A = np.stack([z, u, np.ones_like(z)], axis=1)
    coef, *_ = np.linalg.lstsq(A, z * z + u * u, rcond=None)
    za, r = 0.5 * coef[0], 0.5 * coef[1]
    rms = float(np.sqrt(np.mean((np.hypot(z - za, u - r) - r) ** 2)))
    return float(za), float(r), rms


@dataclass(frozen=True)
class AxleStations:
    """The front and rear axle stations (length coordinate, template frame), the tyre
    radius measured at each, and the height of the ground its tyres stand on (their
    lower arcs' lowest point; ``None`` where the axle was read off a wheel arch's
    opening: a car without that end's wheels)."""

    front: float
    rear: float
    radius: tuple[float, float]
    ground: tuple[float | None, float | None] = (None, None)

    def to_dict(self) -> dict[str, float | list[float] | list[float | None]]:
        return {"front": self.front, "rear": self.rear, "radius": list(self.radius),
                "ground": list(self.ground)}


def _lower_envelope(P: np.ndarray, step: float) -> np.ndarray:
    """The lowest of ``P`` in each ``step``-wide slice along the length."""
    z = P[:, FORWARD]
    bins = np.floor((z - z.min()) / step).astype(np.int64)
    order = np.lexsort((P[:, UP], bins))  # by slice, then by height
    first = np.r_[True, bins[order][1:] != bins[order][:-1]]
    return P[order[first]]


def circle(z: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float]:
    """The least-squares circle through the points ``(z, y)`` (Kasa 1976's algebraic
    fit, ``z^2 + y^2 = a z + b y + c``): ``(z_c, y_c, r, rms)``."""
    A = np.stack([z, y, np.ones_like(z)], axis=1)
    (a, b, c), *_ = np.linalg.lstsq(A, z * z + y * y, rcond=None)
    zc, yc = 0.5 * a, 0.5 * b
    r = float(np.sqrt(max(c + zc * zc + yc * yc, 0.0)))
    rms = float(np.sqrt(np.mean((np.hypot(z - zc, y - yc) - r) ** 2)))
    return float(zc), float(yc), r, rms


def boundary_loops(V: np.ndarray, F: np.ndarray) -> list[np.ndarray]:
    """The positions of the vertices of each boundary of ``(V, F)`` (the edges one face
    uses, joined where they share a vertex): one array per hole or open border."""
    edges, count = edge_counts(F)
    rim = edges[count == 1]
    if not len(rim):
        return []
    ids, inv = np.unique(rim, return_inverse=True)
    inv = inv.reshape(-1, 2)
    g = sp.coo_matrix((np.ones(len(inv)), (inv[:, 0], inv[:, 1])), shape=(len(ids),) * 2)
    _, label = connected_components(g, directed=False)
    P = np.asarray(V, dtype=np.float64)[ids]
    # one sort, not one mask per loop: a cloud of loose triangles has a loop per face
    order = np.argsort(label, kind="stable")
    return np.split(P[order], np.cumsum(np.bincount(label))[:-1])


def _opening(loop: np.ndarray, length: float) -> tuple[float, float, float, float] | None:
    """``(rms, station, radius, nan)`` of a wheel arch's opening from the vertices of one
    boundary ``loop`` (a car without its wheels: the tyre's disc is a hole, centred on
    the axle; no tyre, so no ground under it), or ``None`` where it is not a circle of a
    tyre's size in the side view."""
    if len(loop) < OPENING_MIN:
        return None
    zc, _, r, rms = circle(loop[:, FORWARD], loop[:, UP])
    if RADIUS_RANGE[0] * length <= r <= RADIUS_RANGE[1] * length and rms <= OPENING_RMS * r:
        return rms, zc, r, float("nan")
    return None


def _tyre_arc(P: np.ndarray, height: float, length: float, step: float,
              rms_max: float = ARC_RMS) -> tuple[float, float, float, float] | None:
    """``(rms, station, radius, ground)`` of the tyre whose side is the points ``P`` (one
    end, one side, outside the floor), from the lower envelope of its lowest points, or
    ``None`` where they are not a tyre's lower arc."""
    if not len(P):
        return None
    # each tyre stands on its own ground: a car levelled to a few tenths of a degree
    # has its two axles' contact points a centimetre apart in height
    y0 = float(P[:, UP].min())
    low = P[P[:, UP] < y0 + ARC_HEIGHT * height]
    env = _lower_envelope(low, step) if len(low) >= 5 else low[:0]
    if len(env) < 5:
        return None
    z = env[:, FORWARD]
    za, r, rms = tangent_circle(z, env[:, UP] - y0)
    lo, hi = z.min(), z.max()
    inside = lo + 0.25 * (hi - lo) <= za <= hi - 0.25 * (hi - lo)  # an arc, not an end
    ok = RADIUS_RANGE[0] * length <= r <= RADIUS_RANGE[1] * length and rms <= rms_max * r
    return (rms, za, r, y0) if ok and inside else None


def _axle(X: np.ndarray, loops: list[np.ndarray], front: bool, height: float, xc: float,
          half: float, length: float, step: float, rms_max: float = ARC_RMS
          ) -> tuple[float, float, float] | None:
    """One axle's station, radius and ground (``nan`` unless every side taken is a
    tyre) from the two tyres of one end (their lower arcs, within ``rms_max`` of the
    radius of a circle; where a side shows none, its arch's opening among the boundary
    ``loops``), or ``None``."""
    mid = 0.5 * (X[:, FORWARD].min() + X[:, FORWARD].max())
    end = X[(X[:, FORWARD] > mid) == front]
    lateral = end[:, LATERAL] - xc
    arcs = []
    for side in (1.0, -1.0):
        ours = (np.sign(lateral) == side) & (np.abs(lateral) > ARC_OUTSIDE * half)
        arc = _tyre_arc(end[ours], height, length, step, rms_max)
        if arc is None:
            here = [c for c in loops if (c[:, FORWARD].mean() > mid) == front
                    and (c[:, LATERAL].mean() - xc) * side > ARC_OUTSIDE * half
                    and c[:, UP].mean() < X[:, UP].min() + 0.5 * height]
            holes = [h for h in (_opening(c, length) for c in here) if h is not None]
            arc = min(holes, key=lambda h: h[0] / h[2]) if holes else None
        if arc is not None:
            arcs.append(arc)
    if not arcs:
        return None
    arcs.sort()
    if len(arcs) == 2 and abs(arcs[0][1] - arcs[1][1]) <= SIDES_AGREE * length:
        (_, z0, r0, g0), (_, z1, r1, g1) = arcs
        return 0.5 * (z0 + z1), 0.5 * (r0 + r1), 0.5 * (g0 + g1)  # nan with an opening
    return arcs[0][1], arcs[0][2], arcs[0][3]


#: Points sampled on the faces of the lowest band, where the vertices show no tyre's
#: arc (area-uniform, this many in all): a decimated tyre has a vertex here and there
#: across its tread, and the lowest *vertex* of a slice is seldom on the tread's lowest
#: line (the built-in gt, 15 % longer and re-meshed: 8-10 vertices per arc, 3-9 cm up
#: and down, no arc read).
LOW_SAMPLES = 20_000


def _low_band_samples(V: np.ndarray, F: np.ndarray, top: float, seed: int = 0
                      ) -> np.ndarray:
    """Area-uniform points on the faces of ``(V, F)`` with a corner below height
    ``top`` (:data:`LOW_SAMPLES` of them; fixed seed: the same car, the same points)."""
    low = F[(V[F][:, :, UP] < top).any(axis=1)]
    if not len(low):
        return np.empty((0, 3))
    T = V[low]
    area = 0.5 * np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    if not area.sum() > 0:
        return np.empty((0, 3))
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(low), LOW_SAMPLES, p=area / area.sum())
    a, b = rng.random((2, LOW_SAMPLES))
    flip = a + b > 1.0  # fold the unit square onto the triangle
    a[flip], b[flip] = 1.0 - a[flip], 1.0 - b[flip]
    t = T[pick]
    return t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])


def axle_stations(V: np.ndarray, F: np.ndarray) -> AxleStations | None:
    """The axles of the car ``(V, F)`` in the template frame (+y up, +z forward), read
    off the lower arcs of its tyres (:func:`tangent_circle` on the lower envelope of
    each side's lowest points, sliced at a third of the median edge: its vertices, and
    where they show no arc, points sampled on its lowest faces as well,
    :func:`_low_band_samples`); ``None`` where either end shows no tyre (a car without
    wheels, not a car)."""
    used = np.unique(np.asarray(F, dtype=np.int64))
    if len(used) < 10:
        return None
    X = np.asarray(V, dtype=np.float64)[used]
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    # an opening has a tyre's perimeter of vertices: the loose triangles of a cloud and
    # the small holes of a scan are no candidates, and are not looked at one by one
    loops = [c for c in boundary_loops(V, F) if len(c) >= OPENING_MIN]
    step = float(np.median(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1))) / 3.0
    height = float(np.ptp(X[:, UP]))
    length = float(np.ptp(X[:, FORWARD]))
    xc = 0.5 * float(X[:, LATERAL].min() + X[:, LATERAL].max())
    half = 0.5 * float(np.ptp(X[:, LATERAL]))
    if not (step > 0 and height > 0 and length > 0):
        return None
    front = _axle(X, loops, True, height, xc, half, length, step)
    rear = _axle(X, loops, False, height, xc, half, length, step)
    if front is None or rear is None:
        # no arc in the vertices: points on the lowest faces as well. A tyre's lowest arc
        # lies within ARC_HEIGHT of its own ground, which is within a few per cent of the
        # height of the car's lowest point: the band below twice that holds every arc.
        # (Only then: on a tyre whose vertices do show the arc the samples add the
        # facets' chords: the prototypes' stations 0.2-2 mm off their specs, radii 2-3 %
        # small, against exact from the vertices.)
        band = _low_band_samples(np.asarray(V, dtype=np.float64),
                                 np.asarray(F, dtype=np.int64),
                                 float(X[:, UP].min()) + 2.0 * ARC_HEIGHT * height)
        Xs = np.concatenate([X, band])
        front = front or _axle(Xs, loops, True, height, xc, half, length, step,
                               ARC_RMS_SAMPLED)
        rear = rear or _axle(Xs, loops, False, height, xc, half, length, step,
                             ARC_RMS_SAMPLED)
    if front is None or rear is None or not rear[0] < front[0]:
        return None
    return AxleStations(front[0], rear[0], (front[1], rear[1]),
                        (_known(front[2]), _known(rear[2])))


def _known(x: float) -> float | None:
    return None if np.isnan(x) else float(x)


def matched_wheelbase(
    X: np.ndarray, faces: np.ndarray, target: AxleStations | None
) -> tuple[np.ndarray, dict[str, object] | None]:
    """``X`` (a fitted prior, template frame) warped along its length so that its axles
    (:func:`axle_stations`) land on ``target``'s: ``z' = w(z)`` with ``w`` the monotone
    cubic (Pchip) through ``(z_min, z_min)``, ``(rear, target.rear)``, ``(front,
    target.front)``, ``(z_max, z_max)`` -- the ends stay, the axles move, nothing folds.
    Returns ``X`` unchanged and ``None`` where either car shows no axles, or where an
    input axle is more than ``MAX_MOVE`` of the length from the prior's; else the warped
    vertices and ``{input, prior, moved}`` for the report."""
    mine = axle_stations(X, faces)
    if target is None or mine is None:
        return X, None
    z = X[:, FORWARD]
    lo, hi = float(z.min()), float(z.max())
    length = hi - lo
    moved = (target.front - mine.front, target.rear - mine.rear)
    if max(abs(m) for m in moved) > MAX_MOVE * length or not (
        lo < target.rear < target.front < hi
    ):
        return X, None
    warp = PchipInterpolator([lo, mine.rear, mine.front, hi], [lo, target.rear, target.front, hi])
    out = np.array(X, dtype=np.float64)
    out[:, FORWARD] = warp(z)
    return out, {"input": target.to_dict(), "prior": mine.to_dict(),
                 "moved": [float(m) for m in moved]}
