"""Frame detection: units, axes and the similarity, on known transforms of known cars."""

from __future__ import annotations

import numpy as np
import pytest

from lineup import cars
from lineup.errors import LineupInputError
from lineup.fit import frame
from lineup.fit.surface import sample_surface
from lineup.fit.synthetic import ZUP_ROTATION


@pytest.mark.parametrize("unit", ["m", "dm", "cm", "mm", "inch"])
@pytest.mark.parametrize("length_m", [2.95, 4.6, 7.2])
def test_unit_from_any_car_length(unit: str, length_m: float) -> None:
    # boundaries at 4.6 / sqrt(2.54) = 2.886 m and 4.6 * sqrt(2.54) = 7.33 m (cm / inch,
    # the closest pair of units): every car between them is read back in its own unit
    assert frame.detect_unit(length_m / frame.UNITS[unit], 4.6) == unit


def test_unit_boundary_between_cm_and_inch() -> None:
    edge = 4.6 / np.sqrt(2.54)  # metres, read in cm
    assert frame.detect_unit(100 * edge * 1.001, 4.6) == "cm"
    assert frame.detect_unit(100 * edge * 0.999, 4.6) == "inch"


def test_similarity_round_trip_and_composition() -> None:
    rng = np.random.default_rng(0)
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R *= np.sign(np.linalg.det(R))
    sim = frame.Similarity(R, 0.001, np.array([1.0, 2.0, 3.0]))
    P = rng.normal(size=(50, 3))
    np.testing.assert_allclose(sim.invert(sim.apply(P)), P, atol=1e-12)
    # distances scale by exactly s: a similarity
    d0 = np.linalg.norm(P[1:] - P[:-1], axis=1)
    Q = sim.apply(P)
    np.testing.assert_allclose(np.linalg.norm(Q[1:] - Q[:-1], axis=1), 0.001 * d0, rtol=1e-12)


def test_rotation_from_is_proper_and_maps_axes() -> None:
    up, fw = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    R = frame.rotation_from(up, fw)
    np.testing.assert_allclose(R @ up, [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(R @ fw, [0, 0, 1], atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # the inverse of the test data's Z-up rotation
    np.testing.assert_allclose(R, ZUP_ROTATION.T, atol=1e-15)


def _zup_samples(name: str = "suv", count: int = 4000) -> np.ndarray:
    c = cars.car(name)
    P, _, _ = sample_surface(c.vertices, c.faces, count)
    return 1000.0 * P @ ZUP_ROTATION.T


def test_candidates_contain_the_true_rotation_of_a_zup_car() -> None:
    # the SUV's height and width differ by < 5 %, so only mirror symmetry tells them apart
    rots, info = frame.candidate_rotations(_zup_samples("suv"))
    assert info["axis_aligned"] is True
    assert len(rots) == 4
    assert any(np.allclose(R, ZUP_ROTATION.T, atol=1e-12) for R in rots)
    asym = info["mirror_asymmetry"]
    # symmetric: only the sampling gap between reflected and original samples remains
    assert min(asym) < 0.5 * max(asym)
    for R in rots:
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_overrides_pin_the_rotation() -> None:
    rots, _ = frame.candidate_rotations(_zup_samples(), up_axis="z", forward_axis="x")
    assert len(rots) == 1
    np.testing.assert_allclose(rots[0], ZUP_ROTATION.T, atol=1e-15)
    rots, _ = frame.candidate_rotations(_zup_samples(), up_axis="z")
    assert len(rots) == 2 and any(np.allclose(R, ZUP_ROTATION.T) for R in rots)
    with pytest.raises(LineupInputError) as exc:
        frame.candidate_rotations(_zup_samples(), up_axis="z", forward_axis="-z")
    assert exc.value.code == "invalid-axis"
    with pytest.raises(LineupInputError):
        frame.parse_axis("w")


def test_principal_axes_of_a_tilted_car_are_not_snapped() -> None:
    P = _zup_samples()
    a = np.radians(25.0)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    axes, snapped = frame.principal_axes(P @ Rz.T)
    assert not snapped
    # the length axis (input x) turned by 25 degrees about z
    assert abs(axes[:, 0] @ (Rz @ [1.0, 0.0, 0.0])) > 0.99


def _turned(deg_xyz: tuple[float, float, float]) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", deg_xyz, degrees=True).as_matrix()


def test_the_mirror_plane_of_a_tilted_car_is_found_to_a_fraction_of_a_degree() -> None:
    # the built-in car is mirror symmetric across x = 0 by construction; turned by R, its
    # plane's normal is R's first column. Its principal axes are 2-6 degrees off its own
    # axes (front and rear differ), which is what the mirror plane does not suffer from
    from scipy.spatial import cKDTree

    R = _turned((4.0, 8.0, 2.4))
    # the fit's sample count (FitParams.samples): the pairing noise falls with it
    P = _zup_samples(count=10_000) @ ZUP_ROTATION @ R.T  # the car's own frame, turned
    start = R @ [1.0, 0.1, 0.1]  # a few degrees off, as a principal axis would be
    n = frame.symmetry_normal(P, start / np.linalg.norm(start), cKDTree(P))
    # the samples' pairing leaves noise: on the bench's cars 0.002-0.35 degrees
    assert np.degrees(np.arccos(min(1.0, abs(n @ R[:, 0])))) < 0.5


def test_a_slightly_tilted_car_is_not_snapped_a_level_one_is() -> None:
    P = _zup_samples(count=10_000)
    _, info = frame.candidate_rotations(P)
    assert info["axis_aligned"] is True  # its mirror plane is the snapped lateral plane
    # 4 degrees of tilt, within SNAP_DEGREES of every axis: snapping alone would keep it
    R = _turned((2.0, 4.0, 1.2))
    axes, snapped = frame.principal_axes(P @ R.T)
    assert snapped
    rots, info = frame.candidate_rotations(P @ R.T)
    assert info["axis_aligned"] is False
    # the true rotation's lateral row (the mirror normal) is among the candidates' to
    # within the plane's noise; the pitch is the prior fit's (pipeline.level_pitch)
    true = ZUP_ROTATION.T @ R.T
    assert max(abs(Q[0] @ true[0]) for Q in rots) > np.cos(np.radians(0.5))


def test_placement_puts_the_floor_and_centre_on_the_template() -> None:
    tb = np.array([[-1.0, 0.1, -2.0], [1.0, 1.5, 2.0]])
    P = np.array([[5.0, 7.0, 9.0], [6.0, 8.0, 13.0]])
    t = frame.placement(P, tb)
    Q = P + t
    assert Q[:, 1].min() == pytest.approx(0.1)
    assert Q[:, [0, 2]].mean(axis=0) == pytest.approx([0.0, 0.0])
