"""The computation cache's look-up and the bases a tenant prepared: both per tenant."""

from __future__ import annotations

import pytest

from jobs.store import JobStore
from tests.jobs.store.conftest import NewJob

pytestmark = pytest.mark.integration


def test_cache_lookup_is_tenant_scoped(jobs: JobStore, new_job: NewJob) -> None:
    rec = jobs.create(new_job("tenant-c", cache_key="ck-1"))
    assert jobs.find_cached("ck-1", "tenant-c") is None  # not succeeded yet
    jobs.mark_running(rec.id)
    jobs.mark_succeeded(rec.id, {"glb": "g"})
    assert jobs.find_cached("ck-1", "tenant-c").id == rec.id  # type: ignore[union-attr]
    assert jobs.find_cached("ck-1", "tenant-d") is None


def test_prepared_bases_are_per_tenant(jobs: JobStore) -> None:
    jobs.mark_prepared("tenant-e", ["meshes/a.npz", None])  # type: ignore[list-item]
    assert jobs.is_prepared("tenant-e", "meshes/a.npz")
    assert not jobs.is_prepared("tenant-f", "meshes/a.npz")
