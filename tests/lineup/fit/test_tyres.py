"""The rings over a tyre stood on it (:mod:`lineup.fit.tyres`) on the built-in family,
whose generator wraps the lower body down onto each tyre (:mod:`lineup.cars`: on every
ring within the tyre's radius of its axle the lowest outer vertex is put on the tyre's
circle, ``min(circle, sill)``, the outer vertices above it remapped up to the axle)."""

from __future__ import annotations

import numpy as np
import pytest

from lineup import cars
from lineup.fit.axles import AxleStations, axle_stations
from lineup.fit.frame import UP
from lineup.fit.rings import RingPlanes
from lineup.fit.surface import Surface
from lineup.fit.tyres import GAP, ground_tyre_rings, holds_on_members, tyre_ring_gaps


@pytest.fixture(scope="module")
def rings() -> RingPlanes:
    r = RingPlanes.from_members([m.vertices for m in cars.prototype_family().values()])
    assert r is not None
    return r


def _lifted(rings: RingPlanes, V: np.ndarray, axles: AxleStations, lift: float
            ) -> tuple[np.ndarray, np.ndarray]:
    """``V`` with each tyre ring's lowest outer vertex that stands on the arc ``lift``
    higher, and every outer vertex below the axle with it, by the inverse of the rule's
    remap (``u = u_0 + (u' - b)(top - u_0) / (top - b)``, ``u_0 = b + lift``: monotone,
    so the lowest stays the lowest); and the mask of the chains the rule remaps (the
    lowest and what lies outside it; the floor side, inside it, stays lifted). Where
    the sill, not the arc, is the lowest -- near the arc's ends -- nothing is lifted."""
    from lineup.fit.tyres import _sides

    X = np.array(V, dtype=np.float64)
    lifted = np.zeros(len(X), dtype=bool)
    for s in _sides(rings, X, axles):
        if abs(X[s.chain[0], UP] - s.bottom) > 1e-3:
            continue
        u0 = s.bottom + lift
        heights = X[s.outer, UP]
        X[s.outer, UP] = u0 + (heights - s.bottom) * (s.top - u0) / (s.top - s.bottom)
        lifted[s.chain] = True
    return X, lifted


def test_every_built_in_car_stands_on_its_tyres(rings: RingPlanes) -> None:
    F = cars.template_faces()
    # the prototypes and the style cars alike: 36-44 ring sides over the four tyres,
    # none more than GAP above its arc (the prototypes' within 0.006 % of the diagonal,
    # the sport's lowest sill 0.9 % *below* the arc's steep ends: the rule is one-sided)
    for name, car in cars.builtin_cars().items():
        V = car.vertices
        gaps = tyre_ring_gaps(rings, V, axle_stations(V, F))
        assert len(gaps) >= 36, name
        assert gaps.max() <= GAP * car.diagonal, name
    assert holds_on_members(rings, [m.vertices for m in cars.prototype_family().values()], F)


def test_a_member_is_left_where_it_is(rings: RingPlanes) -> None:
    sedan = cars.car("sedan")
    V, F = sedan.vertices, sedan.faces
    Y, share = ground_tyre_rings(rings, V, Surface(V, F), axle_stations(V, F))
    assert share == 0.0
    np.testing.assert_array_equal(Y, V)


def test_rings_lifted_off_their_tyres_stand_on_them_again(rings: RingPlanes) -> None:
    # the rule's remap inverted, 2 cm up: the rule puts every lifted vertex back exactly.
    # The lowest goes to the bottom of the surface's cross-section at its ring's station,
    # which on the member's own surface is the member's vertex itself (the ring is a
    # section: its polygon's lowest point is a vertex), and the rest follow the linear
    # remap with the same two fixed points back onto places that are vertices of the
    # surface, their own closest points
    sedan = cars.car("sedan")
    V, F = sedan.vertices, sedan.faces
    axles = axle_stations(V, F)
    assert axles is not None and None not in axles.ground
    X, lifted = _lifted(rings, V, axles, 0.02)
    assert lifted.sum() >= 2 * 44 and np.abs(X - V).max() > 0.015
    Y, share = ground_tyre_rings(rings, X, Surface(V, F), axles)
    assert share == pytest.approx(lifted.mean())
    np.testing.assert_allclose(Y[lifted], V[lifted], atol=1e-9)
    np.testing.assert_array_equal(Y[~lifted], X[~lifted])  # the floor side as it was


def test_fixed_vertices_and_cars_without_tyres_stay(rings: RingPlanes) -> None:
    sedan = cars.car("sedan")
    V, F = sedan.vertices, sedan.faces
    axles = axle_stations(V, F)
    X, lifted = _lifted(rings, V, axles, 0.02)
    fixed = np.zeros(len(V), dtype=bool)
    fixed[np.flatnonzero(lifted)[::2]] = True
    Y, _ = ground_tyre_rings(rings, X, Surface(V, F), axles, fixed)
    np.testing.assert_array_equal(Y[fixed], X[fixed])
    np.testing.assert_allclose(Y[lifted & ~fixed], V[lifted & ~fixed], atol=1e-9)
    # axles read off arch openings (a car without its wheels) have no ground: no move
    bare = AxleStations(axles.front, axles.rear, axles.radius)
    Y, share = ground_tyre_rings(rings, X, Surface(V, F), bare)
    assert share == 0.0 and len(tyre_ring_gaps(rings, X, bare)) == 0
    np.testing.assert_array_equal(Y, X)


def test_a_family_whose_member_floats_over_its_tyres_has_no_such_rule(
    rings: RingPlanes,
) -> None:
    from lineup.fit.tyres import _sides

    fam = cars.prototype_family()
    F = cars.template_faces()
    members = [m.vertices for m in fam.values()]
    suv = members[2]
    # the ring over each axle lifted 3 cm off the SUV's tyres, the rest left: the tyres'
    # arcs, read off the rest, stay where they were and that ring floats above them
    # (every ring lifted would lift the tyre itself, and its arc with it)
    axles = axle_stations(suv, F)
    floating = np.array(suv, dtype=np.float64)
    for za in (axles.front, axles.rear):
        over = [s for s in _sides(rings, suv, axles) if abs(suv[s.chain[0], 2] - za) < 0.05]
        for s in over:
            floating[s.outer, UP] += 0.03
    members[2] = floating
    assert not holds_on_members(rings, members, F)
    # members without their tyres (the sedan's tyre and rim faces cut from every one:
    # an arch's opening is read, which has no ground): no rule either
    members[2] = suv
    assert holds_on_members(rings, members, F)
    wheel = np.isin(cars.part_labels("sedan"), [cars.PART_TYRE, cars.PART_RIM])
    assert not holds_on_members(rings, members, F[~wheel[F].any(axis=1)])


def test_the_vertex_over_the_tread_goes_down_not_the_fits_lowest(rings: RingPlanes) -> None:
    # a fit's lowest vertex over a tyre is often an inner one the truth has higher up
    # (the offroad's: 2-5 cm): brought down, it folded over the tread (the bench's faces
    # against the truth 0-2 -> 12-14). The rule brings down the vertex laterally nearest
    # the section's bottom and leaves the inner one where it is.
    from lineup.fit.tyres import _sides

    sedan = cars.car("sedan")
    V, F = sedan.vertices, sedan.faces
    axles = axle_stations(V, F)
    X, lifted = _lifted(rings, V, axles, 0.03)
    inner = []
    for s in _sides(rings, V, axles):
        k = s.chain[0]
        if not lifted[k]:
            continue
        side = np.sign(V[k, 0])
        inside = s.outer[V[s.outer, 0] * side < V[k, 0] * side]
        if len(inside):
            j = inside[np.argmax(V[inside, 0] * side)]  # the next one in, on the floor side
            X[j, UP] = s.bottom + 0.015  # now the lowest, 1.5 cm up
            inner.append(j)
    assert len(inner) >= 20
    Y, _ = ground_tyre_rings(rings, X, Surface(V, F), axles)
    np.testing.assert_allclose(Y[lifted], V[lifted], atol=1e-9)
    np.testing.assert_array_equal(Y[inner], X[inner])


def test_the_bottom_of_a_section_is_the_rings_lowest_vertex(rings: RingPlanes) -> None:
    from lineup.fit.tyres import OUTSIDE, section_bottom

    sedan = cars.car("sedan")
    V, F = sedan.vertices, sedan.faces
    surface, half = Surface(V, F), 0.5 * float(np.ptp(V[:, 0]))
    for ids in rings.rings[10:80:7]:
        station = float(V[ids[0], 2])
        for side in (1.0, -1.0):
            outer = ids[V[ids, 0] * side > OUTSIDE * half]
            got = section_bottom(surface, station, 0.0, half, side)
            # a ring is a cross-section: its polygon's lowest point is one of its vertices
            np.testing.assert_allclose(got, V[outer[np.argmin(V[outer, 1])]], atol=1e-12)
    assert section_bottom(surface, float(V[:, 2].max()) + 1.0, 0.0, half, 1.0) is None
