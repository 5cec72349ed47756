"""``/metrics`` behind its own token (issue 20, item 8): without the token configured
it shows totals only (no tenant label anywhere); with it, a scrape needs the token
(an API key is not one) and gets the per-tenant families."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from redis import Redis

from jobs.store import JobRecord, JobStore
from service.main import create_app
from tests.queue_fixtures import REDIS_URL, make_settings, redis_reachable
from tests.service.helpers import A, obj_bytes, sphere_family, upload

pytestmark = pytest.mark.integration


def _app(tmp_path: Path, token: str) -> tuple[TestClient, JobStore]:
    if not redis_reachable():
        pytest.skip(f"no Redis at {REDIS_URL}")
    s = make_settings(tmp_path, api=True, register_builtin=False, api_reaper=False,
                          metrics_token=token)
    store = JobStore(Redis.from_url(REDIS_URL), s.namespace)
    store.create(JobRecord(tenant="tenant-a", kind="mix"))
    return TestClient(create_app(s), raise_server_exceptions=False), store


def test_no_token_configured_totals_only(tmp_path: Path) -> None:
    c, store = _app(tmp_path, "")
    try:
        with c:
            assert upload(c, A, obj_bytes(sphere_family(1)[0]), "s.obj").status_code == 201
            r = c.get("/metrics")
            assert r.status_code == 200
            assert 'lineup_jobs{state="queued"} 1.0' in r.text
            assert "tenant" not in r.text
    finally:
        store.purge_namespace()


def test_token_required_and_per_tenant_families(tmp_path: Path) -> None:
    c, store = _app(tmp_path, "metrics-secret-0123")
    try:
        with c:
            assert upload(c, A, obj_bytes(sphere_family(1)[0]), "s.obj").status_code == 201
            for headers in ({}, A, {"Authorization": "Bearer wrong"}):
                r = c.get("/metrics", headers=headers)
                assert r.status_code == 401, r.text
                assert r.headers["content-type"].startswith("application/problem+json")
                assert r.json()["code"] == "metrics-token-required"
            r = c.get("/metrics", headers={"Authorization": "Bearer metrics-secret-0123"})
            assert r.status_code == 200
            assert 'lineup_tenant_active_jobs{tenant="tenant-a"} 1.0' in r.text
            assert 'lineup_tenant_meshes{tenant="tenant-a"} 1.0' in r.text
            assert 'lineup_tenant_stored_bytes{tenant="tenant-a"}' in r.text
    finally:
        store.purge_namespace()
