"""The cage prior (:mod:`lineup.fit.cage`): the trilinear map and its known answers.

Identities: the weights of the unit cube's corners reproduce the parameter point
(``H`` of the unit cube is the identity) and sum to 1; the analytic Jacobian is the
derivative of the map; Newton inverts a non-folded cage. And the model's own answer: a
family whose members are *affine* images of one car has no modes (an affine map of
the corners is the same affine map of the trilinear image, ``H_{A C} = A H_C`` because
the weights sum to 1, so every member has the same parameter points), and its fit onto
another affine image of that car is that image.
"""

from __future__ import annotations

import numpy as np

from lineup import cars
from lineup.fit.cage import BITS, CageModel, cage_jacobian, corner_weights, fit_cage, invert_cage
from lineup.fit.surface import Surface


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
