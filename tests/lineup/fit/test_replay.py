"""The subdivision replay (:mod:`lineup.fit.replay`) against a family built by the rule.

A synthetic family made by the construction itself: a cube's 8 corners subdivided
(every quad into four by its edge midpoints and its centre, numbered level by level),
each new vertex cast from its parents' mean along a fixed direction of its own onto an
ellipsoid, at the crossing nearest the mean (solved in closed form: the quadratic of a
line and an ellipsoid). Known answers: the model finds the generator's parents and
directions; replayed on a member's own mesh it gives back the member's vertices; on a
finely triangulated new ellipsoid it gives the closed-form construction on that
ellipsoid to within the triangulation's own distance from it.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from lineup import cars
from lineup.fit.cage import DIAGONALS
from lineup.fit.replay import SubdivisionModel, nearest_crossings, replay
from lineup.fit.surface import Surface

LEVELS = 3  # 6 * 4^3 + 2 = 386 vertices


def cube_subdivision(levels: int) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int]]]:
    """Quads ``(6 * 4^levels, 4)`` of a subdivided cube, parents ``(n, 4)`` (an edge
    vertex's ends twice, a face vertex's corners; -1 for the corners) and each level's
    vertex range; corner ``k`` is the cube corner ``DIAGONALS[k]``."""
    c = {tuple(d): k for k, d in enumerate(DIAGONALS.astype(int))}
    quads = []
    for axis in range(3):
        for sign in (-1, 1):
            u, v = [a for a in range(3) if a != axis]
            ring = []
            for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = [0, 0, 0]
                p[axis], p[u], p[v] = sign, su, sv
                ring.append(c[tuple(p)])
            n = np.cross(DIAGONALS[ring[1]] - DIAGONALS[ring[0]],
                         DIAGONALS[ring[2]] - DIAGONALS[ring[0]])
            quads.append(ring if n[axis] * sign > 0 else ring[::-1])  # facing out
    Q = np.array(quads)
    parents = [[-1] * 4 for _ in range(8)]
    ranges = []
    n = 8
    for _ in range(levels):
        lo = n
        edge_id: dict[tuple[int, int], int] = {}
        for q in Q:
            for k in range(4):
                a, b = int(q[k]), int(q[(k + 1) % 4])
                key = (min(a, b), max(a, b))
                if key not in edge_id:
                    edge_id[key] = n
                    parents.append([a, b, a, b])
                    n += 1
        face_id = []
        for q in Q:
            face_id.append(n)
            parents.append([int(x) for x in q])
            n += 1
        new = []
        for q, f in zip(Q, face_id, strict=True):
            e = [edge_id[(min(int(q[k]), int(q[(k + 1) % 4])), max(int(q[k]), int(q[(k + 1) % 4])))]
                 for k in range(4)]
            for k in range(4):
                new.append([int(q[k]), e[k], f, e[k - 1]])
        Q = np.array(new)
        ranges.append((lo, n))
    return Q, np.array(parents), ranges


def directions(parents: np.ndarray, seed: int = 0) -> np.ndarray:
    """Each vertex's direction: its parents' summed (a cube corner's: its diagonal),
    turned by a fixed small random rotation so that no rule is implied."""
    rng = np.random.default_rng(seed)
    D = np.zeros((len(parents), 3))
    D[:8] = DIAGONALS / np.sqrt(3)
    for v in range(8, len(parents)):
        s = D[parents[v]].sum(axis=0) + 0.2 * rng.standard_normal(3)
        D[v] = s / np.linalg.norm(s)
    return D


def ellipsoid_cast(axes: np.ndarray, parents: np.ndarray, D: np.ndarray) -> np.ndarray:
    """The construction on the ellipsoid ``sum (x_a / axes_a)^2 = 1``: the corners its
    support points along the diagonals (``x = A^2 d / sqrt(d^T A^2 d)``), each vertex
    the crossing of its line nearest its parents' mean, in closed form."""
    A2 = axes**2
    X = np.zeros((len(parents), 3))
    X[:8] = A2 * DIAGONALS / np.sqrt(DIAGONALS**2 @ A2)[:, None]
    for v in range(8, len(parents)):
        o, u = X[parents[v]].mean(axis=0), D[v]
        a, b, c = (u * u / A2).sum(), 2 * (o * u / A2).sum(), (o * o / A2).sum() - 1
        roots = np.roots([a, b, c]).real
        X[v] = o + roots[np.argmin(np.abs(roots))] * u
    return X


def triangles(Q: np.ndarray) -> np.ndarray:
    return np.concatenate([Q[:, [0, 1, 2]], Q[:, [0, 2, 3]]])


@pytest.fixture(scope="module")
def family() -> dict:
    Q, parents, ranges = cube_subdivision(LEVELS)
    D = directions(parents)
    members = [ellipsoid_cast(np.array(ax), parents, D)
               for ax in ((0.9, 0.7, 2.2), (1.0, 0.6, 2.0), (0.8, 0.8, 2.4), (1.1, 0.65, 2.1))]
    return {"quads": Q, "faces": triangles(Q), "parents": parents, "ranges": ranges,
            "directions": D, "members": members}


def test_the_model_finds_the_generators_hierarchy_and_directions(family: dict) -> None:
    model = SubdivisionModel.from_members(family["members"], family["faces"])
    assert model is not None
    ranges = [(int(lv.vertices[0]), int(lv.vertices[-1]) + 1) for lv in model.levels]
    assert ranges == family["ranges"]
    for lv in model.levels:
        got = np.sort(lv.parents, axis=1)
        want = np.sort(family["parents"][lv.vertices], axis=1)
        np.testing.assert_array_equal(got, want)
    # a direction is a line's: its sign is free
    cos = np.abs(np.einsum("ij,ij->i", model.direction[8:], family["directions"][8:]))
    np.testing.assert_allclose(cos, 1.0, atol=1e-9)


def test_any_diagonal_of_the_quads_gives_the_same_model(family: dict) -> None:
    # the hierarchy is read from the graph: a quad cut along its other diagonal, or each
    # quad along a random one, joins other vertices but leaves the same parents
    Q, members = family["quads"], family["members"]
    cut = np.random.default_rng(2).random(len(Q)) < 0.5
    for F in (np.concatenate([Q[:, [1, 2, 3]], Q[:, [1, 3, 0]]]),
              np.concatenate([Q[cut][:, [0, 1, 2]], Q[cut][:, [0, 2, 3]],
                              Q[~cut][:, [1, 2, 3]], Q[~cut][:, [1, 3, 0]]])):
        model = SubdivisionModel.from_members(members, F)
        assert model is not None
        for lv in model.levels:
            np.testing.assert_array_equal(np.sort(lv.parents, axis=1),
                                          np.sort(family["parents"][lv.vertices], axis=1))


def test_replayed_on_a_members_own_mesh_it_gives_back_the_member(family: dict) -> None:
    members = family["members"]
    model = SubdivisionModel.from_members(members[:3], family["faces"])
    assert model is not None
    X4 = members[3]  # not among the three the model was read from
    start = X4 + 0.01  # the fit before the replay: only the guard's reference
    X, placed = replay(model, X4[:8], Surface(X4, family["faces"]), start)
    assert placed.all()
    # the mesh is convex and its vertex is on the line: the crossing nearest the
    # parents' mean is the vertex, found exactly on the planar face next to it
    np.testing.assert_allclose(X, X4, atol=1e-9)


def test_replayed_on_a_new_triangulated_ellipsoid_it_is_the_construction_there(
    family: dict,
) -> None:
    model = SubdivisionModel.from_members(family["members"], family["faces"])
    assert model is not None
    axes = np.array([0.95, 0.75, 2.3])
    truth = ellipsoid_cast(axes, family["parents"], family["directions"])
    sphere = trimesh.creation.icosphere(subdivisions=6)
    surf = Surface(sphere.vertices * axes, sphere.faces)
    # the triangulation's distance from the ellipsoid, the budget of every crossing
    # (its vertices are on it, a face centre is the farthest inside)
    centres = surf.vertices[surf.faces].mean(axis=1)
    sagitta = float(np.max(1 - np.sqrt(((centres / axes) ** 2).sum(axis=1)))) * axes.max()
    corners = truth[:8]  # the support points (a vertex of the mesh is within sagitta)
    X, placed = replay(model, corners, surf, truth)
    assert placed.all()
    err = np.linalg.norm(X - truth, axis=1)
    # a crossing is within sagitta / cos(angle to the normal) of the ellipsoid's, and a
    # child inherits its parents' mean error once per level: LEVELS levels, the lines
    # within 60 degrees of the normal -> at most 2 * sagitta per level
    assert err.max() <= 2 * LEVELS * sagitta
    assert err.max() > 0  # the input is another surface: not a copy of the truth


def test_a_hole_is_bridged_and_the_guard_keeps_the_fit(family: dict) -> None:
    members, F, parents = family["members"], family["faces"], family["parents"]
    model = SubdivisionModel.from_members(members[:3], F)
    assert model is not None
    X4 = members[3]
    cut = 0.8 * X4[:, 2].max()
    holed = Surface(X4, F[X4[F].max(axis=1)[:, 2] < cut])  # the +z cap cut away
    # a vertex whose whole ancestry (itself, its parents, theirs...) is on faces that
    # were kept meets the same mesh on the same line: it is found exactly
    kept_vertex = np.zeros(len(X4), dtype=bool)
    kept_vertex[np.unique(holed.faces)] = True
    clean = kept_vertex & (X4[:, 2] < cut - 0.3)
    for v in range(8, len(X4)):
        clean[v] &= bool(clean[parents[v]].all())
    X, placed = replay(model, X4[:8], holed, X4)
    assert clean.sum() > 0.1 * len(X4)  # the +z corners are on the cap: a fifth is clean
    np.testing.assert_allclose(X[clean], X4[clean], atol=1e-9)
    # the winding number closes the hole: a line through it crosses there, within the
    # cap's height above the cut of where the cap was (a vertex not placed keeps the
    # fit's place, here the truth)
    assert placed[clean].all()
    assert np.linalg.norm(X - X4, axis=1).max() <= X4[:, 2].max() - cut
    # a crossing farther than GUARD of the diagonal from the fit before the replay is
    # not taken: the vertex keeps that place, its children are cast from it
    start = X4.copy()
    far = X4[:, 2] > cut
    far[:8] = False  # the corners are given, not cast
    start[far] += 0.1 * holed.diagonal
    X, placed = replay(model, X4[:8], holed, start)
    assert not placed[far].any()
    np.testing.assert_array_equal(X[far], start[far])


def test_nearest_crossings_in_a_box() -> None:
    box = trimesh.creation.box(extents=(2, 2, 2))
    surf = Surface(box.vertices, box.faces)
    # off the top and bottom faces' diagonals (a ray exactly along an edge is rounding)
    origin = np.array([[0.1, 0.3, 0.5], [0.1, 0.3, -0.25], [0.1, 0.3, 0.5]])
    up = np.tile([0.0, 0.0, 1.0], (3, 1))
    t, found = nearest_crossings(surf, origin, up, np.array([2.0, 2.0, 0.3]))
    # the faces z = +-1: from z = 0.5 the top at +0.5 (the bottom at -1.5 is farther),
    # from z = -0.25 the bottom at -0.75 (the top at +1.25); within 0.3 neither
    np.testing.assert_allclose(t[:2], [0.5, -0.75], atol=1e-12)
    assert found.tolist() == [True, True, False] and t[2] == 0.0


def test_not_a_subdivision_family_gives_no_model(family: dict) -> None:
    members, F = family["members"], family["faces"]
    # the vertex order is the hierarchy: two levels swapped is not the family
    n = len(members[0])
    perm = np.arange(n)
    perm[[8, n - 1]] = perm[[n - 1, 8]]
    inv = np.argsort(perm)
    assert SubdivisionModel.from_members([m[perm] for m in members], inv[F]) is None
    # a displacement off its direction on one member (1e-3 of the size) breaks it
    rng = np.random.default_rng(1)
    noisy = [members[0] + 1e-3 * rng.standard_normal(members[0].shape), *members[1:]]
    assert SubdivisionModel.from_members(noisy, F) is None
    # one member shows no direction; another vertex count is no cube subdivision
    assert SubdivisionModel.from_members(members[:1], F) is None
    fam = cars.prototype_family()
    built_in = list(fam.values())
    assert SubdivisionModel.from_members([m.vertices for m in built_in], built_in[0].faces) is None
