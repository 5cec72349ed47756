"""After Redis loses its data every resource kind says so (issue 20, item 8).

A running app on a real Redis; the namespace's keys are dropped under it (what a
Redis restarted without persistence looks like to this namespace). Then a mesh whose
blob is still in the artifact store is re-indexed (200, in the list again, charged to
the tenant's storage again), one whose blob is gone too is 410 ``mesh-lost``, a
prototype set is 410 ``prototype-set-lost``, a webhook 410 ``webhook-lost``; lists say
``Lineup-Data-Lost-At``. Ids that never existed, deleted resources and other tenants'
ids stay 404: the witnesses are per tenant, so no cross-tenant oracle appears.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from redis import Redis

from jobs.store import JobStore
from service.main import create_app
from tests.queue_fixtures import REDIS_URL, make_settings, redis_reachable
from tests.service.helpers import A, B, obj_bytes, sphere_family, upload

pytestmark = pytest.mark.integration

FAMILY = sphere_family(4, subdivisions=1)


@pytest.fixture()
def app_and_jobs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, JobStore]]:
    if not redis_reachable():
        pytest.skip(f"no Redis at {REDIS_URL}")
    s = make_settings(tmp_path_factory.mktemp("loss"), api=True, register_builtin=False,
                          webhook_allowed_networks="127.0.0.0/8")
    jobs = JobStore(Redis.from_url(REDIS_URL), s.namespace)
    with TestClient(create_app(s), raise_server_exceptions=False) as c:
        yield c, jobs
    jobs.purge_namespace()


def _mesh(client: TestClient, i: int) -> str:
    r = upload(client, A, obj_bytes(FAMILY[i]), f"s{i}.obj")
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def test_every_kind_answers_410_or_comes_back(app_and_jobs: tuple[TestClient, JobStore]) -> None:
    client, jobs = app_and_jobs
    kept, blobless, deleted, member = (_mesh(client, i) for i in range(4))
    r = client.post("/v1/prototype-sets", headers=A,
                    json={"name": "fam", "members": [kept, member]})
    assert r.status_code == 202, r.text
    r = client.post("/v1/webhooks", headers=A, json={"url": "http://127.0.0.1:9/hook"})
    assert r.status_code == 201, r.text
    hook = r.json()["id"]
    assert client.delete(f"/v1/meshes/{deleted}", headers=A).status_code == 204
    # a list looks at the epoch (the reaper does too), so the loss can be noticed later
    before = client.get("/v1/meshes", headers=A)
    assert before.status_code == 200 and "Lineup-Data-Lost-At" not in before.headers
    used_before = jobs.storage_usage("tenant-a")
    ctx = client.app.state.ctx  # type: ignore[attr-defined]
    ctx.store.delete(jobs.get_mesh(blobless, "tenant-a").key)  # its blob lost too

    jobs.purge_namespace()  # Redis comes back empty

    got = client.get(f"/v1/meshes/{kept}", headers=A)
    assert got.status_code == 200 and got.json()["id"] == kept, got.text
    lost = client.get(f"/v1/meshes/{blobless}", headers=A)
    assert lost.status_code == 410 and lost.json()["code"] == "mesh-lost", lost.text
    assert "lost its data" in lost.json()["detail"] and lost.json()["data_lost_at"]
    assert client.get(f"/v1/meshes/{deleted}", headers=A).status_code == 404
    r = client.get("/v1/prototype-sets/fam", headers=A)
    assert r.status_code == 410 and r.json()["code"] == "prototype-set-lost", r.text
    r = client.get(f"/v1/webhooks/{hook}", headers=A)
    assert r.status_code == 410 and r.json()["code"] == "webhook-lost", r.text
    # the list re-indexes every mesh whose blob survived, and says why others are missing
    listed = client.get("/v1/meshes", headers=A)
    assert listed.status_code == 200 and listed.headers.get("Lineup-Data-Lost-At")
    ids = {m["id"] for m in listed.json()["items"]}
    assert {kept, member} <= ids and not {blobless, deleted} & ids
    # charged again: the two survivors of the three meshes charged before the loss
    used_bytes, used_meshes = jobs.storage_usage("tenant-a")
    assert used_meshes == 2 and used_bytes < used_before[0]
    for path in ("/v1/prototype-sets", "/v1/webhooks", "/v1/jobs"):
        assert client.get(path, headers=A).headers.get("Lineup-Data-Lost-At"), path
    # never existed, or another tenant's: 404 as before, nothing to tell them apart
    for who, path, code in [
        (A, "/v1/meshes/" + "0" * 32, "mesh-not-found"),
        (B, f"/v1/meshes/{kept}", "mesh-not-found"),
        (B, f"/v1/meshes/{blobless}", "mesh-not-found"),
        (B, "/v1/prototype-sets/fam", "prototype-set-not-found"),
        (B, f"/v1/webhooks/{hook}", "webhook-not-found"),
        (A, "/v1/webhooks/wh_nope", "webhook-not-found"),
    ]:
        r = client.get(path, headers=who)
        assert r.status_code == 404 and r.json()["code"] == code, (path, r.text)
    # created again after the loss: a normal resource (and a later delete forgets it)
    r = client.post("/v1/prototype-sets", headers=A,
                    json={"name": "fam", "members": [kept, member]})
    assert r.status_code == 202, r.text
    assert client.get("/v1/prototype-sets/fam", headers=A).status_code == 200
    assert client.delete(f"/v1/webhooks/{hook}", headers=A).status_code == 410
