"""Job submission over HTTP without a worker: 202 + Location, checks before queueing,
idempotency, cancel of a queued job, 404 for unknown ids, history across an API restart.

(Jobs here are canceled at the end, so the end-to-end module's worker never spends time
on them; a test that needs its job to *stay* queued submits on ``idle_client``'s
namespace, which no worker serves: with the suite on two xdist workers, another file may
have started the session's worker first.)
"""

from __future__ import annotations

import threading
import uuid
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.main import create_app
from tests.service.helpers import A, B, cancel_queued

CHEAP = {"content_band": [0, 6], "style_band": [6, None]}


@pytest.fixture(scope="module", autouse=True)
def _cancel_leftovers(client: TestClient) -> Iterator[None]:
    yield
    cancel_queued(client)


def _job_count(client: TestClient, h: dict[str, str]) -> int:
    return len(client.get("/v1/jobs", params={"limit": 500}, headers=h).json()["items"])


def test_mix_is_202_with_location_and_a_queued_record(idle_client, idle_blobs) -> None:
    # (the idle namespace: on the session's a worker started by another file would take it)
    client, blobs = idle_client, idle_blobs
    r = client.post("/v1/mixes", json={"content": blobs[0]["id"], "style": blobs[1]["id"],
                                       "weights": CHEAP}, headers=A)
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"] == f"/v1/jobs/{job['id']}"
    assert job["kind"] == "mix" and job["status"] == "queued" and job["progress"] == 0
    assert job["params"]["weights"]["content_band"] == [0, 6]
    assert job["params"]["basis"] == "own"
    got = client.get(r.headers["location"], headers=A).json()
    assert got["id"] == job["id"] and got["created_at"] == job["created_at"]
    assert job["id"] in {j["id"] for j in client.get("/v1/jobs", headers=A).json()["items"]}


@pytest.mark.parametrize("method,basis", [("spectral", "own"), ("spectral-shared", "shared")])
def test_mix_method_maps_to_library_basis(client, blobs, method: str, basis: str) -> None:
    r = client.post("/v1/mixes", json={"content": blobs[0]["id"], "style": blobs[2]["id"],
                                       "weights": CHEAP, "method": method}, headers=A)
    assert r.status_code == 202 and r.json()["params"]["basis"] == basis


def test_lineup_basis_prototype_set_stylization_are_202(client, blobs) -> None:
    ids = [b["id"] for b in blobs]
    posts = [
        ("/v1/lineups", {"style": ids[0], "prototypes": ids[1:], "weights": CHEAP}, "lineup"),
        (f"/v1/meshes/{ids[0]}/basis", {"k": 8}, "basis"),
        ("/v1/prototype-sets", {"name": f"fam-{uuid.uuid4().hex[:6]}", "members": ids},
         "prototype-set"),
    ]
    for path, body, kind in posts:
        r = client.post(path, json=body, headers=A)
        assert r.status_code == 202, (path, r.text)
        job = r.json()["job"] if kind == "prototype-set" else r.json()
        assert job["kind"] == kind
        assert r.headers["location"] == f"/v1/jobs/{job['id']}"


def test_stylization_records_method_preset_and_content_meshes(client, blobs) -> None:
    mid = blobs[0]["id"]
    r = client.post("/v1/stylizations", headers=A, json={
        "content": mid, "style": "cube", "method": "cubic", "overrides": {"cubeness": 0.4}})
    assert r.status_code == 202, r.text
    p = r.json()["params"]
    assert p["method"] == "cubic" and p["cubeness"] == 0.4
    assert p["content_meshes"] == {blobs[0]["name"]: mid}
    # few iterations: the API refuses what its time estimate puts past this test app's
    # short task limit (16 s), and what is checked here is only what the record keeps
    r = client.post("/v1/stylizations", headers=A, json={
        "content": mid, "style": "icosahedron",
        "overrides": {"preset": "paper", "iterations": 20}})
    assert r.status_code == 202, r.text
    assert r.json()["params"]["method"] == "neural" and r.json()["params"]["preset"] == "paper"


def test_prototype_set_record_and_listing(client, blobs) -> None:
    name = f"set-{uuid.uuid4().hex[:6]}"
    r = client.post("/v1/prototype-sets", json={"name": name, "members": [b["id"] for b in blobs]},
                    headers=A)
    assert r.status_code == 202, r.text
    pset = r.json()["prototype_set"]
    assert pset["topology_id"] == blobs[0]["topology_id"]
    assert [m["mesh_id"] for m in pset["members"]] == [b["id"] for b in blobs]
    assert pset["basis_status"] == "queued"
    assert pset["basis_job_id"] == r.json()["job"]["id"]
    names = [s["name"] for s in client.get("/v1/prototype-sets", headers=A).json()["items"]]
    assert names[0] == "builtin" and name in names
    # B sees the built-in set only
    b_names = [s["name"] for s in client.get("/v1/prototype-sets", headers=B).json()["items"]]
    assert "builtin" in b_names and name not in b_names
    assert client.get(f"/v1/prototype-sets/{name}", headers=B).status_code == 404
    # the same name with other members is a conflict (members under their deprecated
    # name meshes: accepted alike)
    r2 = client.post("/v1/prototype-sets", json={"name": name, "meshes": [blobs[0]["id"]]},
                     headers=A)
    assert r2.status_code == 409 and r2.json()["code"] == "prototype-set-exists"


def test_builtin_set_is_there_from_the_first_start(client, builtin_set) -> None:
    from lineup.cars import CAR_TOPOLOGY_ID, prototype_family

    assert builtin_set["builtin"] is True
    assert [m["name"] for m in builtin_set["members"]] == list(prototype_family())
    assert builtin_set["topology_id"] == CAR_TOPOLOGY_ID
    assert builtin_set["basis_status"] in ("queued", "running", "ready")


def test_rejected_requests_leave_no_job_behind(client, blobs) -> None:
    before = _job_count(client, A)
    tet = client.post("/v1/meshes", files={"file": ("t.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n"
                                                     b"v 0 0 1\nf 1 3 2\nf 1 2 4\nf 2 3 4\n"
                                                     b"f 1 4 3\n")}, headers=A).json()["id"]
    bad = [
        ("/v1/mixes", {"content": blobs[0]["id"], "style": tet, "fit": "never"}),
        ("/v1/mixes", {"content": blobs[0]["id"], "style": blobs[1]["id"],
                       "weights": {"style_band": [1000, None]}}),
        # the built-in cars have another topology (with the default "fit": "auto" this
        # would be a fit job: tests/service/test_fit_api.py)
        ("/v1/lineups", {"style": tet, "fit": "never"}),
        ("/v1/lineups", {"style": blobs[0]["id"], "prototypes": [tet], "fit": "never"}),
        (f"/v1/meshes/{tet}/basis", {"k": 5}),
    ]
    for path, body in bad:
        r = client.post(path, json=body, headers=A)
        assert r.status_code == 422, (path, r.text)
    assert _job_count(client, A) == before


def test_topology_mismatch_names_both_ids(client, blobs, builtin_set) -> None:
    r = client.post("/v1/lineups", json={"style": blobs[0]["id"], "fit": "never"}, headers=A)
    p = r.json()
    assert r.status_code == 422 and p["code"] == "topology-mismatch"
    assert blobs[0]["topology_id"] in p["detail"]
    assert builtin_set["topology_id"] in p["detail"]
    assert {p["expected_topology_id"], p["actual_topology_id"]} == {
        blobs[0]["topology_id"], builtin_set["topology_id"]}


def test_idempotency_same_key_same_body_same_job(client, blobs) -> None:
    key = "k-" + uuid.uuid4().hex
    body = {"content": blobs[1]["id"], "style": blobs[2]["id"], "weights": CHEAP}
    r1 = client.post("/v1/mixes", json=body, headers={**A, "Idempotency-Key": key})
    r2 = client.post("/v1/mixes", json=body, headers={**A, "Idempotency-Key": key})
    assert r1.status_code == r2.status_code == 202
    assert r1.json()["id"] == r2.json()["id"]
    assert r2.headers["idempotent-replayed"] == "true"
    assert "idempotent-replayed" not in r1.headers
    # equal after normalisation (defaults spelled out: method spectral, route auto; the
    # route under its deprecated name solver) is the same body
    for spelled in ({"route": "auto"}, {"solver": "auto"}):
        r3 = client.post("/v1/mixes", json={**body, "method": "spectral", **spelled},
                         headers={**A, "Idempotency-Key": key})
        assert r3.json()["id"] == r1.json()["id"]
    # other body -> 422; other route with the same key -> 422 too
    r4 = client.post("/v1/mixes", json={**body, "method": "spectral-shared"},
                     headers={**A, "Idempotency-Key": key})
    assert r4.status_code == 422 and r4.json()["code"] == "idempotency-key-reused"
    r5 = client.post(f"/v1/meshes/{blobs[1]['id']}/basis", json={"k": 4},
                     headers={**A, "Idempotency-Key": key})
    assert r5.status_code == 422
    # keys are per tenant: B's identical key is its own (and A's meshes are 404 to B)
    r6 = client.post("/v1/mixes", json=body, headers={**B, "Idempotency-Key": key})
    assert r6.status_code == 404


def test_idempotency_without_key_makes_two_jobs(client, blobs) -> None:
    body = {"content": blobs[2]["id"], "style": blobs[0]["id"], "weights": CHEAP}
    a = client.post("/v1/mixes", json=body, headers=A).json()["id"]
    b = client.post("/v1/mixes", json=body, headers=A).json()["id"]
    assert a != b  # nothing has succeeded yet, so there is nothing to reuse


def test_idempotency_race_ends_on_one_job(app, blobs) -> None:
    key = "race-" + uuid.uuid4().hex
    body = {"content": blobs[0]["id"], "style": blobs[2]["id"], "weights": CHEAP}
    ids: list[str] = []
    barrier = threading.Barrier(20)
    jobs = app.state.ctx.jobs
    before = {r.id for r in jobs.list("tenant-a", limit=10_000)}

    def go() -> None:
        with TestClient(app) as c:
            barrier.wait()
            r = c.post("/v1/mixes", json=body, headers={**A, "Idempotency-Key": key})
            assert r.status_code == 202, r.text
            ids.append(r.json()["id"])

    threads = [threading.Thread(target=go) for _ in range(20)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(ids) == 20 and len(set(ids)) == 1, ids
    # one record in all: no phantom (canceled) jobs in the tenant's listing (issue 9)
    new = {r.id for r in jobs.list("tenant-a", limit=10_000)} - before
    assert new == set(ids), new


def test_cancel_a_queued_job(idle_client, idle_blobs) -> None:  # noqa: ANN001
    body = {"content": idle_blobs[0]["id"], "style": idle_blobs[1]["id"],
            "weights": {"content_band": [0, 5], "style_band": [5, None]}}
    job = idle_client.post("/v1/mixes", json=body, headers=A).json()
    assert job["status"] == "queued"  # and it stays so: no worker on this namespace
    r = idle_client.delete(f"/v1/jobs/{job['id']}", headers=A)
    assert r.status_code == 200 and r.json()["status"] == "canceled"
    assert r.json()["finished_at"] is not None
    again = idle_client.delete(f"/v1/jobs/{job['id']}", headers=A).json()
    assert again["status"] == "canceled" and again["finished_at"] == r.json()["finished_at"]
    listed = idle_client.get("/v1/jobs", params={"status": "canceled"},
                             headers=A).json()["items"]
    assert job["id"] in {j["id"] for j in listed}
    assert all(j["status"] == "canceled" for j in listed)
    r = idle_client.get(f"/v1/jobs/{job['id']}/result.glb", headers=A)
    assert r.status_code == 409 and r.json()["code"] == "job-has-no-result"


def test_unfinished_job_has_no_result_yet(idle_client, idle_blobs) -> None:  # noqa: ANN001
    body = {"content": idle_blobs[1]["id"], "style": idle_blobs[0]["id"],
            "weights": {"content_band": [0, 7], "style_band": [7, None]}}
    job = idle_client.post("/v1/mixes", json=body, headers=A).json()
    for path in ("result.glb", "members/mix.glb", "losses.json", "losses.png"):
        r = idle_client.get(f"/v1/jobs/{job['id']}/{path}", headers=A)
        assert r.status_code == 409 and r.json()["code"] == "job-not-finished", path


@pytest.mark.parametrize("sub", ["", "/result.glb", "/members/x.glb", "/losses.json",
                                 "/losses.png"])
def test_unknown_job_is_404_never_pending(client, sub: str) -> None:
    r = client.get(f"/v1/jobs/j_{uuid.uuid4().hex[:24]}{sub}", headers=A)
    assert r.status_code == 404 and r.json()["code"] == "job-not-found"
    r = client.delete(f"/v1/jobs/j_{uuid.uuid4().hex[:24]}", headers=A)
    assert r.status_code == 404


def test_job_list_filters_and_pages(client) -> None:
    all_jobs = client.get("/v1/jobs", params={"limit": 500}, headers=A).json()["items"]
    assert len(all_jobs) >= 3
    created = [j["created_at"] for j in all_jobs]
    assert created == sorted(created, reverse=True)  # newest first
    page = client.get("/v1/jobs", params={"limit": 2, "offset": 1}, headers=A).json()["items"]
    assert [j["id"] for j in page] == [j["id"] for j in all_jobs[1:3]]
    mixes = client.get("/v1/jobs", params={"kind": "mix"}, headers=A).json()["items"]
    assert mixes and all(j["kind"] == "mix" for j in mixes)


def test_history_survives_an_api_restart(api_settings, client, blobs) -> None:
    job = client.post("/v1/mixes", json={"content": blobs[2]["id"], "style": blobs[1]["id"],
                                         "weights": CHEAP}, headers=A).json()
    before = client.get("/v1/jobs", params={"limit": 500}, headers=A).json()["items"]
    # a brand-new app (new process state, new Redis connection pool)
    from redis import Redis

    fresh = create_app(api_settings, redis=Redis.from_url(api_settings.redis_url))
    with TestClient(fresh) as c2:
        got = c2.get(f"/v1/jobs/{job['id']}", headers=A)
        assert got.status_code == 200 and got.json()["params"] == job["params"]
        after = c2.get("/v1/jobs", params={"limit": 500}, headers=A).json()["items"]
        assert [j["id"] for j in after] == [j["id"] for j in before]
        assert c2.get(f"/v1/meshes/{blobs[0]['id']}", headers=A).json() == blobs[0]


def test_problem_of_a_failed_job_is_shown(client, app, blobs) -> None:
    """A failure recorded by a worker appears as problem details with its kind."""
    from jobs.problems import problem

    jobs = app.state.ctx.jobs
    job = client.post("/v1/mixes", json={"content": blobs[0]["id"], "style": blobs[1]["id"],
                                         "weights": {"content_band": [0, 3],
                                                     "style_band": [3, None]}},
                      headers=A).json()
    jobs.mark_failed(job["id"], problem("invalid-band", "Bad band", 422, "the band is bad",
                                        "input"))
    body = client.get(f"/v1/jobs/{job['id']}", headers=A).json()
    assert body["status"] == "failed"
    err: dict[str, Any] = body["error"]
    assert err["kind"] == "input" and err["code"] == "invalid-band" and err["status"] == 422
    assert err["detail"] == "the band is bad"


def test_a_set_survives_deleting_a_member_meshs_record(client) -> None:
    from tests.service.helpers import obj_bytes, sphere_family, upload

    fam = sphere_family(2, seed=303)
    ids = [upload(client, A, obj_bytes(m), f"del{i}.obj").json()["id"] for i, m in enumerate(fam)]
    name = f"del-{uuid.uuid4().hex[:6]}"
    assert client.post("/v1/prototype-sets", json={"name": name, "members": ids},
                       headers=A).status_code == 202
    assert client.delete(f"/v1/meshes/{ids[1]}", headers=A).status_code == 204
    r = client.post("/v1/lineups", json={"style": ids[0], "prototype_set": name,
                                         "weights": CHEAP}, headers=A)
    assert r.status_code == 202, r.text
    assert r.json()["params"]["prototype_meshes"] == {"del0": ids[0], "del1": ids[1]}


def test_mean_lineup_does_not_check_bands(client) -> None:
    """The vertex average needs no spectrum: default bands on a 4-vertex mesh are fine."""
    from tests.service.helpers import tetra_obj, upload

    tid = upload(client, A, tetra_obj(), "tet.obj").json()["id"]
    r = client.post("/v1/lineups", json={"style": tid, "prototypes": [tid], "method": "mean"},
                    headers=A)
    assert r.status_code == 202, r.text
    r = client.post("/v1/lineups", json={"style": tid, "prototypes": [tid]}, headers=A)
    assert r.status_code == 422 and r.json()["code"] == "invalid-band"
