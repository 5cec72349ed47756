"""``POST /v1/meshes/{id}/fit`` and ``"fit": "auto"`` line-ups, with real workers.

A built-in style car re-meshed to another connectivity, turned Z-up and scaled to mm
(:mod:`lineup.fit.synthetic`) is uploaded like a user's CAD export; the fit job must
give a new mesh of the built-in connectivity that the built-in set mixes with.
"""

from __future__ import annotations

import pytest
import trimesh

from lineup import cars
from lineup.fit import synthetic
from lineup.mesh import Mesh
from tests.service.helpers import A, B, obj_bytes, upload, wait_job

CHEAP = {"content_band": [0, 30], "style_band": [30, None]}


def _upload_rally(client) -> dict:  # noqa: ANN001
    case = synthetic.remesh(cars.car("rally"), "subdivide,decimate:0.3,shuffle,zup_mm")
    r = upload(client, A, obj_bytes(case.mesh), "rally-cad.obj")
    assert r.status_code in (200, 201), r.text
    return r.json()


@pytest.mark.slow
def test_fit_job_makes_a_fitted_mesh_and_is_cached(client, worker, builtin_set) -> None:  # noqa: ANN001
    src = _upload_rally(client)
    assert src["topology_id"] != builtin_set["topology_id"]
    r = client.post(f"/v1/meshes/{src['id']}/fit", json={"prototype_set": "builtin"}, headers=A)
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["id"], A, timeout=180)
    assert job["status"] == "succeeded", job
    extra = job["result"]["extra"]
    report = extra["report"]
    assert report["passed"] and report["unit"] == "mm" and report["up_axis"] == "z"
    fitted = client.get(f"/v1/meshes/{extra['mesh_id']}", headers=A).json()
    assert fitted["topology_id"] == builtin_set["topology_id"]
    assert fitted["fitted_from"] == src["id"]
    assert fitted["fit_report"]["chamfer"] == report["chamfer"]
    obj = client.get(f"/v1/meshes/{extra['mesh_id']}/download", params={"format": "obj"},
                     headers=A)
    assert obj.status_code == 200 and obj.content.count(b"\nv ") == cars.N_VERTICES
    # the same request again is answered from the first job
    again = client.post(f"/v1/meshes/{src['id']}/fit", json={}, headers=A).json()
    assert again["status"] == "succeeded" and again["reused_from"] == job["id"]
    # another tenant cannot fit A's mesh
    assert client.post(f"/v1/meshes/{src['id']}/fit", json={}, headers=B).status_code == 404


@pytest.mark.slow
def test_not_a_car_fails_the_job_with_the_report(client, worker) -> None:  # noqa: ANN001
    s = trimesh.creation.icosphere(3, radius=2.0)
    ball = upload(client, A, obj_bytes(Mesh(s.vertices, s.faces, "ball")), "ball.obj").json()
    r = client.post(f"/v1/meshes/{ball['id']}/fit", json={}, headers=A)
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["id"], A, timeout=180)
    assert job["status"] == "failed"
    err = job["error"]
    assert err["code"] == "fit-quality-too-low" and err["kind"] == "input"
    assert err["report"]["passed"] is False and err["report"]["reasons"]


def test_bad_fit_requests_are_4xx_before_a_job(client, builtin_set) -> None:  # noqa: ANN001
    src = _upload_rally(client)
    r = client.post(f"/v1/meshes/{src['id']}/fit", json={"template": "bus"}, headers=A)
    assert r.status_code == 422 and r.json()["code"] == "invalid-template"
    r = client.post(f"/v1/meshes/{src['id']}/fit", json={"landmarks": {"999999": [0, 0, 0]}},
                    headers=A)
    assert r.status_code == 422 and r.json()["code"] == "invalid-landmarks"
    for odd in ("NaN", "Infinity", "-Infinity"):  # JSON literals Python's parser accepts
        body = '{"landmarks": {"0": [0, ODD, 0]}}'.replace("ODD", odd)
        r = client.post(f"/v1/meshes/{src['id']}/fit", content=body,
                        headers={**A, "Content-Type": "application/json"})
        assert r.status_code == 422 and r.json()["code"] == "invalid-landmarks", r.text
        assert "finite" in r.json()["detail"]
    r = client.post(f"/v1/meshes/{src['id']}/fit", json={"unit": "furlong"}, headers=A)
    assert r.status_code == 422
    assert client.post("/v1/meshes/m_nope/fit", json={}, headers=A).status_code == 404


def test_lineup_fits_a_foreign_style_first_unless_never(client, worker, builtin_set) -> None:  # noqa: ANN001
    src = _upload_rally(client)
    body = {"style": src["id"], "prototype_set": "builtin", "weights": CHEAP}
    r = client.post("/v1/lineups", json={**body, "fit": "never"}, headers=A)
    assert r.status_code == 422 and r.json()["code"] == "topology-mismatch"
    # the explicit fit of this car first: the line-up's fit stage then finds it cached
    r = client.post(f"/v1/meshes/{src['id']}/fit", json={}, headers=A)
    assert wait_job(client, r.json()["id"], A, timeout=180)["status"] == "succeeded"
    r = client.post("/v1/lineups", json=body, headers=A)
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["id"], A, timeout=240)
    assert job["status"] == "succeeded", job
    fit_report = job["result"]["extra"]["fit_report"]
    assert fit_report["passed"] is True
    # (input geometry, template, prior, parameters) equal to the fit job's: not fitted again
    assert fit_report["cache"] == "hit"
    assert set(job["result"]["members"]) == set(cars.PROTOTYPE_NAMES)
