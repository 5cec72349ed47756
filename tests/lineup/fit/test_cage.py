"""The cage prior (:mod:`lineup.fit.cage`): the trilinear map and its known answers.

Identities: the weights of the unit cube's corners reproduce the parameter point
(``H`` of the unit cube is the identity) and sum to 1; the analytic Jacobian is the
derivative of the map; Newton inverts a non-folded cage. And the model's own answer: a
family whose members are *affine* images of one car has no modes (an affine map of
the corners is the same affine map of the trilinear image, ``H_{A C} = A H_C`` because
the weights sum to 1, so every member has the same parameter points), and its fit onto
another affine image of that car is that image. The corners read off the surface: a
box's corners are its support points along the cube diagonals under every positive
scaling, so a family of scaled boxes is anchored and its cage, pinned at a new box's
support points, *is* that box (no ICP involved); a bump past a corner breaks it.
"""

from __future__ import annotations

import numpy as np
import trimesh

from lineup import cars
from lineup.fit.cage import (
    BITS,
    DIAGONALS,
    CageModel,
    VertexLines,
    along_lines,
    anchored,
    blend_crossings,
    cage_jacobian,
    corner_weights,
    fit_cage,
    invert_cage,
    support_points,
)
from lineup.fit.surface import Surface
from lineup.meshio import load_mesh


def test_unit_cube_cage_is_the_identity_and_weights_sum_to_one() -> None:
    Q = np.random.default_rng(0).uniform(-0.2, 1.2, (50, 3))
    W = corner_weights(Q)
    np.testing.assert_allclose(W.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(W @ BITS.astype(float), Q, atol=1e-12)
    J = cage_jacobian(BITS.astype(float), Q)
    np.testing.assert_allclose(J, np.broadcast_to(np.eye(3), J.shape), atol=1e-12)


def test_jacobian_and_inverse_of_a_warped_cage() -> None:
    rng = np.random.default_rng(1)
    C = BITS * np.array([1.8, 1.3, 4.5]) + rng.uniform(-0.15, 0.15, (8, 3))
    Q = rng.uniform(0, 1, (40, 3))
    h = 1e-6
    for a in range(3):
        dQ = Q.copy()
        dQ[:, a] += h
        fd = (corner_weights(dQ) @ C - corner_weights(Q) @ C) / h
        np.testing.assert_allclose(cage_jacobian(C, Q)[:, :, a], fd, atol=1e-5)
    np.testing.assert_allclose(invert_cage(C, corner_weights(Q) @ C), Q, atol=1e-10)


def _affine(V: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    A = np.eye(3) + rng.uniform(-0.08, 0.08, (3, 3))
    return V @ A.T + rng.uniform(-0.1, 0.1, 3)


def test_affine_family_has_no_modes_and_fits_an_affine_member_exactly() -> None:
    sedan = cars.prototype_family()["sedan"]
    rng = np.random.default_rng(2)
    members = [sedan.vertices] + [_affine(sedan.vertices, rng) for _ in range(3)]
    model = CageModel.from_members(members, sedan.faces)
    assert model is not None and model.k == 0
    target = _affine(sedan.vertices, rng)
    surf = Surface(target, sedan.faces)
    P, N = surf.sample(20_000)
    # ICP converges slowly along the surface (a tangential slide changes the distances
    # only at second order): 100 iterations, where the pipeline's 20 stop earlier
    fit = fit_cage(model, surf, P, N, start=members[1], iterations=100)
    F = sedan.faces
    edge = float(np.linalg.norm(target[F[:, 1]] - target[F[:, 0]], axis=1).mean())
    # the backward half of the ICP data term pulls a vertex to the centroid of the
    # samples nearest to it, not exactly onto itself: the fixed point sits within a
    # fraction of an edge of the exact answer
    err = np.linalg.norm(fit.vertices - target, axis=1)
    assert err.mean() < 0.05 * edge


def test_no_cage_without_a_family() -> None:
    sedan = cars.prototype_family()["sedan"]
    assert CageModel.from_members([sedan.vertices], sedan.faces) is None


def _box() -> tuple[np.ndarray, np.ndarray]:
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    V, F = trimesh.remesh.subdivide(box.vertices, box.faces)
    return trimesh.remesh.subdivide(V, F)


def test_scaled_boxes_are_anchored_and_the_pinned_cage_is_the_box() -> None:
    V, F = _box()
    # the box's corners, in the order of BITS: the vertex at the signs of the diagonal
    ids = np.array([int(np.argmin(np.abs(V - 0.5 * d).sum(axis=1))) for d in DIAGONALS])
    np.testing.assert_allclose(V[ids], 0.5 * DIAGONALS, atol=1e-12)
    rng = np.random.default_rng(3)
    members = [V * rng.uniform(0.5, 2.0, 3) + rng.uniform(-1, 1, 3) for _ in range(4)]
    model = CageModel.from_members(members, F)
    assert model is not None and model.anchored and model.k == 0
    np.testing.assert_array_equal(model.corners, ids)
    target = V * np.array([1.8, 1.3, 4.5]) + np.array([0.2, -0.1, 0.3])
    np.testing.assert_array_equal(support_points(target), ids)
    surf = Surface(target, F)
    P, N = surf.sample(5_000)
    # H_C of the members' shared parameter points with C = the target's corners is the
    # target exactly: the scaling is an affine map of the cage (H_{A C} = A H_C)
    fit = fit_cage(model, surf, P, N, start=members[0], corners=target[ids], iterations=3)
    np.testing.assert_allclose(fit.vertices, target, atol=1e-9)


def test_a_bump_past_a_corner_is_not_anchored() -> None:
    V, F = _box()
    ids = support_points(V)
    bumped = V.copy()
    j = int(np.argmin(np.abs(V - np.array([0.5, 0.5, 0.25])).sum(axis=1)))  # on an edge
    bumped[j] += 0.5  # now farther along (1, 1, 1) than corner (1, 1, 1)
    assert anchored(np.stack([V]), ids) and not anchored(np.stack([V, bumped]), ids)


def test_umetani_corners_are_the_cube_corners_and_anchored(umetani_paths) -> None:  # noqa: ANN001
    ms = [load_mesh(p) for p in umetani_paths]
    # each Umetani car is a quad cube of 32 x 32 quads a face (6 * 32^2 + 2 vertices)
    # wrapped onto the car, and its vertices 0-7 (the cube's corners, x fastest, then
    # up, then forward) are the car's support points along the cube diagonals
    assert all(m.n_vertices == 6 * 32**2 + 2 for m in ms)
    model = CageModel.from_members([m.vertices for m in ms], ms[0].faces)
    assert model is not None and model.anchored
    umetani_order = [int(b[0]) + 2 * int(b[1]) + 4 * int(b[2]) for b in BITS]
    np.testing.assert_array_equal(model.corners, umetani_order)


def test_one_mode_gives_each_vertex_the_line_of_its_mode() -> None:
    # with one mode the members' per-vertex covariance is sigma^2 M_i M_i^T: its
    # principal direction is M_i / |M_i| and the spread along it sigma |M_i|
    rng = np.random.default_rng(4)
    n = 30
    M = rng.normal(size=(1, n, 3))
    model = CageModel(
        np.arange(8), rng.uniform(0.2, 0.8, (n, 3)), M, np.array([0.3]), np.zeros((0, 3))
    )
    lines = VertexLines.from_model(model)
    unit = M[0] / np.linalg.norm(M[0], axis=1, keepdims=True)
    np.testing.assert_allclose(np.abs(np.einsum("ni,ni->n", lines.direction, unit)), 1.0)
    np.testing.assert_allclose(lines.sd, 0.3 * np.linalg.norm(M[0], axis=1), rtol=1e-12)
    np.testing.assert_array_equal(lines.mean, model.mean)


def _box_lines(rng: np.random.Generator, n: int = 40) -> tuple[VertexLines, np.ndarray]:
    """Lines through the centre region of the cage ``[-1, 1]^3`` (``H(q) = 2 q - 1``),
    each mostly along one axis, so each leaves the box ``[-0.5, 0.5]^3`` through the
    middle of a face, and ``s+ > 0``, the exact parameter where it does so."""
    axis = rng.integers(0, 3, n)
    d = np.eye(3)[axis] * rng.choice([-1.0, 1.0], (n, 1)) + rng.uniform(-0.2, 0.2, (n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    mu = 0.5 + rng.uniform(-0.02, 0.02, (n, 3))
    c = 2 * mu - 1  # the world point at s = 0
    # p(s) = c + 2 s d reaches the plane x_a = sign(d_a) / 2 of its dominant axis a
    r = np.arange(n)
    s_plus = (0.5 * np.sign(d[r, axis]) - c[r, axis]) / (2 * d[r, axis])
    return VertexLines(mu, d, np.full(n, 0.05)), s_plus


CUBE = 2.0 * BITS - 1.0  # the cage [-1, 1]^3: H(q) = 2 q - 1, affine


def test_a_vertex_on_its_line_and_on_the_surface_stays_put() -> None:
    rng = np.random.default_rng(5)
    lines, s_plus = _box_lines(rng)
    V, F = _box()
    X = 2 * (lines.mean + s_plus[:, None] * lines.direction) - 1
    np.testing.assert_allclose(np.abs(X).max(axis=1), 0.5, atol=1e-12)  # on the box
    Z, ok = along_lines(lines, CUBE, X, Surface(V, F))
    assert ok.all()
    np.testing.assert_allclose(Z, X, atol=1e-12)


def test_a_vertex_off_its_line_moves_to_where_its_line_crosses_the_surface() -> None:
    rng = np.random.default_rng(6)
    lines, s_plus = _box_lines(rng)
    V, F = _box()
    # start inside the box at 0.8 s+ and off the line: the nearest crossing is at s+
    # (the other one is at a negative s), and the planar face makes it exact
    d = lines.direction
    side = np.cross(d, rng.normal(size=d.shape))
    side *= 0.01 / np.linalg.norm(side, axis=1, keepdims=True)
    X = 2 * (lines.mean + 0.8 * s_plus[:, None] * d) - 1 + side
    Z, ok = along_lines(lines, CUBE, X, Surface(V, F))
    assert ok.all()
    np.testing.assert_allclose(Z, 2 * (lines.mean + s_plus[:, None] * d) - 1, atol=1e-12)


def test_a_line_that_does_not_reach_the_surface_leaves_the_vertex() -> None:
    rng = np.random.default_rng(7)
    lines, s_plus = _box_lines(rng)
    V, F = _box()
    tight = VertexLines(lines.mean, lines.direction, np.full(len(s_plus), 1e-4))
    X = 2 * (lines.mean + 0.5 * s_plus[:, None] * lines.direction) - 1
    Z, ok = along_lines(tight, CUBE, X, Surface(V, F))  # 6 sd = 6e-4 short of the box
    assert not ok.any()
    np.testing.assert_array_equal(Z, X)


def test_crossings_through_a_warped_cage_lie_on_the_line_and_the_surface() -> None:
    # a non-affine cage bends the lines; a sphere is curved: the returned points must
    # still be on their lines (parameter points along the direction) and on the surface
    rng = np.random.default_rng(8)
    C = CUBE + rng.uniform(-0.1, 0.1, (8, 3))
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.6)
    surf = Surface(np.asarray(sphere.vertices), np.asarray(sphere.faces))
    n = 50
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    mu = invert_cage(C, rng.uniform(-0.05, 0.05, (n, 3)))
    lines = VertexLines(mu, d, np.full(n, 0.05))
    X = corner_weights(mu + 0.25 * d) @ C  # inside the sphere, on the line
    # regula falsi converges superlinearly (the fit's default of 2 steps leaves ~1e-6 of
    # the size, which its final projection removes): 20 steps reach rounding
    Z, ok = along_lines(lines, C, X, surf, refine=20)
    assert ok.all()
    assert np.abs(surf.signed_distance(Z)).max() < 1e-9
    q = invert_cage(C, Z) - mu
    off = q - np.einsum("ni,ni->n", q, d)[:, None] * d
    assert np.abs(off).max() < 1e-9
    # the crossing nearest the start: outwards, where the line leaves the sphere
    assert (np.einsum("ni,ni->n", q, d) > 0.25).all()


def test_blended_crossings_are_the_convex_combination_and_stay_on_a_planar_face() -> None:
    # vertices on the box, slid along their face (the prior's tangential error): their
    # lines cross the same face at s+, exactly (planar face, affine cage); the blend
    # keeps `keep` of the start and, both ends on one plane, stays on that plane
    rng = np.random.default_rng(9)
    lines, s_plus = _box_lines(rng)
    V, F = _box()
    P = 2 * (lines.mean + s_plus[:, None] * lines.direction) - 1  # the crossings
    axis = np.argmax(np.abs(P), axis=1)
    slide = rng.uniform(-0.05, 0.05, P.shape)
    slide[np.arange(len(P)), axis] = 0.0  # along the face the crossing is on
    X = P + slide
    Z, ok = along_lines(lines, CUBE, X, Surface(V, F))
    assert ok.all()
    np.testing.assert_allclose(Z, P, atol=1e-12)
    np.testing.assert_allclose(blend_crossings(Z, X, 0.0), P, atol=1e-12)
    np.testing.assert_allclose(blend_crossings(Z, X, 1.0), X, atol=1e-12)
    B = blend_crossings(Z, X, 0.3)
    np.testing.assert_allclose(B, 0.7 * P + 0.3 * X, atol=1e-12)
    np.testing.assert_allclose(np.abs(B).max(axis=1), 0.5, atol=1e-12)  # on the box
    np.testing.assert_allclose(np.linalg.norm(B - P, axis=1), 0.3 * np.linalg.norm(slide, axis=1),
                               atol=1e-12)
