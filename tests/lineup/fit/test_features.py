"""The feature slide (:mod:`lineup.fit.features`, off in the pipeline): known answers.

* on a sphere of radius ``R`` every sample ``p`` satisfies ``n . (p - x) = -R (1 - cos t)``
  and ``|p - x|^2 = 2 R^2 (1 - cos t)`` exactly, so the signed bending is ``-r / (2 R)``
  whatever the weights; on a plane it is 0 (and so is the normal spread);
* on a plane (no feature) the residual and the gradient are 0, so nothing moves;
* across a sharp ridge the bending has a kink at its extremum, ``h = h0 + c |d|`` near
  it: a crease vertex pushed off the ridge comes back to within the probes' spacing
  (where both probes lie on one flank the Gauss-Newton step is exact, where they
  straddle the kink it is ``-eps sign(d)``), while the vertices beyond the feature's
  reach (residual and gradient 0) stay.
"""

from __future__ import annotations

import numpy as np
import trimesh

from lineup.fit import pipeline
from lineup.fit.features import Samples, Target, bending, slide
from lineup.fit.surface import Surface


def _grid(step: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """A square ``[-1, 1]^2`` grid in the xy plane, a column of vertices on ``x = 0``."""
    t = np.arange(-1.0, 1.0 + step / 2, step)
    n = len(t)
    X, Y = np.meshgrid(t, t, indexing="ij")
    V = np.c_[X.ravel(), Y.ravel(), np.zeros(n * n)]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    F = np.concatenate([np.c_[a.ravel(), b.ravel(), c.ravel()],
                        np.c_[a.ravel(), c.ravel(), d.ravel()]])
    return V, F


def test_the_bending_of_a_sphere_and_of_a_plane() -> None:
    R, r = 1.0, 0.2
    s = trimesh.creation.icosphere(subdivisions=6, radius=R)
    S = Samples.of(s.vertices, s.faces, count=200_000)
    h, spread = bending(S, np.asarray(s.vertices[:200]), r)
    # the samples lie on the facets, inside the sphere by up to the sagitta e^2 / (8 R)
    # (edge e ~ 0.019: 4.5e-5), which adds about -r * 3e-5 / E|p - x|^2 (~0.016): -4e-4
    np.testing.assert_allclose(h, -r / (2 * R), atol=1e-3)
    assert 0 < spread.mean() < 0.05  # the normals turn by about r / R over the ball
    V, F = _grid()
    hp, sp = bending(Samples.of(V, F, count=20_000), V, 0.15)
    np.testing.assert_allclose(hp, 0.0, atol=1e-12)
    np.testing.assert_allclose(sp, 0.0, atol=1e-12)


def test_on_a_feature_free_surface_nothing_moves() -> None:
    V, F = _grid()
    rng = np.random.default_rng(0)
    inner = (np.abs(V[:, :2]) < 0.9).all(axis=1)  # moved within the square: on the plane
    Y = V + inner[:, None] * np.c_[rng.uniform(-0.01, 0.01, (len(V), 2)), np.zeros(len(V))]
    target = Target.from_members([V, V], F, rho=0.05)
    np.testing.assert_allclose(target.mean, 0.0, atol=1e-12)
    Z = slide(Y, F, Surface(V, F), target, rho=0.05, samples=Samples.of(V, F))
    np.testing.assert_allclose(Z, Y, rtol=0, atol=1e-12)


def test_a_crease_vertex_pushed_off_the_ridge_comes_back() -> None:
    V, F = _grid()
    V[:, 2] = -0.5 * np.abs(V[:, 0])  # a ridge along y, the planes 53 degrees apart
    rho = 0.05
    radius = rho * np.linalg.norm(np.ptp(V, axis=0))  # 0.14: about 3 grid steps
    eps = 0.3 * radius  # the probes' half spacing and the trust region
    target = Target.from_members([V, V], F, rho=rho)  # the members: the input itself
    ridge = (np.abs(V[:, 0]) < 1e-9) & (np.abs(V[:, 1]) < 0.5)
    Y = V.copy()
    Y[ridge] += 2 * eps * np.array([1.0, 0.0, -0.5]) / np.linalg.norm([1.0, 0.0, -0.5])
    # wavelength 1e-4: lam ~ 1e-12 of the data term, so each vertex takes its own steps
    Z = slide(Y, F, Surface(V, F), target, rho=rho, wavelength=1e-4, iterations=5,
              samples=Samples.of(V, F))
    # across the ridge: the first step is cut to eps, the next ones see both probes on
    # one flank (h linear there: the Gauss-Newton step is exact) until the vertex is
    # within eps of the ridge, where the probes straddle the kink and the step is -eps
    # sign(d): it stays within eps. Along the ridge the feature says nothing (not tested).
    assert np.abs(Z[ridge, 0]).max() <= eps, np.abs(Z[ridge, 0]).max() / radius
    far = np.abs(V[:, 0]) > 1.3 * radius + 1e-9  # no sample of the other plane in reach
    np.testing.assert_allclose(Z[far], V[far], rtol=0, atol=1e-6 * radius)


def test_the_pipeline_leaves_the_slide_off() -> None:
    assert pipeline.FEATURE_SLIDE is False
