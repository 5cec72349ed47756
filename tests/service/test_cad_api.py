"""STEP / IGES uploads through ``POST /v1/meshes``: tessellated in the isolated child,
the record carries the CAD report, a STEP car fits like any mesh, bad CAD is a 4xx.

The models are built with OCCT here (:mod:`tests.cad_shapes`); the box's known answer
(12 triangles, 8 vertices) is derived in tests/lineup/test_cad.py.
"""

from __future__ import annotations

import pytest

from lineup import cars
from tests.service.helpers import A, upload, wait_job

pytest.importorskip("OCP")
from tests import cad_shapes  # noqa: E402 - needs OCP

PROBLEM = "application/problem+json"


@pytest.fixture(scope="module")
def box_step() -> bytes:
    return cad_shapes.step_bytes(cad_shapes.box(1.0, 2.0, 3.0))


@pytest.mark.parametrize("name", ["box.step", "BOX.STP", "box.obj", "box"])
def test_step_upload_is_tessellated_and_reports(client, box_step: bytes, name: str) -> None:  # noqa: ANN001
    """Any name: the ISO-10303-21 header decides (a STEP named .obj is still STEP)."""
    r = upload(client, A, box_step, name)
    assert r.status_code in (200, 201), r.text
    body = r.json()
    assert (body["n_vertices"], body["n_faces"], body["watertight"]) == (8, 12, True)
    rep = body["cad_report"]
    assert rep["format"] == "step" and rep["triangles"] == 12 and rep["solids"] == 1
    assert rep["unit"] == "mm" and rep["file_unit"] == "millimetre"
    again = client.get(f"/v1/meshes/{body['id']}", headers=A).json()
    assert again["cad_report"]["faces"] == 6


def test_iges_upload_and_tolerances_as_form_fields(client) -> None:  # noqa: ANN001
    iges = cad_shapes.iges_bytes(cad_shapes.cylinder(10.0, 30.0))
    coarse = upload(
        client, A, iges, "cyl.igs", cad_tolerance="0.5", cad_angular_tolerance="1.5"
    ).json()
    fine = upload(client, A, iges, "cyl.IGES", cad_tolerance="0.05").json()
    assert coarse["cad_report"]["format"] == "iges" and coarse["cad_report"]["sewn"]
    assert coarse["cad_report"]["chordal_tolerance"] == 0.5
    assert fine["n_faces"] > coarse["n_faces"] and fine["id"] != coarse["id"]
    assert coarse["watertight"] and fine["watertight"]


def test_iges_bodies_below_the_root_reach_the_upload_record(client) -> None:  # noqa: ANN001
    """A flattened IGES whose trimmed surfaces carry names and levels
    (tests/cad_shapes.PANEL_LABELS): the record's bodies are the panels' names and
    ``level 7`` for the wheels, as tests/lineup/test_cad.py derives them."""
    iges = cad_shapes.labelled_iges(cad_shapes.iges_bytes(cad_shapes.panels_and_wheels()),
                                    144, cad_shapes.PANEL_LABELS)
    rec = upload(client, A, iges, "car.igs", cad_tolerance="2.0").json()
    bodies = rec["cad_report"]["bodies"]
    assert {b["name"] for b in bodies} == {
        "end-panel", "DOOR(1)", "DOOR(2)", "FLOOR", "level 7"}
    assert sum(b["faces"] for b in bodies) == rec["n_faces"]


def _problem(r) -> dict:  # noqa: ANN001
    assert r.headers["content-type"].startswith(PROBLEM), r.text
    return r.json()


def test_bad_cad_uploads_are_4xx_problems(client, box_step: bytes) -> None:  # noqa: ANN001
    head = box_step[: box_step.index(b"DATA;")]
    cases = [
        (box_step[:300], "car.step", {}, 422, "cad-unreadable"),
        (b"\x00\x01garbage" * 50, "car.stp", {}, 422, "cad-unreadable"),
        (head + b"DATA;\nENDSEC;\nEND-ISO-10303-21;\n", "empty.step", {}, 422, "cad-empty"),
        (box_step, "box.step", {"cad_relative_tolerance": "1e-7"}, 422, "validation-error"),
        (box_step, "box.step", {"cad_tolerance": "1e-9"}, 422, "cad-tolerance-too-fine"),
    ]
    for data, name, form, status, code in cases:
        r = upload(client, A, data, name, **form)
        assert r.status_code == status, (name, form, r.text)
        assert _problem(r)["code"] == code, (name, form, r.text)


def test_tessellation_over_the_vertex_cap_is_413(
    client,
    api_settings,
    box_step: bytes,  # noqa: ANN001
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(api_settings, "max_faces", 11)
    r = upload(client, A, box_step, "box.step")
    assert r.status_code == 413, r.text
    p = _problem(r)
    assert p["code"] == "mesh-too-large" and p["limit"] == 11


@pytest.mark.slow
def test_a_step_car_fits_onto_the_builtin_connectivity(
    client,
    worker,
    builtin_set,  # noqa: ANN001
    tmp_path,
) -> None:  # noqa: ANN001
    """The XCAF-named assembly (tests/cad_shapes.named_car_step): its product and
    instance names are the record's bodies and the fit report's, per body."""
    car = upload(client, A, cad_shapes.named_car_step(), "car.step").json()
    assert car["cad_report"]["solids"] == 5 and car["components"] == 5
    names = ["body-in-white", *[n or "wheel" for n in cad_shapes.WHEEL_INSTANCES]]
    assert [b["name"] for b in car["cad_report"]["bodies"]] == names
    r = client.post(f"/v1/meshes/{car['id']}/fit", json={"prototype_set": "builtin"}, headers=A)
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["id"], A, timeout=240)
    assert job["status"] == "succeeded", job
    report = job["result"]["extra"]["report"]
    assert report["passed"] and report["unit"] == "mm" and report["up_axis"] == "z"
    assert [b["body"] for b in report["interior"]["bodies"]] == names
    fitted = client.get(f"/v1/meshes/{job['result']['extra']['mesh_id']}", headers=A).json()
    assert fitted["fitted_from"] == car["id"] and fitted["n_vertices"] == cars.N_VERTICES
