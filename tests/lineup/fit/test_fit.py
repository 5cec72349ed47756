"""End-to-end fits with known answers: re-meshed family members onto a template.

A member re-meshed (subdivided, decimated, shuffled, turned Z-up, scaled to mm, split,
holed, noisy: :mod:`lineup.fit.synthetic`) has a known correspondence: its own
vertices. Bounds are in units of the template's mean edge length ``h`` (as a fraction
of the diagonal): an error below ``h`` means the average vertex lands less than one
vertex spacing from the vertex with its meaning, and a Chamfer distance below ``h/10``
means the surface is reproduced well inside one triangle.
"""

from __future__ import annotations

import numpy as np
import pytest

from lineup import cars
from lineup.errors import FitQualityError, MeshError
from lineup.fit import fit_mesh, synthetic
from lineup.fit.axles import axle_stations
from lineup.fit.rings import RingPlanes
from lineup.fit.synthetic import ZUP_ROTATION
from lineup.fit.tyres import GAP, tyre_ring_gaps
from lineup.mesh import Mesh
from lineup.meshio import load_mesh
from tests.conftest import shared_mesh


def mean_edge(mesh: Mesh) -> float:
    """Mean edge length of ``mesh`` as a fraction of its diagonal."""
    F = mesh.faces
    e = mesh.vertices[F[:, [1, 2, 0]]] - mesh.vertices[F]
    return float(np.linalg.norm(e, axis=2).mean() / mesh.diagonal)


def correspondence(result, case) -> np.ndarray:  # noqa: ANN001
    truth = result.similarity.apply(case.truth)
    diag = np.linalg.norm(np.ptp(truth, axis=0))
    return np.linalg.norm(result.mesh.vertices - truth, axis=1) / diag


def test_self_fit_recovers_the_similarity_and_the_vertices() -> None:
    fam = cars.prototype_family()
    member = fam["sedan"]
    case = synthetic.remesh(member, "shuffle,zup_mm")
    r = fit_mesh(case.mesh, member, list(fam.values()))
    rep = r.report
    assert rep.unit == "mm" and rep.up_axis == "z" and rep.forward_axis == "x"
    np.testing.assert_allclose(r.similarity.rotation, ZUP_ROTATION.T, atol=1e-12)
    assert r.similarity.scale == 0.001
    # the floor/centre placement of a member onto itself is the inverse transform
    np.testing.assert_allclose(r.similarity.apply(case.truth), member.vertices, atol=1e-9)
    np.testing.assert_array_equal(r.mesh.faces, member.faces)
    h = mean_edge(member)
    err = correspondence(r, case)
    # the prior is regularised towards the family mean and ICP cannot see tangential
    # offsets, so even a self-fit is not exact (docs/fit.md): below one spacing
    assert err.mean() < h
    assert rep.chamfer < 0.1 * h
    assert rep.flipped_faces == 0 and rep.degenerate_faces == 0 and rep.passed
    assert r.mesh.metadata["fitted_from"] == case.mesh.geometry_hash


def test_builtin_style_car_remeshed_onto_the_sedan() -> None:
    fam = cars.prototype_family()
    case = synthetic.remesh(cars.car("gt"), "subdivide,decimate:0.3,shuffle,zup_mm")
    progress: list[float] = []
    r = fit_mesh(
        case.mesh,
        fam["sedan"],
        [m for n, m in fam.items() if n != "sport"],
        progress=lambda f, s: progress.append(f),
    )
    h = mean_edge(fam["sedan"])
    err = correspondence(r, case)
    assert err.mean() < h
    assert r.report.chamfer < 0.1 * h
    assert r.report.flipped_faces == 0 and r.report.degenerate_faces == 0
    # the built-in family's rings: every vertex whose surface runs along the length
    # (lineup.fit.rings.FACING, on the prior) is moved, less the few a 2 % move refused
    from lineup.fit.rings import FACING
    from lineup.mesh import vertex_normals

    along = np.count_nonzero(np.abs(vertex_normals(r.prior, fam["sedan"].faces)[1:-1, 2])
                             <= FACING) / fam["sedan"].n_vertices
    assert 0.9 * along < r.report.prior["ring_planes"] <= along
    assert progress == sorted(progress) and progress[-1] == 1.0


def test_a_style_car_whose_wheelbase_is_not_its_nearest_members() -> None:
    # the luxury is the sedan 0.3 m longer with a longer front overhang: the prior is
    # centred at the compact (nearest by shape), whose rear overhang is 15 % of its
    # length against the luxury's 20 %; the fit's rings kept the compact's stations
    # (0.61 % mean) until the wheelbase was matched to the tyres (lineup.fit.axles)
    fam = cars.prototype_family()
    case = synthetic.remesh(cars.car("luxury"), "subdivide,decimate:0.3,shuffle,zup_mm")
    r = fit_mesh(case.mesh, fam["sedan"], list(fam.values()))
    axles = r.report.landmarks["axles"]
    spec = cars.STYLE_SPECS["luxury"][0]
    wheelbase = spec.length - spec.front_overhang - spec.rear_overhang  # 2.95 m
    assert axles["input"]["front"] - axles["input"]["rear"] == pytest.approx(wheelbase, abs=5e-3)
    assert axles["moved"][1] < -0.03  # the rear axle went back: the compact's is too far in
    # the target, which the fit missed before
    assert correspondence(r, case).mean() < 0.005
    assert r.report.flipped_faces == 0 and r.report.degenerate_faces == 0


def test_a_car_pitched_about_its_lateral_axis_alone_is_levelled_by_its_ground() -> None:
    # 4 degrees nose up, nothing else: the mirror plane stays level and the frame is
    # snapped, which kept the pitch (0.81 % of the diagonal at 3 degrees before); the
    # tyres' contact patches show it, and the frame is turned back by it
    fam = cars.prototype_family()
    level = synthetic.remesh(cars.car("gt"), "subdivide,decimate:0.3,shuffle")
    a = np.radians(4.0)
    R = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
    pitched = synthetic.similarity(level, R, 1.0, np.zeros(3))
    r = fit_mesh(pitched.mesh, fam["sedan"], list(fam.values()))
    assert r.report.landmarks["axis_aligned"] is True
    # the turn undoes the tilt, to the ground's +-1 degree (the members' spread) and the
    # short prior fit's settling of it
    assert abs(r.report.landmarks["pitch_degrees"]) == pytest.approx(4.0, abs=1.0)
    true = R.T  # the input's rows back into the template frame
    cos = np.einsum("ij,ij->i", r.similarity.rotation, true)
    assert (cos > np.cos(np.radians(1.0))).all()
    ref = fit_mesh(level.mesh, fam["sedan"], list(fam.values()))
    assert "pitch_degrees" not in ref.report.landmarks  # level: the ground is the family's
    # levelled, it is fitted as the level car is, to a tenth of the level fit's error
    assert correspondence(r, pitched).mean() < 1.1 * correspondence(ref, level).mean()


def test_a_tilted_car_is_fitted_the_right_way_round() -> None:
    # 8 degrees off level in all three angles: within the snapping angle of every axis,
    # where the snapped frame kept the tilt and the sign scores chose the car backwards
    # (59 % of the diagonal off on an Umetani car); now the mirror plane sets the lateral
    # axis and a pitch search the rest
    from scipy.spatial.transform import Rotation

    fam = cars.prototype_family()
    case = synthetic.remesh(cars.car("gt"), "subdivide,decimate:0.3,shuffle,zup_mm")
    R = Rotation.from_euler("xyz", [4.0, 8.0, 2.4], degrees=True).as_matrix()
    case = synthetic.similarity(case, R, 1.0, np.zeros(3))
    r = fit_mesh(case.mesh, fam["sedan"], list(fam.values()))
    assert r.report.landmarks["axis_aligned"] is False
    assert abs(r.report.landmarks["pitch_degrees"]) <= 8.0
    # the similarity's up and forward are the truth's to within the pitch search's ~2
    # degrees (the prior fit's own optimum scatters by 1-2 degrees on level cars)
    true = ZUP_ROTATION.T @ R.T
    cos = np.einsum("ij,ij->i", r.similarity.rotation, true)
    assert (cos > np.cos(np.radians(3.0))).all()
    h = mean_edge(fam["sedan"])
    assert correspondence(r, case).mean() < h


@pytest.mark.slow
def test_an_umetani_car_of_the_set_is_replayed_too(umetani_paths) -> None:  # noqa: ANN001
    # with the input's own car in the prior the prior is centred at that member (no
    # cage, no line step); the family's construction is replayed all the same, from the
    # input's own support points
    ms = [load_mesh(p) for p in umetani_paths]
    case = synthetic.remesh(ms[4], "subdivide,decimate:0.3,shuffle,zup_mm")
    r = fit_mesh(case.mesh, ms[5], ms)
    assert r.report.prior["centre"].startswith("member") and r.report.prior["cage"] is False
    assert r.report.prior["replayed"] > 0.99
    assert r.report.prior["ring_planes"] is None  # no cross-section rings: not the stage's
    assert correspondence(r, case).mean() < 0.1 * mean_edge(ms[5])
    assert r.report.flipped_faces == 0 and r.report.degenerate_faces == 0


@pytest.mark.slow
def test_umetani_car_onto_another_cars_connectivity(umetani_paths) -> None:  # noqa: ANN001
    ms = [load_mesh(p) for p in umetani_paths]
    case = synthetic.remesh(ms[0], "subdivide,decimate:0.3,shuffle,zup_mm")
    r = fit_mesh(case.mesh, ms[1], ms[1:])
    # no Umetani car is clearly nearest to another: the prior is centred at the mean,
    # which is where the cage prior refits it
    assert r.report.prior["centre"] == "mean" and r.report.prior["cage"] is True
    # the family's corners are its members' support points: read off the input
    assert r.report.prior["cage_corners"] == "support points"
    # and in that cage the vertices were moved along their lines onto the input: the
    # share of vertices whose line crosses it within the search span
    assert 0.0 < r.report.prior["cage_lines"] <= 1.0
    # the Umetani cars are a subdivided cube cast onto each car: that construction,
    # replayed on the input from its corners, places (nearly) every vertex
    assert r.report.prior["replayed"] > 0.99
    h = mean_edge(ms[1])
    err = correspondence(r, case)
    # ... where the car's own vertex is, to within the re-meshed input's distance from
    # the car (its decimation keeps it well inside a tenth of a vertex spacing): the line
    # step alone ended at 0.35 % of the diagonal here, about half a spacing
    assert err.mean() < 0.1 * h
    assert r.report.chamfer < 0.1 * h
    assert r.report.flipped_faces == 0 and r.report.degenerate_faces == 0
    # the prior alone is worse than the refined fit: the refinement adds information
    prior_err = np.linalg.norm(r.prior - r.similarity.apply(case.truth), axis=1)
    assert err.mean() < prior_err.mean() / np.linalg.norm(np.ptp(r.prior, axis=0))


@pytest.mark.slow
def test_quads_retriangulated_components_holes_and_noise(umetani_paths) -> None:  # noqa: ANN001
    ms = [load_mesh(p) for p in umetani_paths]
    quads = synthetic.read_obj_quads(str(umetani_paths[2]))
    base = synthetic.Case(
        "c2", np.array(ms[2].vertices), np.array(ms[2].faces), np.array(ms[2].vertices)
    )
    case = synthetic.flip_quads(base, quads)
    assert not np.array_equal(np.sort(case.faces, axis=1), np.sort(ms[2].faces, axis=1))
    for op in ("split", "holes", "noise:0.0005", "shuffle", "zup_mm"):
        name, _, arg = op.partition(":")
        case = (
            synthetic.OPERATORS[name](case, float(arg)) if arg else synthetic.OPERATORS[name](case)
        )
    r = fit_mesh(case.mesh, ms[0], [m for i, m in enumerate(ms) if i != 2])
    h = mean_edge(ms[0])
    assert correspondence(r, case).mean() < h
    assert r.report.passed and r.report.flipped_faces == 0
    # the noise put on it is read back (with the car's own sampling, 3.5e-4, added in
    # quadrature), and it is too little to warn of (lineup.fit.noise)
    from lineup.fit.noise import NOISE_WARN

    assert 0.0005 <= r.report.input_noise < NOISE_WARN


@pytest.mark.slow
def test_a_builtin_car_outside_the_family_is_fitted_from_its_nearest_member() -> None:
    fam = cars.prototype_family()
    # the offroad with its roof 10 % lower: no prototype is clearly nearest (the two best
    # scores' ratio over 0.55), where the family's mean and the cage fitted it to 0.85 %
    case = synthetic.remesh(cars.car("offroad"), "lower:0.10,subdivide,decimate:0.3,"
                            "shuffle,zup_mm")
    r = fit_mesh(case.mesh, fam["sedan"], list(fam.values()))
    assert r.report.prior["centre"] != "mean"  # a ring family: its nearest member
    assert correspondence(r, case).mean() < 0.005  # issue 19's target
    assert r.report.passed and r.report.flipped_faces == 0
    # the rings over its tyres stand on them, as the truth's do (every built-in car's
    # lowest outer vertex over a tyre is within GAP above the tyre's arc: test_tyres.py):
    # each ring's lowest goes to the input's section, whose bottom is the truth's up to
    # the re-mesh's chords, so the typical ring is within GAP / 2 of the arc read off the
    # input (0.1 % of the diagonal), where without the rule the typical one is 0.5-1 %
    # up (the next test); a few the untangle holds back, none as far as 0.5 %
    rings = RingPlanes.from_members([m.vertices for m in fam.values()])
    axles = axle_stations(r.similarity.apply(case.vertices), case.faces)
    assert rings is not None and axles is not None
    gaps = tyre_ring_gaps(rings, r.mesh.vertices, axles) / r.mesh.diagonal
    assert len(gaps) >= 36
    assert np.median(np.abs(gaps)) <= GAP / 2 and gaps.max() < 0.005
    assert r.report.prior["tyre_rings"] > 0


@pytest.mark.slow
def test_without_the_tyre_rule_the_rings_float_over_the_tyres(monkeypatch) -> None:  # noqa: ANN001
    from lineup.fit import pipeline

    monkeypatch.setattr(pipeline, "TYRE_RINGS", False)
    fam = cars.prototype_family()
    case = synthetic.remesh(cars.car("offroad"), "lower:0.10,subdivide,decimate:0.3,"
                            "shuffle,zup_mm")
    r = fit_mesh(case.mesh, fam["sedan"], list(fam.values()))
    rings = RingPlanes.from_members([m.vertices for m in fam.values()])
    axles = axle_stations(r.similarity.apply(case.vertices), case.faces)
    gaps = tyre_ring_gaps(rings, r.mesh.vertices, axles) / r.mesh.diagonal
    # the test above's guarantee is the rule's: without it the typical ring over a tyre
    # stands more than 0.5 % of the diagonal above the arc (2.6 cm), the highest 1 %
    assert np.median(gaps) > 0.005 and gaps.max() > 0.01
    assert r.report.prior["tyre_rings"] is None


@pytest.mark.slow
def test_a_prior_refit_by_the_cage_gets_the_inputs_wheelbase_too() -> None:
    fam = cars.prototype_family()
    # the same prototypes with their length coordinates jittered by 1e-9 m: no longer a
    # ring family (rings are exact), so the rally with its roof 10 % lower, which no
    # prototype is clearly nearest, is fitted from the family's mean through the cage
    rng = np.random.default_rng(0)
    members = [m.with_vertices(m.vertices + np.c_[np.zeros((m.n_vertices, 2)),
                                                   rng.normal(0, 1e-9, m.n_vertices)])
               for m in fam.values()]
    case = synthetic.remesh(cars.car("rally"), "lower:0.10,subdivide,decimate:0.3")
    r = fit_mesh(case.mesh, members[1], members, {"check_quality": False})
    assert r.report.prior["centre"] == "mean"
    axles = r.report.landmarks["axles"]
    assert axles is not None  # the cage's prior was warped onto the input's axles
    # ... which land where the input's tyres are, the prior measured again: to within a
    # centimetre (0.2 % of the diagonal; the warp moves the stations exactly, but the
    # mean's tyres refit by the trilinear map are no circles -- the front one reads a
    # radius of 0.40 m against 0.32 m at the rear -- and are read 7 mm off), from the
    # moves the report gives
    from lineup.fit.axles import axle_stations

    got = axle_stations(r.prior, members[1].faces)
    left = [abs(getattr(got, end) - axles["input"][end]) for end in ("front", "rear")]
    assert max(left) < 0.01
    assert abs(axles["moved"][1]) > 0.1  # the rear axle was 12 cm off the input's


@pytest.mark.slow
def test_a_noisy_scan_is_smoothed_before_the_fit(umetani_paths, monkeypatch) -> None:  # noqa: ANN001
    from lineup.fit import pipeline
    from lineup.fit.noise import DENOISE_ABOVE

    ms = [load_mesh(p) for p in umetani_paths]
    if len(ms) < 5:
        pytest.skip("needs the held-out car 3 and its template 4")
    case = synthetic.remesh(ms[3], "subdivide,decimate:0.3,noise:0.002,shuffle,zup_mm")
    prior = [m for i, m in enumerate(ms) if i != 3]
    r = fit_mesh(case.mesh, ms[4], prior)
    # the noise put on it is read back (the car's own sampling, 3.5e-4, in quadrature)
    assert r.report.input_noise == pytest.approx(0.002, rel=0.1)
    assert r.report.input_noise > DENOISE_ABOVE and r.report.input_denoised
    smoothed = correspondence(r, case).mean()  # a fraction of the diagonal
    assert smoothed < 0.005  # issue 19's target, which the raw input misses
    assert r.report.passed and r.report.flipped_faces == 0
    monkeypatch.setattr(pipeline, "DENOISE", False)
    raw = fit_mesh(case.mesh, ms[4], prior, {"check_quality": False})
    assert not raw.report.input_denoised
    assert correspondence(raw, case).mean() > max(0.005, 2 * smoothed)


@pytest.mark.slow
@pytest.mark.parametrize("what", ["sphere", "bunny"])
def test_not_a_car_is_refused_with_the_report(what: str) -> None:
    import trimesh

    if what == "sphere":
        s = trimesh.creation.icosphere(4, radius=2.0)
        mesh = Mesh(s.vertices, s.faces, "sphere")
    else:
        mesh = load_mesh(shared_mesh("libigl-tutorial-data/bunny.off"))
    fam = cars.prototype_family()
    with pytest.raises(FitQualityError) as exc:
        fit_mesh(mesh, fam["sedan"], list(fam.values()))
    err = exc.value
    assert err.code == "fit-quality-too-low" and err.status == 422
    report = err.extra["report"]
    assert report["passed"] is False and report["prior_chamfer"] > 0.012
    assert any("prior_chamfer" in r for r in report["reasons"])


def test_bad_arrays_are_input_errors() -> None:
    fam = cars.prototype_family()
    V = np.array(fam["sedan"].vertices)
    V[5] = np.nan
    with pytest.raises(MeshError) as exc:
        fit_mesh(Mesh(V, fam["sedan"].faces), fam["sedan"])
    assert exc.value.code == "non-finite-vertices"
    with pytest.raises(MeshError) as exc:
        fit_mesh(Mesh(V[:3] * 0 + 1, np.array([[0, 0, 1]])), fam["sedan"])
    assert exc.value.code == "degenerate-faces"  # no surface: the input stage refuses


def test_choose_frame_reads_unit_and_axes_off_the_input() -> None:
    """The frame step alone: a member turned Z-up and scaled to mm is read as mm, up
    ``z``, forward ``x`` (the inverse of the turn), and the similarity maps it back."""
    from lineup.fit.morph import MorphableModel
    from lineup.fit.pipeline import FitParams, choose_frame, prepare_input

    fam = cars.prototype_family()
    member = fam["sedan"]
    case = synthetic.remesh(member, "zup_mm")
    p = FitParams()
    src = prepare_input(case.mesh, p)
    model = MorphableModel.from_members([m.vertices for m in fam.values()], member.faces)
    fr = choose_frame(src, member, model, p)
    assert fr.unit == "mm" and fr.similarity.scale == 0.001
    np.testing.assert_allclose(fr.rotation, ZUP_ROTATION.T, atol=1e-12)
    np.testing.assert_allclose(fr.similarity.apply(case.truth), member.vertices, atol=1e-9)


def test_prepare_input_refuses_what_cannot_be_fitted() -> None:
    from lineup.fit.pipeline import FitParams, prepare_input

    sedan = cars.prototype_family()["sedan"]
    V = sedan.vertices.copy()
    V[3] = np.nan
    with pytest.raises(MeshError) as ei:
        prepare_input(Mesh(V, sedan.faces), FitParams())
    assert ei.value.code == "non-finite-vertices"
    with pytest.raises(MeshError) as ei:
        prepare_input(Mesh(V[:3] * 0 + 1, np.array([[0, 0, 1]])), FitParams())
    assert ei.value.code == "degenerate-faces"  # no surface: the input stage refuses
