"""A tenant's usage: active jobs and their estimates, ghosts pruned."""

from __future__ import annotations

import pytest

from jobs.store import JobRecord, JobStore

pytestmark = pytest.mark.integration


def test_tenant_usage_counts_active_jobs_and_their_estimates(jobs: JobStore) -> None:
    tenant = "t-usage"
    a = jobs.create(JobRecord(tenant=tenant, kind="sleep", estimate_s=2.5))
    jobs.create(JobRecord(tenant=tenant, kind="sleep", estimate_s=4.0))
    jobs.create(JobRecord(tenant=tenant, kind="sleep"))  # no estimate: counts 0 s
    assert jobs.tenant_usage(tenant) == (3, 6.5)
    jobs.request_cancel(a.id, tenant)  # a queued job ends at once and frees its share
    assert jobs.tenant_usage(tenant) == (2, 4.0)
    # an entry whose record vanished by another path (a lost key) is pruned, not counted
    ghost = jobs.create(JobRecord(tenant=tenant, kind="sleep", estimate_s=100.0))
    jobs.r.delete(jobs.keys.job(ghost.id))
    assert jobs.tenant_usage(tenant) == (2, 4.0)
    assert ghost.id.encode() not in jobs.r.zrange(jobs.keys.active(tenant), 0, -1)
