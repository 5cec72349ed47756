"""STEP / IGES in (:mod:`lineup.cad`): known answers of tessellated B-rep models.

The models are built with OCCT in the test (:mod:`tests.cad_shapes`) and written as
STEP / IGES, since no CAD file ships here. Known answers:

* a 1 x 2 x 3 box: 6 planar faces of 2 triangles = 12 triangles, 8 corners after the
  per-face copies are merged, area 2 (1*2 + 2*3 + 1*3) = 22, volume 6, watertight, and
  a positive signed volume (outward normals);
* a cylinder of radius r and height h meshed with chordal tolerance t: the vertices lie
  on the surface; a circle cut into n equal chords has sagitta r (1 - cos(pi / n)) <= t,
  and the tessellation is the prism on the regular n-gon, whose area is
  n 2 r sin(pi / n) h + n r^2 sin(2 pi / n) -> 2 pi r (r + h) as t -> 0. The solid lies
  between the cylinders of radius r - t and r, which bounds area and volume.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lineup.cad import MIN_RELATIVE_TOLERANCE, PROBE_RATIO, CadParams, sniff_cad, tessellate
from lineup.errors import MeshError
from lineup.mesh import Mesh
from lineup.meshio import MeshLimits, load_mesh, load_scene_meshes, report

pytest.importorskip("OCP")
from tests import cad_shapes  # noqa: E402 - needs OCP

REPO = Path(__file__).resolve().parents[2]
R, H = 10.0, 30.0


@pytest.fixture(scope="module")
def box_step() -> bytes:
    return cad_shapes.step_bytes(cad_shapes.box(1.0, 2.0, 3.0))


@pytest.fixture(scope="module")
def cylinder_step() -> bytes:
    return cad_shapes.step_bytes(cad_shapes.cylinder(R, H))


@pytest.fixture(scope="module")
def car_step(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cad") / "car.step"
    path.write_bytes(cad_shapes.step_bytes(cad_shapes.car()))
    return path


def _mesh_facts(v: np.ndarray, f: np.ndarray) -> tuple[float, float, bool]:
    tm = Mesh(v, f).to_trimesh()
    return float(tm.area), float(tm.volume), report(Mesh(v, f)).watertight


@pytest.mark.parametrize("writer", ["step", "iges"])
def test_box_is_12_triangles_8_vertices_area_22_volume_6(writer: str) -> None:
    shape = cad_shapes.box(1.0, 2.0, 3.0)
    data = cad_shapes.step_bytes(shape) if writer == "step" else cad_shapes.iges_bytes(shape)
    v, f, rep = tessellate(data, writer)
    assert (len(v), len(f)) == (8, 12)
    area, volume, watertight = _mesh_facts(v, f)
    assert area == pytest.approx(22.0, rel=1e-12)
    assert volume == pytest.approx(6.0, rel=1e-12)  # signed: > 0 means outward normals
    assert watertight
    # every face normal points away from the centre
    centre = v.mean(axis=0)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert (np.einsum("ij,ij->i", n, v[f].mean(axis=1) - centre) > 0).all()
    assert rep["triangles"] == 12 and rep["vertices"] == 8 and rep["raw_nodes"] == 24
    assert rep["faces"] == 6 and rep["shells"] == 1 and rep["format"] == writer
    # IGES carries loose trimmed surfaces: they are sewn into the closed shell
    assert rep["solids"] == (1 if writer == "step" else 0)
    assert rep["sewn"] is (writer == "iges")
    assert rep["unit"] == "mm" and rep["dropped_triangles"] == 0


@pytest.mark.parametrize(("unit", "name"), [("M", "metre"), ("INCH", "inch")])
def test_file_units_are_converted_to_mm_and_named(unit: str, name: str) -> None:
    v, _, rep = tessellate(cad_shapes.step_bytes(cad_shapes.box(1.0, 2.0, 3.0), unit), "step")
    assert name in rep["file_unit"] and rep["unit"] == "mm"
    np.testing.assert_allclose(v.max(axis=0) - v.min(axis=0), [1.0, 2.0, 3.0], rtol=1e-9)


def test_a_step_written_in_metres_leaves_the_next_read_in_millimetres() -> None:
    """OCCT's unit settings are process-wide: writing a result as STEP (metres,
    :mod:`lineup.step`) and reading it back must not make the next CAD upload in this
    process read in metres (a 1000x larger model: refused as too fine a tolerance)."""
    from lineup.mesh import Mesh
    from lineup.step import mesh_to_step, read_step_triangulations

    tri = Mesh(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]), "t")
    read_step_triangulations(mesh_to_step(tri))
    v, _, rep = tessellate(cad_shapes.step_bytes(cad_shapes.box(1.0, 2.0, 3.0)), "step")
    np.testing.assert_allclose(v.max(axis=0) - v.min(axis=0), [1.0, 2.0, 3.0], rtol=1e-9)
    assert rep["unit"] == "mm"


def test_cylinder_vertices_on_the_surface_sagitta_and_area_converge(cylinder_step: bytes) -> None:
    true_area, true_volume = 2 * math.pi * R * (R + H), math.pi * R * R * H
    errors = []
    for t in (0.5, 0.05, 0.005):
        # the widest angular tolerance: the chordal one decides
        v, f, rep = tessellate(cylinder_step, "step", CadParams(t, angular_tolerance=math.pi / 2))
        rho = np.hypot(v[:, 0], v[:, 1])
        on_surface = np.minimum(np.abs(rho - R), np.minimum(np.abs(v[:, 2]), np.abs(v[:, 2] - H)))
        assert on_surface.max() <= 1e-9 * R and (rho <= R * (1 + 1e-12)).all()
        n = int(((np.abs(v[:, 2] - H) < 1e-9) & (np.abs(rho - R) < 1e-9)).sum())
        # the worst point of a chord is its midpoint: the sagitta
        tm = Mesh(v, f).to_trimesh()
        mid = v[tm.edges_unique].mean(axis=1)
        depth = np.minimum(R - np.hypot(mid[:, 0], mid[:, 1]), np.minimum(mid[:, 2], H - mid[:, 2]))
        assert depth.max() == pytest.approx(R * (1 - math.cos(math.pi / n)), rel=1e-9)
        assert depth.max() <= t
        area, volume, watertight = _mesh_facts(v, f)
        assert watertight and report(Mesh(v, f)).components == 1  # the seam is merged
        prism = H * n * 2 * R * math.sin(math.pi / n) + n * R * R * math.sin(2 * math.pi / n)
        assert area == pytest.approx(prism, rel=1e-12)
        assert 2 * math.pi * (R - t) * (R - t + H) <= area <= true_area
        assert math.pi * (R - t) ** 2 * H <= volume <= true_volume
        assert rep["chordal_tolerance"] == t
        errors.append(true_area - area)
    assert errors[0] > errors[1] > errors[2] > 0


def test_relative_default_and_angular_tolerance(cylinder_step: bytes) -> None:
    _, _, rep = tessellate(cylinder_step, "step")
    diag = math.sqrt((2 * R) ** 2 + (2 * R) ** 2 + H**2)
    assert rep["chordal_tolerance"] == pytest.approx(1e-3 * diag, rel=1e-6)
    # with a coarse chordal tolerance the angular one (at most a rad per chord) decides
    for a in (0.5, 0.2):
        v, _, _ = tessellate(cylinder_step, "step", CadParams(5.0, angular_tolerance=a))
        rho = np.hypot(v[:, 0], v[:, 1])
        n = int(((np.abs(v[:, 2] - H) < 1e-9) & (np.abs(rho - R) < 1e-9)).sum())
        assert 2 * math.pi / n <= a


def test_iges_cylinder_matches_step(cylinder_step: bytes) -> None:
    params = CadParams(0.05)
    vs, fs, _ = tessellate(cylinder_step, "step", params)
    vi, fi, rep = tessellate(cad_shapes.iges_bytes(cad_shapes.cylinder(R, H)), "iges", params)
    assert rep["sewn"] and (len(vi), len(fi)) == (len(vs), len(fs))
    assert _mesh_facts(vi, fi) == pytest.approx(_mesh_facts(vs, fs), rel=1e-9)


def test_car_body_solids_components_and_report(car_step: Path) -> None:
    mesh = load_mesh(car_step)
    rep = mesh.metadata["cad"]
    assert rep["solids"] == 5 and rep["shells"] == 5  # body + greenhouse fused, 4 wheels
    facts = report(mesh)
    assert facts.watertight and facts.components == 5
    assert rep["triangles"] == mesh.n_faces and rep["vertices"] == mesh.n_vertices
    assert mesh.to_trimesh().volume > 0
    finer = load_mesh(car_step, cad=CadParams(relative_tolerance=2e-4))
    assert finer.n_faces > mesh.n_faces
    assert finer.metadata["cad"]["relative_tolerance"] == pytest.approx(2e-4)


def test_the_solids_are_named_bodies_and_the_outer_skin_counts_them(car_step: Path) -> None:
    """Every triangle's solid survives the merge (``bodies`` runs cover the faces in
    order); the wheels, half inside the body, have their inner part set aside."""
    from lineup.fit.outer import body_labels, outer_skin

    mesh = load_mesh(car_step)
    bodies = mesh.metadata["bodies"]
    assert [b["name"] for b in bodies] == [f"solid {k}" for k in range(1, 6)]
    assert sum(b["faces"] for b in bodies) == mesh.n_faces
    assert mesh.metadata["cad"]["bodies"] == bodies
    wheels = {b["faces"] for b in bodies[1:]}
    assert len(wheels) == 1  # four identical cylinders
    skin = outer_skin(mesh.vertices, mesh.faces, "visibility",
                      *body_labels(mesh.metadata, mesh.n_faces))
    by_body = {b["body"]: b["interior_faces"] for b in skin.report.bodies}
    n_wheel = wheels.pop()
    assert all(0 < by_body[f"solid {k}"] < n_wheel for k in range(2, 6))
    assert len({by_body[f"solid {k}"] for k in range(2, 6)}) == 1


def test_a_step_assembly_names_its_bodies_by_instance_then_product() -> None:
    """Read with OCCT's XCAF reader: a wheel's body is its instance's name (``wheel-FL``),
    else its product's (``wheel``); the body product is ``body-in-white``; a part with
    no name of its own (OCCT writes its product as ``SOLID``) keeps the number of its
    solid. Same triangles as the plain car of five solids, in the same order."""
    v, f, rep = tessellate(cad_shapes.named_car_step(unnamed_part=True), "step")
    names = [b["name"] for b in rep["bodies"]]
    assert names == ["body-in-white", "wheel-FL", "wheel-FR", "wheel-RL", "wheel", "solid 6"]
    assert rep["solids"] == 6 and sum(b["faces"] for b in rep["bodies"]) == len(f)
    assert rep["bodies"][-1]["faces"] == 12  # the roof box: 6 planar faces, 2 triangles each
    _, f_plain, plain = tessellate(cad_shapes.step_bytes(cad_shapes.car()), "step")
    assert [b["faces"] for b in plain["bodies"]] == [b["faces"] for b in rep["bodies"][:5]]
    assert len(f) == len(f_plain) + 12


def test_an_assembly_of_unnamed_instances_numbers_the_repeats() -> None:
    """Four wheels placed from one product, no instance named: ``wheel``, ``wheel (2)``,
    ... (one name per body, so the fit's per-body report keeps them apart)."""
    _, _, rep = tessellate(cad_shapes.named_car_step(instances=(None,) * 4), "step")
    assert [b["name"] for b in rep["bodies"]] == [
        "body-in-white", "wheel", "wheel (2)", "wheel (3)", "wheel (4)"]


def test_iges_root_entities_are_named_bodies_through_the_sewing() -> None:
    """IGES: OCCT's XCAF reader names each root entity (its 406 name property); the
    faces are followed through the sewing. OCCT's IGES writer flattens an assembly into
    one root, so a flattened file has one name and no bodies."""
    iges = cad_shapes.named_iges({"body-in-white": cad_shapes.box(1000.0, 500.0, 400.0),
                                  "wheel": cad_shapes.cylinder(100.0, 50.0)})
    _, f, rep = tessellate(iges, "iges")
    assert rep["sewn"] and [b["name"] for b in rep["bodies"]] == ["body-in-white", "wheel"]
    assert rep["bodies"][0]["faces"] == 12 and sum(b["faces"] for b in rep["bodies"]) == len(f)


#: :func:`tests.cad_shapes.panels_and_wheels`'s box and wheels, and the absolute
#: tolerance they are meshed at (a relative one would follow each file's diagonal)
BOX, WHEEL_R, WHEEL_W = cad_shapes.PANEL_BOX, cad_shapes.WHEEL_R, cad_shapes.WHEEL_W
IGES_PARAMS = CadParams(tolerance=2.0)


def _iges_brep(shape: object) -> bytes:
    """``shape`` as IGES in OCCT's B-rep mode: MSBO solids (186) of shells (514) of
    faces (510)."""
    from OCP.IGESControl import IGESControl_Writer

    writer = IGESControl_Writer("MM", 1)
    writer.AddShape(shape)
    writer.ComputeModel()
    return cad_shapes._written(writer.Write, ".igs")


def _body_boxes(v: np.ndarray, f: np.ndarray, bodies: list[dict]) -> dict[str, np.ndarray]:
    """Each body's bounding box ``[min, max]`` from its run of triangles."""
    out, t0 = {}, 0
    for b in bodies:
        pts = v[f[t0:t0 + b["faces"]]].reshape(-1, 3)
        out[b["name"]] = np.array([pts.min(0), pts.max(0)])
        t0 += b["faces"]
    return out


def test_a_flattened_iges_names_its_panels_and_puts_the_wheels_on_their_level() -> None:
    """One root, each trimmed surface (144) labelled as CAD systems do
    (:data:`tests.cad_shapes.PANEL_LABELS`): the box's six panels, in OCCT's face order
    x0, x1, y0, y1, z0, z1, by name property (406) or by Directory Entry label and
    subscript (a subscript of 0 is the field's default, no part of the name), the two
    end panels one name, the floor and the roof one name across both sources; the 12
    wheel faces unnamed on level 7. A planar rectangle is 2 triangles: each door body
    is 2, ``end-panel`` and ``FLOOR`` 4; the level-7 body is four wheels of a lone
    wheel's triangles at the same tolerance. Each name is one run, though the end
    panels' faces are apart in the mesh (a door between them). The same file
    unlabelled gives no bodies, as before, and the same triangles."""
    plain = cad_shapes.iges_bytes(cad_shapes.panels_and_wheels())
    v, f, rep = tessellate(cad_shapes.labelled_iges(plain, 144, cad_shapes.PANEL_LABELS),
                           "iges", IGES_PARAMS)
    _, f_wheel, _ = tessellate(cad_shapes.iges_bytes(cad_shapes.cylinder(WHEEL_R, WHEEL_W)),
                               "iges", IGES_PARAMS)
    faces = {b["name"]: b["faces"] for b in rep["bodies"]}
    assert faces == {"end-panel": 4, "DOOR(1)": 2, "DOOR(2)": 2, "FLOOR": 4,
                     "level 7": 4 * len(f_wheel)}
    assert len(rep["bodies"]) == 5 and sum(faces.values()) == len(f)  # one run a name
    box = _body_boxes(v, f, rep["bodies"])
    for name, axis, lo, hi in (("end-panel", 0, 0.0, BOX[0]), ("DOOR(1)", 1, 0.0, 0.0),
                               ("DOOR(2)", 1, BOX[1], BOX[1]), ("FLOOR", 2, 0.0, BOX[2]),
                               ("level 7", 1, -WHEEL_W, BOX[1] + WHEEL_W)):
        assert box[name][:, axis] == pytest.approx([lo, hi], abs=1e-9), name
    v0, f0, before = tessellate(plain, "iges", IGES_PARAMS)
    assert before["bodies"] is None and len(f0) == len(f)
    assert np.array_equal(np.unique(v0, axis=0), np.unique(v, axis=0))
    on = [np.flatnonzero((v0[f0][:, :, 0] == x).all(axis=1)) for x in (0.0, BOX[0])]
    assert on[1].min() > on[0].max() + 1  # the end panels were apart


def test_an_iges_solid_is_named_by_its_msbo_and_a_face_by_its_own_name() -> None:
    """B-rep IGES: faces (510) in shells (514) in MSBOs (186), one root group. Each
    face's body is its nearest named entity: the MSBO (the body's 406 name, the wheels'
    labels WHEEL(1)..(4)), or the face itself where it has a name (the roof). Body:
    five panels of 2 triangles, roof 2; each wheel a lone B-rep wheel's triangles."""
    msbo = cad_shapes.labelled_iges(
        _iges_brep(cad_shapes.panels_and_wheels()), 186,
        [{"name": "body-in-white"}] + [{"label": "WHEEL", "subscript": k} for k in range(1, 5)])
    named = cad_shapes.labelled_iges(msbo, 510, [None] * 5 + [{"name": "roof"}])
    v, f, rep = tessellate(named, "iges", IGES_PARAMS)
    _, f_wheel, _ = tessellate(_iges_brep(cad_shapes.cylinder(WHEEL_R, WHEEL_W)), "iges",
                               IGES_PARAMS)
    assert not rep["sewn"] and [(b["name"], b["faces"]) for b in rep["bodies"]] == [
        ("body-in-white", 10), ("roof", 2), *[(f"WHEEL({k})", len(f_wheel)) for k in range(1, 5)]]
    assert _body_boxes(v, f, rep["bodies"])["roof"][:, 2] == pytest.approx([BOX[2]] * 2)


def test_iges_levels_split_a_single_named_root_and_roots_keep_their_names() -> None:
    """Levels where the names do not split the model: one root named ``car`` (OCCT's
    XCAF writer) whose wheel faces are on level 7 gives ``level 0`` (the box, 12
    triangles) and ``level 7``; where two named roots split it, the roots' names win
    over their faces' levels."""
    one_root = cad_shapes.named_iges({"car": cad_shapes.panels_and_wheels()})
    labels = [None] * 6 + [{"level": 7}] * 12
    _, f, rep = tessellate(cad_shapes.labelled_iges(one_root, 144, labels), "iges", IGES_PARAMS)
    assert [b["name"] for b in rep["bodies"]] == ["level 0", "level 7"]
    assert rep["bodies"][0]["faces"] == 12 and sum(b["faces"] for b in rep["bodies"]) == len(f)
    two_roots = cad_shapes.named_iges({"body-in-white": cad_shapes.box(*BOX),
                                       "wheel": cad_shapes.cylinder(WHEEL_R, WHEEL_W)})
    _, _, rep = tessellate(cad_shapes.labelled_iges(two_roots, 144, [{"level": 3}] * 6),
                           "iges", IGES_PARAMS)
    assert [b["name"] for b in rep["bodies"]] == ["body-in-white", "wheel"]


def test_an_iges_assembly_names_its_instances_below_the_root() -> None:
    """OCCT's XCAF IGES writer flattens the named car into one root group ``car`` of a
    group per instance, named by the instance (406): the wheels are ``wheel-FL``,
    ``-FR``, ``-RL`` with the STEP file's triangles (the same cylinder, the same
    diagonal); the unnamed body and fourth wheel carry their label entry (a name OCCT
    made up, none) and keep the root's name, one body ``car`` of both (its faces moved
    together, :func:`lineup.cad.grouped_runs`). Before, the whole car was one body."""
    _, f, rep = tessellate(cad_shapes.named_car_iges(), "iges")
    names = [b["name"] for b in rep["bodies"]]
    assert names == ["car", "wheel-FL", "wheel-FR", "wheel-RL"]
    _, _, step = tessellate(cad_shapes.named_car_step(), "step")
    wheel = step["bodies"][-1]["faces"]
    assert [b["faces"] for b in rep["bodies"][1:]] == [b["faces"] for b in step["bodies"][1:4]]
    assert rep["bodies"][0]["faces"] == len(f) - 3 * wheel


def test_fine_tolerances_are_estimated_first_and_refused_early(car_step: Path) -> None:
    """The probe's estimate is at most PROBE_RATIO x the real count (each face's
    estimate is <= ratio x its coarse count <= ratio x its fine count), so a refusal on
    ``estimate > ratio x cap`` is never wrong; the default tolerance needs no probe."""
    assert load_mesh(car_step).metadata["cad"]["estimated_triangles"] is None
    fine = load_mesh(car_step, cad=CadParams(relative_tolerance=5e-5)).metadata["cad"]
    assert 0 < fine["estimated_triangles"] <= PROBE_RATIO * fine["triangles"]
    cap = int(fine["estimated_triangles"] / PROBE_RATIO) - 1
    with pytest.raises(MeshError) as err:
        load_mesh(
            car_step, cad=CadParams(relative_tolerance=5e-5), limits=MeshLimits(max_faces=cap)
        )
    assert err.value.code == "mesh-too-large" and "estimated" in err.value.detail
    assert err.value.extra == {"limit": cap, "estimated_faces": fine["estimated_triangles"]}
    assert fine["triangles"] > cap  # the refused mesh really was over the cap


def test_content_decides_the_format(box_step: bytes) -> None:
    iges = cad_shapes.iges_bytes(cad_shapes.box(1.0, 2.0, 3.0))
    assert sniff_cad(box_step) == "step" and sniff_cad(iges) == "iges"
    assert sniff_cad(b"v 0 0 0\nf 1 1 1\n") is None
    # a STEP named .obj and an IGES named .step are still read for what they are
    assert load_mesh(box_step, "obj").metadata["cad"]["format"] == "step"
    assert load_mesh(iges, "step").metadata["cad"]["format"] == "iges"
    assert load_scene_meshes(box_step, "stp")["mesh"].n_faces == 12


def test_isolated_child_gives_the_same_mesh_and_its_errors(box_step: bytes) -> None:
    here = load_mesh(box_step, "step")
    child = load_mesh(box_step, "step", limits=MeshLimits(isolate_above_bytes=0))
    np.testing.assert_array_equal(child.vertices, here.vertices)
    np.testing.assert_array_equal(child.faces, here.faces)
    assert child.metadata["cad"]["triangles"] == 12
    with pytest.raises(MeshError) as err:
        load_mesh(box_step, "step", limits=MeshLimits(isolate_above_bytes=0, max_faces=10))
    assert err.value.code == "mesh-too-large" and err.value.status == 413
    assert err.value.extra["limit"] == 10


def _code(data: bytes, ft: str = "step", **kw: object) -> MeshError:
    with pytest.raises(MeshError) as err:
        load_mesh(data, ft, **kw)  # type: ignore[arg-type]
    return err.value


def test_bad_cad_input_is_a_clear_input_error(box_step: bytes) -> None:
    head = box_step[: box_step.index(b"DATA;")]
    assert _code(b"").code == "cad-unreadable"
    assert _code(bytes(range(256)) * 4).code == "cad-unreadable"
    assert _code(b"not iges at all\n" * 10, "igs").code == "cad-unreadable"
    truncated = _code(box_step[: len(box_step) // 2])
    assert truncated.code == "cad-unreadable" and "truncated" in truncated.detail
    broken = head + b"DATA;\n#1=CARTESIAN_POINT('',(0.,0.;\nENDSEC;\nEND-ISO-10303-21;\n"
    assert _code(broken).code == "cad-unreadable"
    assert _code(head + b"DATA;\nENDSEC;\nEND-ISO-10303-21;\n").code == "cad-empty"
    err = _code(box_step, limits=MeshLimits(max_faces=11))
    assert err.code == "mesh-too-large" and err.status == 413 and "11" in err.detail
    fine = _code(box_step, cad=CadParams(1e-7))
    assert fine.code == "cad-tolerance-too-fine"
    assert fine.extra["limit"] == pytest.approx(MIN_RELATIVE_TOLERANCE * math.sqrt(14), rel=1e-6)
    for bad in (
        {"tolerance": -1.0},
        {"relative_tolerance": 0.5},
        {"angular_tolerance": 0.0},
        {"angular_tolerance": float("nan")},
    ):
        with pytest.raises(MeshError) as e:
            CadParams(**bad)  # type: ignore[arg-type]
        assert e.value.code == "invalid-cad-tolerance"


def test_an_occt_exception_is_an_input_error(
    box_step: bytes, monkeypatch: pytest.MonkeyPatch
) -> None:
    import lineup.cad

    def fail(*_: object) -> None:
        raise RuntimeError("Standard_ConstructionError")  # what pybind11 makes of OCCT's

    monkeypatch.setattr(lineup.cad, "_read_shape", fail)
    err = _code(box_step)
    assert err.code == "cad-mesh-failed" and "RuntimeError" in err.detail


def test_without_the_cad_extra_it_is_a_415(
    box_step: bytes, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "OCP", None)  # import OCP -> ImportError
    err = _code(box_step)
    assert err.code == "cad-support-missing" and err.status == 415
    assert "lineup[cad]" in err.detail


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    env = {"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, "-m", "lineup.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
        cwd=REPO,
    )


def test_lineup_fit_of_a_step_car(car_step: Path, tmp_path: Path) -> None:
    """The end-to-end one: the STEP car through the fit, the report passes."""
    out = tmp_path / "fitted.obj"
    run = _cli("fit", str(car_step), "-o", str(out), "-q", "--cad-angular-tolerance", "0.4")
    assert run.returncode == 0, run.stderr[-2000:]
    rep = json.loads(run.stdout)
    assert rep["passed"] and rep["unit"] == "mm" and rep["up_axis"] == "z"
    assert rep["cad"]["format"] == "step" and rep["cad"]["angular_tolerance"] == 0.4
    assert rep["input_faces"] == rep["cad"]["triangles"]
    from lineup import cars

    assert load_mesh(out).topology_id == cars.CAR_TOPOLOGY_ID


def test_cad_options_are_checked_by_the_cli(car_step: Path, tmp_path: Path) -> None:
    run = _cli("fit", str(car_step), "-o", str(tmp_path / "x.obj"), "-q", "--cad-tolerance", "-1")
    assert run.returncode != 0 and "invalid-cad-tolerance" in run.stderr


@pytest.mark.parametrize("command", ["fit", "mix"])
def test_the_cli_tessellates_in_a_memory_capped_child(car_step: Path, tmp_path: Path,
                                                      command: str) -> None:
    """The CLI's STEP reading runs in the capped child like the service's: with 1 MiB
    to grow (OCCT's libraries alone map more) the child fails, and the command says
    ``mesh-too-complex`` instead of the CLI process running out of memory."""
    args = (["fit", str(car_step), "-o", str(tmp_path / "x.obj"), "-q"] if command == "fit"
            else ["mix", "sedan", str(car_step), "-o", str(tmp_path / "x.obj"), "-q"])
    run = _cli(*args, "--cad-max-memory", "1")
    assert run.returncode != 0 and "mesh-too-complex" in run.stderr, run.stderr[-2000:]
    assert "needs more than 1 MiB" in run.stderr


@pytest.mark.slow
def test_lineup_lineup_of_a_step_style_fits_it_first(car_step: Path, tmp_path: Path) -> None:
    out = tmp_path / "lineup.glb"
    run = _cli(
        "lineup",
        str(car_step),
        "-o",
        str(out),
        "--fit",
        "auto",
        "--content-band",
        "0:30",
        "--style-band",
        "30:",
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert "tessellated car (STEP, 5 solids" in run.stdout
    assert "fitted car onto" in run.stderr
    assert len(load_scene_meshes(out)) == len(cars_prototypes())


def cars_prototypes() -> list[str]:
    from lineup import cars

    return list(cars.PROTOTYPE_NAMES)


def test_chordal_deflection_absolute_relative_and_too_fine() -> None:
    """The chordal tolerance is the absolute one when given, else relative x diagonal;
    finer than MIN_RELATIVE_TOLERANCE of the diagonal is refused, naming the limit."""
    from lineup.cad import chordal_deflection

    assert chordal_deflection(CadParams(2.0), 1000.0) == 2.0
    assert chordal_deflection(CadParams(relative_tolerance=1e-3), 500.0) == pytest.approx(0.5)
    with pytest.raises(MeshError) as ei:
        chordal_deflection(CadParams(MIN_RELATIVE_TOLERANCE * 100.0 / 2), 100.0)
    assert ei.value.code == "cad-tolerance-too-fine"


def test_an_iges_face_whose_boundary_did_not_read_back_is_left_out_and_counted() -> None:
    """OCCT's IGES writer (trimmed surfaces) and reader round-trip two of the test
    car's four flat side faces untrimmed: no edges, the whole infinite plane. Their box
    (~1e100 mm) set the diagonal, so every tolerance and no face meshed
    (``cad-mesh-failed``). Now they are left out of the extent and counted: the car is
    read with the STEP car's exact box (the construction: x +-2300, y +-910, z 0-1430
    mm), nothing outside it, and the same surface as the STEP car except the side
    planes (y = +-910, whose missing area is the hole the report names)."""
    car = cad_shapes.car()
    V, F, rep = tessellate(cad_shapes.iges_bytes(car), "igs")
    Vs, Fs, reps = tessellate(cad_shapes.step_bytes(car), "step")
    assert rep["unbounded_faces"] == 2 and reps["unbounded_faces"] == 0
    np.testing.assert_allclose(V.min(axis=0), [-2300, -910, 0], atol=1e-6)
    np.testing.assert_allclose(V.max(axis=0), [2300, 910, 1430], atol=1e-6)

    def areas(V: np.ndarray, F: np.ndarray) -> tuple[float, float]:
        n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
        a = 0.5 * np.linalg.norm(n, axis=1)
        side = np.abs(n[:, 1]) > 0.999 * 2 * a  # unit normal +-y
        return float(a.sum()), float(a[side].sum())

    (total, side), (total_s, side_s) = areas(V, F), areas(Vs, Fs)
    assert side < 0.6 * side_s  # two of the four side faces are holes
    # everything else is the same surface, to the tessellations' chordal difference
    assert abs((total - side) - (total_s - side_s)) < 1e-2 * total_s
