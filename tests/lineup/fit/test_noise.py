"""The input's noise along its normals (:mod:`lineup.fit.noise`), against noise of a
known standard deviation put on a plane and on re-meshed cars."""

from __future__ import annotations

import numpy as np
import pytest

from lineup import cars
from lineup.fit import synthetic
from lineup.fit.noise import NOISE_WARN, noise_level


def grid(n: int = 120) -> tuple[np.ndarray, np.ndarray]:
    """A unit square of ``n x n`` vertices, every vertex of valence 6 inside."""
    x, y = np.meshgrid(np.linspace(0.0, 1.0, n), np.linspace(0.0, 1.0, n))
    V = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1)
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    return V, np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])


def test_a_plane_with_gaussian_noise_along_its_normal() -> None:
    V, F = grid()
    assert noise_level(V, F) == 0.0  # a plane has no curvature to leave behind
    sigma = 1e-3  # of the diagonal: 0.17 of the vertex spacing
    W = V.copy()
    W[:, 2] = np.random.default_rng(1).normal(0.0, sigma * np.sqrt(2.0), len(W))
    # the second difference's variance is sigma^2 times its rows' squared norms, exactly;
    # what is left is the median absolute deviation's own scatter on 14 400 vertices
    # (~1 %) and the tilt the noise gives the normals (a few %)
    assert noise_level(W, F) == pytest.approx(sigma, rel=0.05)


@pytest.mark.parametrize("sigma", [0.001, 0.002])
def test_noise_put_on_a_remeshed_car_is_read_back(sigma: float) -> None:
    case = synthetic.remesh(cars.car("sedan"), f"subdivide,decimate:0.3,noise:{sigma}")
    # the car's own sampling adds in quadrature (the clean re-mesh reads 1.3e-4)
    plain = synthetic.remesh(cars.car("sedan"), "subdivide,decimate:0.3")
    clean = noise_level(plain.vertices, plain.faces)
    got = noise_level(case.vertices, case.faces)
    assert np.sqrt(max(got**2 - clean**2, 0.0)) == pytest.approx(sigma, rel=0.15)


@pytest.mark.parametrize("name", ["sedan", "gt", "offroad", "luxury"])
def test_clean_cars_are_below_the_warning(name: str) -> None:
    car = cars.car(name)  # creases, grille and lamp pockets included
    assert noise_level(car.vertices, car.faces) < 0.5 * NOISE_WARN


def test_too_little_to_measure() -> None:
    V, F = grid(3)
    assert noise_level(V, F[:2]) == 0.0
