"""End to end with a real ``celery worker`` subprocess and the real Redis.

upload -> line-up over the built-in cars -> poll -> download a GLB that passes the
Khronos validator; the second identical request costs no computation (counter);
preview equals the job's result; a mesh mixed with itself is itself (through the whole
stack); a worker-side input failure is a problem with ``kind: input`` and the worker
lives on; tenant isolation on every route with real, finished jobs.
"""

from __future__ import annotations

import base64
import json
import re
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from lineup.meshio import export_mesh, load_mesh
from tests.service.helpers import A, B, obj_bytes, sphere_family, upload, wait_job
from tests.waiting import wait_until

pytestmark = [pytest.mark.integration, pytest.mark.slow]

#: cheap bands for a 6k-vertex car: 12 low modes from the content, the rest from the style
CAR_WEIGHTS = {"content_band": [0, 12], "style_band": [12, None]}
BLOB_WEIGHTS = {"content_band": [0, 10], "style_band": [10, None]}


def _metric(client: TestClient, name: str, **labels: str) -> float:
    text = client.get("/metrics").text
    sel = ",".join(f'{k}="{v}"' for k, v in sorted(labels.items()))
    m = re.search(rf"^{re.escape(name)}\{{{re.escape(sel)}\}} ([0-9.e+-]+)$", text, re.M)
    return float(m.group(1)) if m else 0.0


def _positions(b64: str, n: int) -> np.ndarray:
    return np.frombuffer(base64.b64decode(b64), dtype="<f4").reshape(n, 3)


@pytest.fixture(scope="module")
def style_car(client: TestClient, worker) -> dict[str, Any]:  # noqa: ANN001
    from lineup.cars import style_cars

    car = next(iter(style_cars().values()))
    r = upload(client, A, export_mesh(car, "obj"), "my-style-car.obj")
    assert r.status_code in (200, 201), r.text
    return r.json()


@pytest.fixture(scope="module")
def lineup_job(client: TestClient, style_car, builtin_set) -> dict[str, Any]:  # noqa: ANN001
    # the built-in set's bases job (queued at start-up) runs first on this worker
    r = client.post("/v1/lineups", json={"style": style_car["id"], "weights": CAR_WEIGHTS},
                    headers=A)
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["id"], A, timeout=150)
    assert job["status"] == "succeeded", job
    return job


def test_builtin_set_bases_get_ready(client, lineup_job) -> None:  # noqa: ANN001
    def settled() -> dict[str, Any] | None:
        s = client.get("/v1/prototype-sets/builtin", headers=A).json()
        return s if s["basis_status"] not in ("queued", "running") else None

    s = wait_until(settled, 30, message="the built-in set's bases to settle")
    assert s["basis_status"] == "ready", s


def test_lineup_result_is_a_valid_glb_with_five_members(client, lineup_job) -> None:  # noqa: ANN001
    from tests.gltf_validator import assert_valid_glb

    assert lineup_job["progress"] == 1.0 and lineup_job["finished_at"]
    assert lineup_job["result"]["glb"] == f"/v1/jobs/{lineup_job['id']}/result.glb"
    r = client.get(lineup_job["result"]["glb"], headers=A)
    assert r.status_code == 200 and r.headers["content-type"] == "model/gltf-binary"
    report = assert_valid_glb(r.content)
    members = lineup_job["result"]["members"]
    assert list(members) == ["compact", "sedan", "suv", "sport", "van"]
    assert report["issues"]["numErrors"] == 0
    # the scene graph names the five members (read from the GLB's JSON chunk by hand)
    length = int.from_bytes(r.content[12:16], "little")
    assert r.content[16:20] == b"JSON"
    doc = json.loads(r.content[20 : 20 + length])
    node_names = {n.get("name") for n in doc["nodes"]}
    assert set(members) <= node_names, node_names
    glbs = []
    for url in members.values():
        m = client.get(url, headers=A)
        assert m.status_code == 200
        glbs.append(m.content)
        # OBJ of the same member: same vertices in the same order
        o = client.get(url, params={"format": "obj"}, headers=A)
        a, b = load_mesh(m.content, "glb"), load_mesh(o.content, "obj")
        np.testing.assert_array_equal(a.faces, b.faces)
        np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-5)
    from tests.gltf_validator import validate_many

    assert all(rep["issues"]["numErrors"] == 0 for rep in validate_many(glbs))


def test_second_identical_request_costs_no_computation(client, lineup_job, style_car) -> None:  # noqa: ANN001
    hits0 = _metric(client, "lineup_cache_hits_total", kind="lineup")
    r = client.post("/v1/lineups", json={"style": style_car["id"], "weights": CAR_WEIGHTS},
                    headers=A)
    assert r.status_code == 202
    again = r.json()
    # answered at once from the first job: no queue, no worker
    assert again["status"] == "succeeded" and again["cache_hit"] is True
    assert again["reused_from"] == lineup_job["id"] and again["id"] != lineup_job["id"]
    assert again["attempts"] == 0
    assert _metric(client, "lineup_cache_hits_total", kind="lineup") == hits0 + 1
    a = client.get(again["result"]["glb"], headers=A).content
    b = client.get(lineup_job["result"]["glb"], headers=A).content
    assert a == b


def test_preview_matches_the_jobs_result(client, lineup_job, style_car, builtin_set) -> None:  # noqa: ANN001
    """The synchronous re-mix from cached float32 bases = the job's float64 result."""
    sedan = next(m["mesh_id"] for m in builtin_set["members"] if m["name"] == "sedan")
    r = client.post("/v1/preview", json={"content": sedan, "style": style_car["id"],
                                         "weights": CAR_WEIGHTS, "displacement": True},
                    headers=A)
    assert r.status_code == 200, r.text
    body = r.json()
    n = body["n_vertices"]
    V = _positions(body["positions"], n)
    member = load_mesh(client.get(lineup_job["result"]["members"]["sedan"], headers=A).content,
                       "glb")
    diag = member.diagonal
    assert np.abs(V - member.vertices).max() < 1e-4 * diag
    content = load_mesh(client.get(f"/v1/meshes/{sedan}/download", params={"format": "ply"},
                                   headers=A).content, "ply")
    disp = np.frombuffer(base64.b64decode(body["displacement"]), dtype="<f4")
    np.testing.assert_allclose(disp, np.linalg.norm(V - content.vertices, axis=1),
                               atol=1e-4 * diag)
    assert body["displacement_max"] == pytest.approx(float(disp.max()), rel=1e-5)
    timing = r.headers["server-timing"]
    assert re.match(r"mix;dur=[0-9.]+, total;dur=[0-9.]+", timing)
    # raw float32 on request
    raw = client.post("/v1/preview", json={"content": sedan, "style": style_car["id"],
                                           "weights": CAR_WEIGHTS},
                      headers={**A, "Accept": "application/octet-stream"})
    assert raw.headers["content-type"] == "application/octet-stream"
    np.testing.assert_array_equal(np.frombuffer(raw.content, "<f4").reshape(n, 3), V)


def test_preview_without_cached_bases_is_409_with_a_hint(client, worker) -> None:  # noqa: ANN001
    fam = sphere_family(2, seed=404)
    ids = [upload(client, A, obj_bytes(m), f"fresh{i}.obj").json()["id"]
           for i, m in enumerate(fam)]
    body = {"content": ids[0], "style": ids[1], "weights": BLOB_WEIGHTS}
    r = client.post("/v1/preview", json=body, headers=A)
    assert r.status_code == 409 and r.json()["code"] == "bases-not-cached"
    assert r.json()["hint"] == f"POST /v1/meshes/{ids[0]}/basis"
    # follow the hint for both meshes, then the preview works
    for mid in ids:
        j = client.post(f"/v1/meshes/{mid}/basis", json={"k": 10}, headers=A).json()
        assert wait_job(client, j["id"], A)["status"] == "succeeded"
    r = client.post("/v1/preview", json=body, headers=A)
    assert r.status_code == 200, r.text
    assert r.json()["k"] >= 10
    # tenant B uploads the same meshes: A's bases are in the shared cache, but B's
    # readiness reflects only what B prepared -- the same 409 as for an unseen mesh
    b_ids = [upload(client, B, obj_bytes(m), f"fresh{i}.obj").json()["id"]
             for i, m in enumerate(fam)]
    b_body = {"content": b_ids[0], "style": b_ids[1], "weights": BLOB_WEIGHTS}
    r = client.post("/v1/preview", json=b_body, headers=B)
    assert r.status_code == 409 and r.json()["code"] == "bases-not-cached", r.text
    for mid in b_ids:  # B asks for them: a cache hit underneath, and now B may preview
        j = client.post(f"/v1/meshes/{mid}/basis", json={"k": 10}, headers=B).json()
        assert wait_job(client, j["id"], B)["status"] == "succeeded"
    assert client.post("/v1/preview", json=b_body, headers=B).status_code == 200


def test_mixing_a_mesh_with_itself_returns_it(client, blobs, worker) -> None:  # noqa: ANN001
    """w_c + w_s = 1 for complementary bands, so mix(X, X) = X (Eq. 12 identity)."""
    b = blobs[0]
    r = client.post("/v1/mixes", json={"content": b["id"], "style": b["id"],
                                       "weights": BLOB_WEIGHTS}, headers=A)
    job = wait_job(client, r.json()["id"], A)
    assert job["status"] == "succeeded", job
    (url,) = job["result"]["members"].values()
    mixed = load_mesh(client.get(url, params={"format": "ply"}, headers=A).content, "ply")
    orig = load_mesh(client.get(f"/v1/meshes/{b['id']}/download", params={"format": "ply"},
                                headers=A).content, "ply")
    np.testing.assert_allclose(mixed.vertices, orig.vertices, atol=1e-5)


def test_user_prototype_set_bases_computed_once(client, blobs, worker) -> None:  # noqa: ANN001
    ids = [b["id"] for b in blobs]
    r = client.post("/v1/prototype-sets", json={"name": "blobs-e2e", "members": ids}, headers=A)
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["job"]["id"], A)
    assert job["status"] == "succeeded", job
    s = client.get("/v1/prototype-sets/blobs-e2e", headers=A).json()
    assert s["basis_status"] == "ready" and s["basis_k"] >= 1
    # a line-up over the set reuses those bases: zero misses in the basis cache
    lj = client.post("/v1/lineups", json={"style": ids[0], "prototype_set": "blobs-e2e",
                                          "weights": {"content_band": [0, 8],
                                                      "style_band": [8, None]}},
                     headers=A).json()
    done = wait_job(client, lj["id"], A)
    assert done["status"] == "succeeded", done
    assert list(done["result"]["members"]) == [m["name"] for m in s["members"]]
    # style (a member too) + 3 prototypes, every basis from the set's job
    assert done["result"]["extra"]["basis_cache"] == {"hits": 4, "misses": 0}


def test_worker_side_input_failure_is_an_input_problem_and_worker_lives(
    client, app, blobs, worker  # noqa: ANN001
) -> None:
    # a mesh whose stored data vanished after upload: the API cannot know, the worker can
    fam = sphere_family(2, seed=77)
    recs = [upload(client, A, obj_bytes(m), f"gone{i}.obj").json() for i, m in enumerate(fam)]
    rec = app.state.ctx.jobs.get_mesh(recs[0]["id"], "tenant-a")
    app.state.ctx.store.delete(rec.key)
    r = client.post("/v1/mixes", json={"content": recs[0]["id"], "style": recs[1]["id"],
                                       "weights": BLOB_WEIGHTS}, headers=A)
    job = wait_job(client, r.json()["id"], A)
    assert job["status"] == "failed"
    err = job["error"]
    assert err["kind"] == "input" and err["code"] == "mesh-missing" and 400 <= err["status"] < 500
    assert worker.poll() is None  # the worker process is alive
    ok = client.post("/v1/mixes", json={"content": blobs[1]["id"], "style": blobs[2]["id"],
                                        "weights": BLOB_WEIGHTS}, headers=A).json()
    assert wait_job(client, ok["id"], A)["status"] == "succeeded"


def test_tenant_isolation_on_every_route(client, app, lineup_job, style_car, blobs) -> None:  # noqa: ANN001
    """Tenant B, with a valid key, tries every /v1 route on tenant A's resources."""
    jid, mid = lineup_job["id"], style_car["id"]
    member = next(iter(lineup_job["result"]["members"]))
    w = {"weights": CAR_WEIGHTS}
    attempts = [
        ("GET", "/v1/meshes/{mesh_id}", f"/v1/meshes/{mid}", None),
        ("DELETE", "/v1/meshes/{mesh_id}", f"/v1/meshes/{mid}", None),
        ("GET", "/v1/meshes/{mesh_id}/download", f"/v1/meshes/{mid}/download", None),
        ("POST", "/v1/meshes/{mesh_id}/basis", f"/v1/meshes/{mid}/basis", {"k": 4}),
        ("POST", "/v1/lineups", "/v1/lineups", {"style": mid, **w}),
        ("POST", "/v1/mixes", "/v1/mixes", {"content": mid, "style": mid, **w}),
        ("POST", "/v1/stylizations", "/v1/stylizations", {"content": mid, "style": "cube"}),
        ("POST", "/v1/prototype-sets", "/v1/prototype-sets", {"name": "steal", "members": [mid]}),
        ("GET", "/v1/prototype-sets/{name}", "/v1/prototype-sets/blobs-e2e", None),
        ("POST", "/v1/preview", "/v1/preview", {"content": mid, "style": mid, **w}),
        ("GET", "/v1/jobs/{job_id}", f"/v1/jobs/{jid}", None),
        ("DELETE", "/v1/jobs/{job_id}", f"/v1/jobs/{jid}", None),
        ("GET", "/v1/jobs/{job_id}/result.glb", f"/v1/jobs/{jid}/result.glb", None),
        ("GET", "/v1/jobs/{job_id}/members/{name}.glb", f"/v1/jobs/{jid}/members/{member}.glb",
         None),
        ("GET", "/v1/jobs/{job_id}/losses.json", f"/v1/jobs/{jid}/losses.json", None),
        ("GET", "/v1/jobs/{job_id}/losses.png", f"/v1/jobs/{jid}/losses.png", None),
    ]
    for method, _, path, body in attempts:
        r = client.request(method, path, json=body, headers=B)
        assert r.status_code == 404, (method, path, r.status_code, r.text)
        assert r.json()["code"].endswith("not-found")
        # and the identical request of A itself is not a 404 (the test would prove nothing)
        if method == "GET":
            ra = client.request(method, path, headers=A)
            # (a line-up has no loss curve: 404 artifact-not-found, but the job is found)
            assert ra.status_code == 200 or ra.json()["code"] == "artifact-not-found", path
    # the listings: nothing of A's shows up for B
    assert jid not in {j["id"] for j in client.get("/v1/jobs", headers=B).json()["items"]}
    assert mid not in {m["id"] for m in client.get("/v1/meshes", params={"builtin": "true"},
                                                   headers=B).json()["items"]}
    assert "blobs-e2e" not in {s["name"] for s in
                               client.get("/v1/prototype-sets", headers=B).json()["items"]}
    # every /v1 route template of the app is covered above or is a listing / creation
    listed = {("GET", "/v1/meshes"), ("POST", "/v1/meshes"), ("GET", "/v1/jobs"),
              ("GET", "/v1/prototype-sets")}
    covered = {(m, t) for m, t, _, _ in attempts} | listed
    routes = {(m, r.path) for r in app.routes if getattr(r, "path", "").startswith("/v1/")
              for m in getattr(r, "methods", ()) if m != "HEAD"}
    assert routes <= covered, routes - covered
    # A's things are all still there
    assert client.get(f"/v1/jobs/{jid}", headers=A).json()["status"] == "succeeded"
    assert client.get(f"/v1/meshes/{mid}", headers=A).status_code == 200


def test_history_and_results_survive_an_api_restart(api_settings, lineup_job) -> None:  # noqa: ANN001
    from redis import Redis

    from service.main import create_app

    fresh = create_app(api_settings, redis=Redis.from_url(api_settings.redis_url))
    with TestClient(fresh) as c:
        got = c.get(f"/v1/jobs/{lineup_job['id']}", headers=A).json()
        assert got["status"] == "succeeded" and got["result"] == lineup_job["result"]
        assert c.get(got["result"]["glb"], headers=A).status_code == 200


def test_stylization_job_gives_glb_and_loss_curve(client, blobs, worker) -> None:  # noqa: ANN001
    from lineup.neural.meshnet import WEIGHTS_DIR, model_card

    try:
        model_card(WEIGHTS_DIR)
    except FileNotFoundError as exc:
        pytest.skip(f"no trained MeshNet weights in the package yet: {exc}")
    from tests.gltf_validator import assert_valid_glb

    r = client.post("/v1/stylizations", json={
        "content": blobs[0]["id"], "style": "cube",
        "overrides": {"iterations": 4, "target_faces": 200}}, headers=A)
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["id"], A, timeout=120)
    assert job["status"] == "succeeded", job
    assert job["params"] == {"style": "cube", "method": "neural",
                             "content_meshes": {blobs[0]["name"]: blobs[0]["id"]},
                             "iterations": 4, "target_faces": 200}
    # the result is on the uploaded mesh's own vertices, with the default preset
    (metrics,) = job["result"]["metrics"].values()
    assert metrics["output_vertices"] == blobs[0]["n_vertices"]
    assert metrics["preset"] == "balanced" and metrics["flipped_faces"] == 0
    assert_valid_glb(client.get(job["result"]["glb"], headers=A).content)
    losses = client.get(job["result"]["losses_json"], headers=A).json()
    (curve,) = losses.values()
    assert [d["iteration"] for d in curve] == list(range(len(curve))) and len(curve) >= 4
    png = client.get(job["result"]["losses_png"], headers=A)
    assert png.headers["content-type"] == "image/png" and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert job["result"]["metrics"]


def test_cancel_a_running_job(client, blobs, worker) -> None:  # noqa: ANN001
    """DELETE while running: the worker stops at its next progress report."""
    r = client.post("/v1/stylizations", json={
        "content": blobs[2]["id"], "style": "octahedron",
        "overrides": {"iterations": 2000, "target_faces": 200}}, headers=A)
    if r.status_code == 503:
        pytest.skip(r.json()["detail"])
    job = r.json()

    def iterating() -> dict[str, Any] | None:  # the optimisation loop is reporting iterations
        cur = client.get(f"/v1/jobs/{job['id']}", headers=A).json()
        assert cur["status"] in ("queued", "running"), cur
        return cur if cur["status"] == "running" and "iteration" in cur["info"] else None

    wait_until(iterating, 60, message="the stylization to report iterations")
    r = client.delete(f"/v1/jobs/{job['id']}", headers=A).json()
    assert r["cancel_requested"] is True and r["status"] == "running"
    done = wait_job(client, job["id"], A, timeout=30)
    assert done["status"] == "canceled", done
    assert done["result"] is None and done["info"]["iteration"] < 2000
    assert client.get(f"/v1/jobs/{job['id']}/result.glb", headers=A).status_code == 409


def _ply_vertices(client: TestClient, url: str, **params: str) -> np.ndarray:
    r = client.get(url, params={"format": "ply", **params}, headers=A)
    assert r.status_code == 200, r.text
    return load_mesh(r.content, "ply").vertices


def test_mean_lineup_is_the_vertex_average(client, blobs, worker) -> None:  # noqa: ANN001
    """The paper's baseline through the whole stack: (V_style + V_prototype) / 2."""
    r = client.post("/v1/lineups", json={"style": blobs[0]["id"], "prototypes": [blobs[1]["id"]],
                                         "method": "mean"}, headers=A)
    job = wait_job(client, r.json()["id"], A)
    assert job["status"] == "succeeded", job
    (url,) = job["result"]["members"].values()
    got = _ply_vertices(client, url)
    v0 = _ply_vertices(client, f"/v1/meshes/{blobs[0]['id']}/download")
    v1 = _ply_vertices(client, f"/v1/meshes/{blobs[1]['id']}/download")
    np.testing.assert_allclose(got, 0.5 * (v0 + v1), atol=1e-6)


def test_mean_mix_is_the_vertex_average(client, blobs, worker) -> None:  # noqa: ANN001
    r = client.post("/v1/mixes", json={"content": blobs[2]["id"], "style": blobs[0]["id"],
                                       "method": "mean"}, headers=A)
    assert r.status_code == 202, r.json()
    job = wait_job(client, r.json()["id"], A)
    assert job["status"] == "succeeded", job
    (url,) = job["result"]["members"].values()
    v2 = _ply_vertices(client, f"/v1/meshes/{blobs[2]['id']}/download")
    v0 = _ply_vertices(client, f"/v1/meshes/{blobs[0]['id']}/download")
    np.testing.assert_allclose(_ply_vertices(client, url), 0.5 * (v2 + v0), atol=1e-6)


def test_a_member_part_reads_back_and_is_gone_with_its_line_up_glb(
    client, app, style_car  # noqa: ANN001
) -> None:
    """A line-up's members are stored as parts of its GLB (lineup.glb_parts): each
    downloads as a GLB whose geometry is that member of the line-up GLB; with the line-up
    GLB gone from the store the member is 410 artifact-expired, never a 500."""
    from lineup.gltf import read_lineup_glb

    r = client.post("/v1/lineups", json={"style": style_car["id"], "weights": {
        **CAR_WEIGHTS, "style_gain": 1.3}}, headers=A)
    done = wait_job(client, r.json()["id"], A)
    assert done["status"] == "succeeded", done
    rec = app.state.ctx.jobs.get(done["id"])
    assert all(k.endswith(".glb.part.json") for k in rec.result["members"].values())
    whole, _ = read_lineup_glb(client.get(done["result"]["glb"], headers=A).content)
    for member in whole:
        got = client.get(done["result"]["members"][member.name], headers=A)
        assert got.status_code == 200, got.text
        np.testing.assert_array_equal(load_mesh(got.content, "glb").vertices,
                                      member.mesh.vertices)
    app.state.ctx.store.delete(rec.result["glb"])
    gone = client.get(next(iter(done["result"]["members"].values())), headers=A)
    assert gone.status_code == 410 and gone.json()["code"] == "artifact-expired", gone.text
