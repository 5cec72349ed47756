"""The axles read off the tyres (:mod:`lineup.fit.axles`), against the built-in cars'
specs: the generator stands each tyre on the ground as a circle of the spec's radius
round the spec's axle (``lineup.cars._wheels``), so the stations are known exactly."""

from __future__ import annotations

import numpy as np
import pytest

from lineup import cars
from lineup.fit.axles import AxleStations, axle_stations, matched_wheelbase, tangent_circle
from lineup.fit.frame import FORWARD


def spec_of(name: str) -> cars.CarSpec:
    return cars.PROTOTYPE_SPECS.get(name) or cars.STYLE_SPECS[name][0]


def spec_axles(name: str) -> tuple[float, float]:
    """Front and rear axle of the spec: the front end is at +length / 2."""
    s = spec_of(name)
    return s.length / 2 - s.front_overhang, -s.length / 2 + s.rear_overhang


def test_tangent_circle_is_exact_on_a_circle_standing_on_the_ground() -> None:
    za, r = 0.7, 0.3
    t = np.linspace(-1.1, 1.1, 15)  # the lower arc, +-63 degrees from the bottom
    z, u = za + r * np.sin(t), r - r * np.cos(t)
    got = tangent_circle(z, u)
    np.testing.assert_allclose(got[:2], (za, r), rtol=0, atol=1e-12)
    assert got[2] < 1e-12


@pytest.mark.parametrize("name", cars.PROTOTYPE_NAMES + cars.STYLE_NAMES)
def test_axles_of_the_builtin_cars_are_their_specs(name: str) -> None:
    car = cars.car(name)
    got = axle_stations(car.vertices, car.faces)
    assert got is not None
    front, rear = spec_axles(name)
    # the prototypes' tyre vertices lie on the spec's circle (1 mm: 0.02 % of the
    # diagonal); the style cars' flares displace the tyre's flanks along the normal: the
    # radius reads 5-13 % small and, the flare being asymmetric fore and aft of the axle
    # where the sill meets it, the centre up to 2.5 mm off (the offroad's rear)
    tol = 1e-3 if name in cars.PROTOTYPE_NAMES else 3e-3
    assert abs(got.front - front) < tol and abs(got.rear - rear) < tol
    if name in cars.PROTOTYPE_NAMES:
        np.testing.assert_allclose(got.radius, spec_of(name).wheel_radius, rtol=0.02)
    # the built-in cars stand on y = 0 (lineup.cars: every tyre touches the ground): the
    # ground under each axle is its tyres' lowest point
    assert got.ground[0] is not None and got.ground[1] is not None
    np.testing.assert_allclose(got.ground, 0.0, atol=1e-3)


@pytest.mark.parametrize("name", ["sedan", "gt", "luxury", "offroad"])
def test_a_car_without_its_tyres_is_read_off_its_arch_openings(name: str) -> None:
    car = cars.car(name)
    wheel = np.isin(cars.part_labels(name), [cars.PART_TYRE, cars.PART_RIM])
    got = axle_stations(car.vertices, car.faces[~wheel[car.faces].any(axis=1)])
    assert got is not None
    front, rear = spec_axles(name)
    # the hole is the tyre's disc round the axle, cut along the mesh's rings, which are
    # not spaced alike fore and aft of it: its centre is off by up to a ring spacing's
    # share (12 mm measured; 2 cm is 0.4 % of the diagonal)
    assert abs(got.front - front) < 0.02 and abs(got.rear - rear) < 0.02
    assert got.ground == (None, None)  # an opening is no tyre: nothing stands there


def test_a_box_a_sphere_and_a_cloud_of_triangles_show_no_axles() -> None:
    import trimesh

    for m in (trimesh.creation.box((1.8, 1.4, 4.5)), trimesh.creation.icosphere(4, 2.0)):
        assert axle_stations(np.asarray(m.vertices), np.asarray(m.faces)) is None
    # loose triangles: every one a boundary loop of three vertices, none an opening
    V = np.random.default_rng(0).normal(size=(3000, 3)) * [0.9, 0.7, 2.3]
    assert axle_stations(V, np.arange(3000).reshape(-1, 3)) is None


def test_the_wheelbase_is_matched_and_the_ends_stay() -> None:
    compact = cars.car("compact")
    X, F = compact.vertices, compact.faces
    front, rear = spec_axles("compact")
    target = AxleStations(front + 0.05, rear - 0.12, (0.3, 0.3))
    Y, info = matched_wheelbase(X, F, target)
    assert info is not None
    np.testing.assert_allclose(info["moved"], [0.05, -0.12], atol=1e-3)
    z, w = X[:, FORWARD], Y[:, FORWARD]
    np.testing.assert_allclose([w.min(), w.max()], [z.min(), z.max()], rtol=0, atol=1e-12)  # knots
    # monotone: no vertex passes another along the length; nothing else moves
    assert (np.diff(w[np.argsort(z, kind="stable")]) >= -1e-12).all()
    np.testing.assert_array_equal(np.delete(Y, FORWARD, axis=1), np.delete(X, FORWARD, axis=1))
    got = axle_stations(Y, F)
    assert got is not None
    # the tyre is stretched along the length by the warp's local slope (an ellipse), so
    # its fitted centre lands within millimetres of the target, not exactly on it
    assert abs(got.front - target.front) < 5e-3 and abs(got.rear - target.rear) < 5e-3


def test_an_axle_far_from_the_priors_is_not_taken() -> None:
    compact = cars.car("compact")
    front, rear = spec_axles("compact")
    far = AxleStations(front, rear + 0.3, (0.3, 0.3))  # 0.3 m: 7.6 % of the length
    Y, info = matched_wheelbase(compact.vertices, compact.faces, far)
    assert info is None and Y is compact.vertices
    assert matched_wheelbase(compact.vertices, compact.faces, None) == (compact.vertices, None)


@pytest.mark.parametrize("name", ["gt", "luxury"])
def test_a_stretched_remeshed_car_is_read_through_its_lowest_faces(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from lineup.fit import axles, synthetic

    car = cars.car(name)
    # 15 % longer with the stretch mid-car (10 % across each tyre: an ellipse), then
    # re-meshed: the decimation leaves a vertex here and there on each tread
    case = synthetic.remesh(car, "longer:0.15,subdivide,decimate:0.3")
    lo, hi = float(car.vertices[:, FORWARD].min()), float(car.vertices[:, FORWARD].max())

    def warped(z: float) -> float:  # synthetic.longer's map of the length coordinate
        t = (z - lo) / (hi - lo)
        return lo + (hi - lo) * (t + 0.3 * (t / 2 - np.sin(2 * np.pi * t) / (4 * np.pi)))

    front, rear = spec_axles(name)
    got = axle_stations(case.vertices, case.faces)
    assert got is not None
    # the stretch varies across each tyre (dz'/dz about 1.17 -> 1.04 over the gt's front
    # one), so its lower arc is lopsided and the circle fitted to it is centred a few mm
    # from the image of the axle (3.1 mm measured on the gt's front: 0.07 % of the
    # diagonal)
    assert abs(got.front - warped(front)) < 5e-3 and abs(got.rear - warped(rear)) < 5e-3
    monkeypatch.setattr(axles, "LOW_SAMPLES", 0)  # the vertices alone show no arc
    assert axle_stations(case.vertices, case.faces) is None


def test_a_cad_like_export_is_read_through_its_coarse_facets(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from lineup.fit import axles, synthetic

    # the luxury as bench/fit.py's CAD-like export: cut into panels with gaps (through
    # the tyres too), decimated to ~30k faces, interior parts inside (set aside here as
    # the fit's outer skin would). Its two rear arcs, read through the samples, are 2.2
    # and 2.4 % of the radius off a circle: within ARC_RMS_SAMPLED, not ARC_RMS
    case = synthetic.remesh(cars.car("luxury"), "subdivide,subdivide,gaps,decimate:0.15,"
                            "interior,shuffle")
    skin = case.faces[~case.interior]
    front, rear = spec_axles("luxury")
    got = axle_stations(case.vertices, skin)
    assert got is not None
    # the facets' chords and the gaps: within 5 mm of the spec (0.1 % of the diagonal)
    assert abs(got.front - front) < 5e-3 and abs(got.rear - rear) < 5e-3
    assert got.ground[0] is not None and got.ground[1] is not None
    monkeypatch.setattr(axles, "ARC_RMS_SAMPLED", axles.ARC_RMS)
    assert axle_stations(case.vertices, skin) is None
