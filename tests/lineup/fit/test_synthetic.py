"""Known answers of the deformations that put a car outside the family
(:mod:`lineup.fit.synthetic`, issue 19's bench cases): each is one smooth map applied
to the vertices and to the truth alike, with the size change it is named for."""

from __future__ import annotations

import numpy as np
import pytest

from lineup import cars
from lineup.fit import synthetic


@pytest.fixture(scope="module")
def sedan() -> synthetic.Case:
    return synthetic.remesh(cars.car("sedan"), "")


def _ext(P: np.ndarray) -> np.ndarray:
    return np.ptp(P, axis=0)


def test_longer_adds_its_amount_to_the_length_and_keeps_the_ends(sedan: synthetic.Case
                                                                  ) -> None:
    """``dz'/dz = 1 + 2a sin^2(pi t)`` integrates to ``1 + a`` over the length; at the
    bumpers the slope is 1 (their shape is kept), mid-car ``1 + 2a``; z stays monotone."""
    c = synthetic.longer(sedan, 0.15)
    assert np.array_equal(c.vertices, c.truth)  # one map for both
    assert _ext(c.truth)[2] == pytest.approx(1.15 * _ext(sedan.truth)[2], rel=1e-12)
    assert np.array_equal(c.truth[:, :2], sedan.truth[:, :2])
    z0, z1 = sedan.truth[:, 2], c.truth[:, 2]
    order = np.argsort(z0)
    assert np.all(np.diff(z1[order]) >= 0)


def test_stretch_scales_every_length_along_z_by_its_amount(sedan: synthetic.Case) -> None:
    """An affine map: every z-distance from the rear end grows by ``1 + a``, x and y
    are kept, vertices and truth alike."""
    c = synthetic.stretch(sedan, 0.15)
    assert np.array_equal(c.vertices, c.truth)
    assert np.array_equal(c.truth[:, :2], sedan.truth[:, :2])
    z0 = sedan.truth[:, 2] - sedan.truth[:, 2].min()
    assert c.truth[:, 2] - c.truth[:, 2].min() == pytest.approx(1.15 * z0, abs=1e-12)


def test_longers_local_slope_is_one_at_the_bumpers_and_doubled_amount_mid_car() -> None:
    z = np.array([0.0, 1e-4, 0.5 - 1e-4, 0.5, 1 - 1e-4, 1.0]) * 4.0
    P = np.c_[np.zeros((6, 2)), z]
    q = synthetic.longer(synthetic.Case("p", P, np.zeros((0, 3), int), P), 0.15).truth[:, 2]
    slope = np.diff(q)[[0, 2, 4]] / np.diff(z)[[0, 2, 4]]
    assert slope == pytest.approx([1.0, 1.3, 1.0], abs=1e-6)
    assert q[-1] == pytest.approx(4.0 * 1.15, rel=1e-12)


def test_lower_takes_its_amount_of_the_height_off_the_roof_only(sedan: synthetic.Case
                                                                 ) -> None:
    c = synthetic.lower(sedan, 0.10)
    H = _ext(sedan.truth)[1]
    y0, y1 = sedan.truth[:, 1], c.truth[:, 1]
    assert y1.max() == pytest.approx(y0.max() - 0.10 * H, rel=1e-12)
    below = y0 <= y0.min() + 0.5 * H
    assert np.array_equal(y1[below], y0[below])  # the lower body is kept
    order = np.argsort(y0)
    assert np.all(np.diff(y1[order]) >= 0)


@pytest.mark.parametrize("end", [1.0, -1.0])
def test_the_taper_narrows_one_end_by_its_amount(sedan: synthetic.Case, end: float) -> None:
    c = synthetic.taper(sedan, 0.2, end)
    z = sedan.truth[:, 2]
    t = (z - z.min()) / np.ptp(z)
    t = t if end > 0 else 1 - t
    x0, x1 = sedan.truth[:, 0], c.truth[:, 0]
    xc = 0.5 * (x0.min() + x0.max())
    kept = t <= 2 / 3
    assert np.array_equal(x1[kept], x0[kept])
    tip = np.argmax(t)
    assert x1[tip] - xc == pytest.approx(0.8 * (x0[tip] - xc), abs=1e-12)


def test_without_faces_drops_a_part_and_keeps_the_truth_whole() -> None:
    member = cars.car("gt")
    wheel = np.isin(cars.part_labels("gt"), (cars.PART_TYRE, cars.PART_RIM))
    drop = wheel[member.faces].any(axis=1)
    c = synthetic.without_faces(synthetic.remesh(member, ""), drop)
    assert len(c.faces) == int((~drop).sum())
    assert len(c.truth) == member.n_vertices and len(c.shell_faces) == member.n_faces
    assert len(c.vertices) == len(np.unique(member.faces[~drop]))
    again = synthetic.remesh(c, "subdivide,shuffle")  # a case goes on through a recipe
    assert len(again.truth) == member.n_vertices
