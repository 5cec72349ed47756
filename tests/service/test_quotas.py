"""Per-tenant quotas: queued + running jobs and their estimated compute (429 + Retry-After).

An app of its own on a namespace no worker listens to, so every accepted job stays
queued and counts against its tenant until the test cancels it.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.main import create_app
from tests.queue_fixtures import make_settings, purge
from tests.service.helpers import A, B, obj_bytes, sphere_family, upload

pytestmark = pytest.mark.integration

LIMIT = 2


@pytest.fixture(scope="module")
def quota_client(redis_up: None, tmp_path_factory: pytest.TempPathFactory
                 ) -> Iterator[TestClient]:
    s = make_settings(tmp_path_factory.mktemp("quota-store"), api=True, register_builtin=False,
                      tenant_max_active_jobs=LIMIT)
    with TestClient(create_app(s), raise_server_exceptions=False) as c:
        yield c
    purge(s)


def _mesh_ids(client: TestClient, headers: dict[str, str]) -> list[str]:
    ids = []
    for m in sphere_family(3):
        r = upload(client, headers, obj_bytes(m), f"{m.name}.obj")
        assert r.status_code in (200, 201), r.text
        ids.append(r.json()["id"])
    return ids


def _basis(client: TestClient, headers: dict[str, str], mesh_id: str, k: int) -> Any:
    return client.post(f"/v1/meshes/{mesh_id}/basis", json={"k": k}, headers=headers)


def test_active_jobs_quota_is_a_429_that_frees_up(quota_client: TestClient) -> None:
    ids = _mesh_ids(quota_client, A)
    accepted = [_basis(quota_client, A, ids[0], k) for k in (5, 6)]
    assert [r.status_code for r in accepted] == [202, 202]
    refused = _basis(quota_client, A, ids[0], 7)
    assert refused.status_code == 429
    assert refused.headers["content-type"].startswith("application/problem+json")
    assert int(refused.headers["Retry-After"]) > 0
    body = refused.json()
    assert body["code"] == "quota-exceeded"
    assert body["active_jobs"] == LIMIT and body["limit"] == LIMIT
    assert f"limit is {LIMIT}" in body["detail"]
    # another tenant is not held back by tenant A's jobs
    ids_b = _mesh_ids(quota_client, B)
    assert _basis(quota_client, B, ids_b[0], 5).status_code == 202
    # a canceled (terminal) job no longer counts
    job_id = accepted[0].json()["id"]
    assert quota_client.delete(f"/v1/jobs/{job_id}", headers=A).status_code in (200, 202)
    assert _basis(quota_client, A, ids[0], 7).status_code == 202


def test_compute_quota_names_the_estimate(redis_up: None,
                                          tmp_path_factory: pytest.TempPathFactory) -> None:
    # a budget below any real estimate: the first job that carries one is refused
    s = make_settings(tmp_path_factory.mktemp("quota-compute"), api=True, register_builtin=False,
                      tenant_max_active_compute_seconds=1e-6)
    try:
        with TestClient(create_app(s), raise_server_exceptions=False) as c:
            ids = _mesh_ids(c, A)
            r = _basis(c, A, ids[0], 5)
            assert r.status_code == 429, r.text
            body = r.json()
            assert body["code"] == "quota-exceeded"
            assert body["job_estimated_seconds"] > 0
            assert body["limit_seconds"] == pytest.approx(1e-6)
            # nothing was stored for the refused request
            assert c.get("/v1/jobs", headers=A).json()["items"] == []
    finally:
        purge(s)


def test_a_prototype_set_past_the_quota_is_a_429_and_leaves_no_set(
        redis_up: None, tmp_path_factory: pytest.TempPathFactory) -> None:
    """A set's basis job is charged like any job (issue 20): past the compute quota the
    create is a 429 and nothing of it stays -- no set stuck at ``queued`` with no job."""
    s = make_settings(tmp_path_factory.mktemp("quota-set"), api=True, register_builtin=False,
                      tenant_max_active_compute_seconds=1e-6)
    try:
        with TestClient(create_app(s), raise_server_exceptions=False) as c:
            ids = _mesh_ids(c, A)
            r = c.post("/v1/prototype-sets", json={"name": "over", "members": ids}, headers=A)
            assert r.status_code == 429, r.text
            assert r.json()["code"] == "quota-exceeded"
            assert c.get("/v1/prototype-sets/over", headers=A).status_code == 404
            assert [p["name"] for p in c.get("/v1/prototype-sets", headers=A).json()["items"]
                    ] == []
            assert c.get("/v1/jobs", headers=A).json()["items"] == []
    finally:
        purge(s)
