"""The spatial extension of what the input does not support: known answers.

The spline of :mod:`lineup.fit.extend` reproduces affine displacements exactly (its
degree-1 polynomial, the side conditions), so a template part with nothing to land on
whose surroundings moved by one affine map must move by that map too -- a detached
part (a wheel that is its own component: no mesh Laplacian reaches it) as well as a
patch over a hole of one connected surface.
"""

from __future__ import annotations

import numpy as np
import trimesh

from lineup import cars
from lineup.fit import extend as extend_module
from lineup.fit import fit_mesh, synthetic
from lineup.fit.extend import UNSUPPORTED, at_prior, extend, rings, unsupported
from lineup.fit.project import bad_faces
from lineup.fit.surface import Surface

#: a moderate affine map (shear included, det > 0): no triangle turns or collapses
A = np.array([[1.20, 0.10, 0.00], [0.05, 0.90, 0.10], [0.00, -0.10, 1.10]])
B = np.array([0.3, -0.2, 0.5])


def _affine(X: np.ndarray) -> np.ndarray:
    return X @ A.T + B


def _body_and_wheel() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A sphere (the body, radius 1) and a small detached sphere beside it (the wheel,
    radius 0.25, its centre 1.35 from the body's): vertices, faces, the wheel's mask."""
    body = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    wheel = trimesh.creation.icosphere(subdivisions=2, radius=0.25)
    V = np.concatenate([body.vertices, wheel.vertices + [1.35, 0.0, 0.0]])
    F = np.concatenate([body.faces, wheel.faces + len(body.vertices)])
    return V, F, np.arange(len(V)) >= len(body.vertices)


def test_a_detached_part_follows_the_affine_map_of_its_surroundings() -> None:
    prior, F, wheel = _body_and_wheel()
    assert not (rings(F, len(prior))[np.flatnonzero(wheel)][:, ~wheel]).nnz  # detached
    # the input: the body moved by the affine map, no wheel; the fit met the body and
    # left the wheel where the prior put it
    body_faces = F[~wheel[F].any(axis=1)]
    surface = Surface(_affine(prior), body_faces)
    Y = prior.copy()
    Y[~wheel] = _affine(prior[~wheel])
    placed = unsupported(Y, F, surface)
    np.testing.assert_array_equal(placed, wheel)  # rings do not cross components
    Z = extend(Y, prior, F, placed)
    np.testing.assert_allclose(Z[wheel], _affine(prior[wheel]), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(Z[~wheel], Y[~wheel])  # the supported stay put
    assert not bad_faces(Z, prior, F).any()


def test_a_subset_of_the_sources_keeps_the_answer_exact(monkeypatch) -> None:  # noqa: ANN001
    # any subset of an affine displacement is affine: the cap on the sources (the dense
    # solve's size) leaves the known answer
    monkeypatch.setattr(extend_module, "MAX_SOURCES", 20)
    prior, F, wheel = _body_and_wheel()
    Y = prior.copy()
    Y[~wheel] = _affine(prior[~wheel])
    Z = extend(Y, prior, F, wheel)
    np.testing.assert_allclose(Z[wheel], _affine(prior[wheel]), rtol=0, atol=1e-9)


def test_a_patch_over_a_hole_follows_the_affine_map_too() -> None:
    prior, F, wheel = _body_and_wheel()
    prior, F = prior[~wheel], F[~wheel[F].any(axis=1)]
    # a cap of the sphere is missing from the input; the fit left it bulging out by a
    # fifth of the radius (more than UNSUPPORTED of the diagonal off the input)
    cap = prior[:, 0] > 0.8
    surface = Surface(_affine(prior), F[~cap[F].any(axis=1)])
    Y = _affine(prior)
    Y[cap] = _affine(1.2 * prior[cap])
    placed = unsupported(Y, F, surface)
    # the cap and the ring at the hole's edge (whose closest point is its rim)
    assert placed[cap].all() and (placed & ~cap).any()
    assert not placed[prior[:, 0] < 0.5].any()
    Z = extend(Y, prior, F, placed)
    np.testing.assert_allclose(Z[placed], _affine(prior[placed]), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(Z[~placed], Y[~placed])


def test_nothing_moves_where_everything_is_supported() -> None:
    prior, F, _ = _body_and_wheel()
    Y = _affine(prior)
    placed = unsupported(Y, F, Surface(Y, F))
    assert not placed.any()
    assert extend(Y, prior, F, placed) is Y  # the same array: bit for bit
    # a vertex just inside the threshold is supported, just outside it is not
    Y2 = Y.copy()
    d = Surface(Y, F).diagonal
    Y2[0] *= 1 + 0.5 * UNSUPPORTED * d / np.linalg.norm(Y2[0])
    assert not unsupported(Y2, F, Surface(Y, F)).any()
    Y2[0] = Y[0] * (1 + 2 * UNSUPPORTED * d / np.linalg.norm(Y[0]))
    assert unsupported(Y2, F, Surface(Y, F))[0]
    # the user's landmarks are the user's word: never placed by the extension
    assert not unsupported(Y2, F, Surface(Y, F), keep=np.arange(len(Y)))[0]


def test_a_car_without_wheels_has_its_wheels_placed_by_the_extension() -> None:
    fam = cars.prototype_family()
    gt = cars.car("gt")
    wheel = np.isin(cars.part_labels("gt"), (cars.PART_TYRE, cars.PART_RIM))
    whole = synthetic.remesh(gt, "", name="gt without wheels")
    bare = synthetic.without_faces(whole, wheel[gt.faces].any(axis=1))
    case = synthetic.remesh(bare, "shuffle,zup_mm")
    r = fit_mesh(case.mesh, fam["sedan"], list(fam.values()), {"check_quality": False})
    extended = r.report.extended_vertices
    # most of the template's 300 wheel vertices and a ring of body around each arch:
    # the (derived) count is at least the wheel vertices more than 1 % off the input
    assert 0.8 * wheel.sum() < extended < 3 * wheel.sum()
    assert r.report.flipped_faces == 0 and r.report.degenerate_faces == 0
    truth = r.similarity.apply(case.truth)
    diag = np.linalg.norm(np.ptp(truth, axis=0))
    e = np.linalg.norm(r.mesh.vertices - truth, axis=1) / diag
    # the wheels follow the body: their error within 2.5 times the body's (it was five
    # times without the extension, docs/fit.md; 1.9 before the wheelbase was matched to
    # the arch openings, which made both better -- body 0.24 -> 0.18 %, wheels 0.46 ->
    # 0.37 % -- the body more: an opening's centre is read to a ring spacing's share,
    # and the extension carries that into the wheels)
    assert e[wheel].mean() < 2.5 * e[~wheel].mean()
    assert r.report.landmarks["axles"] is not None  # read off the openings


def test_at_prior_puts_the_unsupported_vertices_where_the_prior_has_them() -> None:
    # a fitted grid lifted by 0.1 everywhere, its middle unsupported: the middle goes to
    # the prior's (flat) places and, no face going bad (the rim's faces tilt by 45
    # degrees at most, under the guard's 75), stays there
    n = 11
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    V = np.column_stack([i.ravel() / (n - 1), j.ravel() / (n - 1), np.zeros(n * n)])
    k = (i[:-1, :-1] * n + j[:-1, :-1]).ravel()
    F = np.concatenate([np.column_stack([k, k + n, k + 1]),
                        np.column_stack([k + 1, k + n, k + n + 1])])
    Y = V + [0.0, 0.0, 0.1]
    placed = np.linalg.norm(V[:, :2] - 0.5, axis=1) < 0.25
    Z = at_prior(Y, V, F, placed)
    np.testing.assert_array_equal(Z[placed], V[placed])
    np.testing.assert_array_equal(Z[~placed], Y[~placed])
    assert not bad_faces(Z, V, F).any()
    assert at_prior(Y, V, F, np.zeros(len(V), dtype=bool)) is Y  # nothing to place
