"""Planar rings (:mod:`lineup.fit.rings`) on the built-in family, whose generator puts
every ring of every car at one station (:mod:`lineup.cars`: ``(N_RINGS - 1)`` rings of
``N_AROUND`` vertices between two poles)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lineup import cars
from lineup.fit.rings import FACING, MAX_MOVE, RingPlanes, planar_rings
from lineup.fit.surface import Surface
from lineup.mesh import vertex_normals


@pytest.fixture(scope="module")
def members() -> list[np.ndarray]:
    return [np.asarray(m.vertices) for m in cars.prototype_family().values()]


@dataclass(frozen=True)
class Member:
    """One member (the sedan) with the family's rings, its surface and normals."""

    rings: RingPlanes
    V: np.ndarray
    F: np.ndarray
    N: np.ndarray
    surface: Surface


@pytest.fixture(scope="module")
def sedan(members: list[np.ndarray]) -> Member:
    rings = RingPlanes.from_members(members)
    assert rings is not None
    V, F = members[1], cars.template_faces()
    return Member(rings, V, F, vertex_normals(V, F), Surface(V, F))


def test_the_generators_rings_are_found_and_the_poles_are_not(members: list[np.ndarray]
                                                              ) -> None:
    """A class is one station: the template's rings at one canonical station (the
    vertical front and rear faces hold several concentric rings in one plane) are one
    class, every other ring is a class of its own."""
    rings = RingPlanes.from_members(members)
    assert rings is not None
    zeta, _ = cars._canonical_rings()
    assert len(rings.rings) == len(np.unique(zeta))
    n = len(members[0])
    found = np.sort(np.concatenate(rings.rings))
    assert np.array_equal(found, np.arange(1, n - 1))  # vertex 0 and n - 1: the poles
    # each template ring (vertices 1 + i * N_AROUND, ...) lies in one class whole
    of = np.empty(n, dtype=int)
    for k, r in enumerate(rings.rings):
        of[r] = k
    template_rings = (np.arange(1, n - 1) - 1) // cars.N_AROUND
    for i in range(cars.N_RINGS - 1):
        assert len(np.unique(of[1:-1][template_rings == i])) == 1


def test_a_family_without_cross_sections_has_no_rings(members: list[np.ndarray]) -> None:
    # each member turned by its own small angle about the up axis: no vertex class keeps
    # one length coordinate on every member (a mirror pair would, but two is no ring)
    turned = [m @ Rotation.from_euler("y", 0.5 * (k + 1), degrees=True).as_matrix().T
              for k, m in enumerate(members)]
    assert RingPlanes.from_members(turned) is None
    assert RingPlanes.from_members(members[:1]) is None


def test_a_member_on_its_own_surface_is_left_where_it_is(sedan: Member) -> None:
    # every ring is already at one station (its median) and on the surface, so the
    # closest surface point of each vertex is the vertex itself
    V, N = sedan.V, sedan.N
    X, share = planar_rings(sedan.rings, V, sedan.surface, N)
    assert np.abs(X - V).max() < 1e-12
    assert share == pytest.approx(np.count_nonzero(np.abs(N[1:-1, 2]) <= FACING) / len(V))


def test_vertices_slid_along_the_length_come_back_to_their_ring(sedan: Member) -> None:
    """Each vertex slid on the surface by an independent ``dz ~ U(-s, s)``: the median of
    a ring's 64 slid stations is within ``~1.25 sigma / sqrt(64) = 0.16 sigma`` of the
    station, so where the surface runs along the length the error along it drops about
    sixfold; the front and rear faces, where the closest point leaves the plane, keep
    part of it. Half the error is a bound every draw meets."""
    V, surface = sedan.V, sedan.surface
    rng = np.random.default_rng(0)
    s = 0.004 * surface.diagonal
    slid = V.copy()
    slid[:, 2] += rng.uniform(-s, s, len(V))
    _, slid, _ = surface.closest(slid)
    X, _ = planar_rings(sedan.rings, slid, surface, sedan.N)
    before = np.linalg.norm(slid - V, axis=1).mean()
    after = np.linalg.norm(X - V, axis=1).mean()
    assert after < 0.5 * before
    assert surface.closest(X)[0].max() < 1e-9  # on the surface


def test_where_the_surface_faces_the_length_axis_nothing_moves(sedan: Member) -> None:
    # the flat front face: a vertex's z there is its place along the normal (a grille's
    # recess), not a slide; pushed along z it stays where it was put
    V, N = sedan.V, sedan.N
    facing = np.flatnonzero(np.abs(N[:, 2]) > FACING)
    assert len(facing) > cars.N_AROUND  # the front and rear faces
    pushed = V.copy()
    pushed[facing, 2] += 0.005 * sedan.surface.diagonal
    X, _ = planar_rings(sedan.rings, pushed, sedan.surface, N)
    assert np.array_equal(X[facing], pushed[facing])


def test_fixed_vertices_stay_and_the_rest_of_their_ring_moves_onto_the_surface(
        sedan: Member) -> None:
    V, N = sedan.V, sedan.N
    ring = sedan.rings.rings[40]
    slid = V.copy()
    slid[ring, 2] += 0.001 * sedan.surface.diagonal  # the whole ring, off the surface
    fixed = np.zeros(len(V), dtype=bool)
    fixed[ring[: len(ring) // 2]] = True
    X, _ = planar_rings(sedan.rings, slid, sedan.surface, N, fixed)
    assert np.array_equal(X[fixed], slid[fixed])  # left off the surface, as given
    free = ring[len(ring) // 2:]
    free = free[np.abs(N[free, 2]) <= FACING]
    assert len(free) > 0
    assert sedan.surface.closest(X[free])[0].max() < 1e-9  # moved onto it


def test_a_vertex_that_would_move_too_far_keeps_its_place(sedan: Member) -> None:
    V, surface, N = sedan.V, sedan.surface, sedan.N
    far = V.copy()
    ring = sedan.rings.rings[40]
    v = ring[5]
    # a side vertex put 3 % of the diagonal along the length: the ring's median stays,
    # the way back is longer than MAX_MOVE (2 %)
    far[v, 2] += 0.03 * surface.diagonal
    assert MAX_MOVE < 0.03
    assert abs(N[v, 2]) <= FACING  # a vertex the stage moves
    X, share = planar_rings(sedan.rings, far, surface, N)
    assert np.array_equal(X[v], far[v])
    moved = np.count_nonzero(np.abs(N[1:-1, 2]) <= FACING) - 1
    assert share == pytest.approx(moved / len(V))
