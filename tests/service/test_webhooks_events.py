"""Webhooks and live events end to end: the real app, a real worker, loopback receivers.

Signatures are verified with the ``standardwebhooks`` reference library; the payload's
``data`` must be exactly what ``GET /v1/jobs/{id}`` shows.
"""

from __future__ import annotations

import json
import subprocess
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from jobs.config import Settings
from service.main import create_app
from tests.jobs.receiver import Receiver
from tests.queue_fixtures import WorkerPool, make_settings, purge
from tests.service.helpers import A, B, obj_bytes, sphere_family, upload
from tests.waiting import wait_until

standardwebhooks = pytest.importorskip("standardwebhooks")
pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def settings(redis_up: None, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Settings]:
    s = make_settings(tmp_path_factory.mktemp("wh-store"), api=True, register_builtin=False,
                      webhook_allowed_networks="127.0.0.0/8",
                      webhook_retry_schedule="0.5,0.5,1", webhook_timeout=2.0)
    yield s
    purge(s)


@pytest.fixture(scope="module")
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        yield c


@pytest.fixture(scope="module")
def worker(pool: WorkerPool, settings: Settings) -> Iterator[subprocess.Popen[bytes]]:
    p = pool.start(settings)
    yield p
    pool.stop(p)


@pytest.fixture()
def receiver() -> Iterator[Receiver]:
    r = Receiver()
    yield r
    r.close()


@pytest.fixture(scope="module")
def mesh(client: TestClient) -> dict[str, Any]:
    m = sphere_family(1)[0]
    r = upload(client, A, obj_bytes(m), "sphere.obj")
    assert r.status_code in (200, 201), r.text
    return r.json()


@pytest.mark.parametrize(("url", "code"), [
    ("http://10.0.0.1/hook", "webhook-destination-refused"),
    ("http://8.8.8.8/hook", "webhook-destination-refused"),  # not in 127.0.0.0/8
    ("http://169.254.169.254/", "webhook-destination-refused"),
    ("ftp://127.0.0.1/hook", "webhook-url-scheme"),
    ("gopher://127.0.0.1:70/", "webhook-url-scheme"),
    ("http://127.0.0.1/" + "x" * 10_240, "webhook-url-too-long"),
    ("http://user:pw@127.0.0.1/", "invalid-webhook-url"),
])
def test_bad_destinations_are_422(client: TestClient, mesh: dict, url: str, code: str) -> None:
    r = client.post("/v1/webhooks", headers=A, json={"url": url})
    assert r.status_code == 422 and r.json()["code"] == code, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    # the same check for a job's one-off callback (nothing is queued)
    r = client.post(f"/v1/meshes/{mesh['id']}/basis", headers=A,
                    json={"k": 8, "callback_url": url})
    assert r.status_code == 422 and r.json()["code"] == code, r.text


def test_webhook_crud_and_tenancy(client: TestClient, receiver: Receiver) -> None:
    r = client.post("/v1/webhooks", headers=A,
                    json={"url": receiver.url + "/crud", "events": ["job.failed"]})
    assert r.status_code == 201, r.text
    hook = r.json()
    assert hook["secret"].startswith("whsec_") and hook["events"] == ["job.failed"]
    assert client.get(f"/v1/webhooks/{hook['id']}", headers=A).json()["secret"] is None
    assert hook["id"] in {w["id"] for w in client.get("/v1/webhooks", headers=A).json()["items"]}
    assert client.get(f"/v1/webhooks/{hook['id']}", headers=B).status_code == 404
    assert client.delete(f"/v1/webhooks/{hook['id']}", headers=B).status_code == 404
    r = client.post("/v1/webhooks", headers=A, json={"url": receiver.url, "events": ["job.x"]})
    assert r.status_code == 422
    assert client.delete(f"/v1/webhooks/{hook['id']}", headers=A).status_code == 204
    assert client.get(f"/v1/webhooks/{hook['id']}", headers=A).status_code == 404


def _events(client: TestClient, job_id: str, last_id: str | None = None) -> list[tuple]:
    headers = dict(A)
    if last_id:
        headers["Last-Event-ID"] = last_id
    out, cur = [], {}
    with client.stream("GET", f"/v1/jobs/{job_id}/events", headers=headers) as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith(
            "text/event-stream")
        for line in r.iter_lines():
            if line == "":
                if "data" in cur:
                    out.append((cur.get("id"), cur.get("event"), json.loads(cur["data"])))
                cur = {}
            elif not line.startswith(":"):
                k, _, v = line.partition(": ")
                cur[k] = v
    return out


def test_a_job_notifies_its_webhook_and_callback_and_streams_events(
    client: TestClient, worker: subprocess.Popen, receiver: Receiver, mesh: dict
) -> None:
    hook = client.post("/v1/webhooks", headers=A,
                       json={"url": receiver.url + "/hook"}).json()
    progress_hook = client.post("/v1/webhooks", headers=A, json={
        "url": receiver.url + "/progress", "events": ["job.progress"]}).json()
    r = client.post(f"/v1/meshes/{mesh['id']}/basis", headers=A,
                    json={"k": 30, "callback_url": receiver.url + "/callback"})
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["callback_url"] == receiver.url + "/callback"
    assert job["callback_secret"].startswith("whsec_")
    assert job["estimated_seconds"] > 0
    # the session's worker may have claimed it already when the 202 is written
    assert job["status"] == "running" or (job["status"] == "queued"
                                          and job["queue_position"] == 0), job
    events = _events(client, job["id"])  # follows the job until it ends
    (hooked,) = receiver.wait_for("/hook", timeout=30)
    (called,) = receiver.wait_for("/callback", timeout=30)
    final = client.get(f"/v1/jobs/{job['id']}", headers=A).json()
    assert final["status"] == "succeeded" and final["callback_secret"] is None

    # the SSE stream: a snapshot, then the record's changes in order, closed at the end
    names = [e[1] for e in events]
    assert names[0] == "snapshot" and events[-1][2]["status"] == "succeeded"
    assert "status" in names and ("progress" in names or "stage" in names)
    ids = [tuple(map(int, e[0].split("-"))) for e in events[1:]]
    assert ids == sorted(ids) and len(set(ids)) == len(ids)
    progress = [e[2]["progress"] for e in events]
    assert progress == sorted(progress)
    # resuming after the third event gives exactly the rest
    assert _events(client, job["id"], last_id=events[2][0]) == events[3:]

    # webhook and callback: signed by their secrets, data = GET /v1/jobs/{id}
    for got, secret in ((hooked, hook["secret"]), (called, job["callback_secret"])):
        payload = standardwebhooks.Webhook(secret).verify(got.body, got.headers)
        assert payload["type"] == "job.succeeded" and payload["data"] == final
    with pytest.raises(standardwebhooks.WebhookVerificationError):
        standardwebhooks.Webhook(hook["secret"]).verify(called.body, called.headers)
    prog = receiver.wait_for("/progress", timeout=10)
    assert {json.loads(p.body)["type"] for p in prog} == {"job.progress"}
    assert not receiver.on("/progress-none")

    # the delivery log, and a redelivery with the same message id
    (d,) = client.get(f"/v1/webhooks/{hook['id']}/deliveries", headers=A).json()["items"]
    assert d["status"] == "delivered" and d["attempts"] == 1 and d["job_id"] == job["id"]
    assert d["id"] == hooked.headers["webhook-id"] and d["latency_s"] > 0
    r = client.post(f"/v1/webhooks/{hook['id']}/deliveries/{d['id']}/redeliver", headers=A)
    assert r.status_code == 202
    again = receiver.wait_for("/hook", 2, timeout=30)[1]
    assert again.headers["webhook-id"] == d["id"]
    assert client.post(f"/v1/webhooks/{progress_hook['id']}/deliveries/{d['id']}/redeliver",
                       headers=A).status_code == 404


def test_a_failing_receiver_is_retried_and_never_blocks_jobs(
    client: TestClient, worker: subprocess.Popen, receiver: Receiver, mesh: dict
) -> None:
    receiver.behave = lambda path, n: (500, 0.0, {}) if path == "/down" else (
        (200, 5.0, {}) if path == "/hang" else (204, 0.0, {}))
    down = client.post("/v1/webhooks", headers=A, json={"url": receiver.url + "/down"}).json()
    client.post("/v1/webhooks", headers=A, json={"url": receiver.url + "/hang"})
    ids = [client.post(f"/v1/meshes/{mesh['id']}/basis", headers=A, json={"k": k}).json()["id"]
           for k in (10, 11, 12)]
    for jid in ids:
        wait_until(lambda jid=jid: client.get(f"/v1/jobs/{jid}", headers=A).json()["status"]
                   == "succeeded", 60, message=f"job {jid} to succeed")
    # the jobs are done while their hanging notifications are still being retried
    # (each /hang attempt times out after 2 s, four attempts): jobs never wait for them
    hang = next(w for w in client.get("/v1/webhooks", headers=A).json()["items"]
                if w["url"].endswith("/hang"))
    states = [x["status"] for x in client.get(
        f"/v1/webhooks/{hang['id']}/deliveries", headers=A).json()["items"]]
    assert "pending" in states, states
    got = receiver.wait_for("/down", 3 * 4, timeout=30)  # 1 try + 3 retries per job
    assert len({g.headers["webhook-id"] for g in got}) == 3
    seen: list[dict[str, Any]] = []

    def three_failed() -> list[dict[str, Any]]:
        seen[:] = client.get(f"/v1/webhooks/{down['id']}/deliveries", headers=A).json()["items"]
        return seen if len(seen) == 3 and all(i["status"] == "failed" for i in seen) else []

    items = wait_until(three_failed, 20, interval=0.1,
                       message=lambda: f"the three /down deliveries to end failed: {seen}")
    assert all(i["attempts"] == 4 and i["log"][-1]["status_code"] == 500 for i in items)
