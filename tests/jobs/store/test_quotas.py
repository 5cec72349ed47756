"""A tenant's usage: active jobs and their estimates, ghosts pruned."""

from __future__ import annotations

import pytest

from jobs.store import JobRecord, JobStatus, JobStore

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


def test_a_running_job_is_charged_what_it_has_taken_once_past_its_estimate(
    jobs: JobStore,
) -> None:
    """The charge settles with the actual: a job estimated at 2 s that has run 100 s
    counts 100 s (started_at set 100 s back), one still inside its estimate counts it."""
    from datetime import timedelta

    from jobs.store.models import utcnow

    tenant = "t-settle"
    late = jobs.create(JobRecord(tenant=tenant, kind="sleep", estimate_s=2.0))
    early = jobs.create(JobRecord(tenant=tenant, kind="sleep", estimate_s=50.0))
    for rec, ago in ((late, 100.0), (early, 10.0)):
        def run(r: JobRecord, ago: float = ago) -> None:
            r.status = JobStatus.running
            r.started_at = utcnow() - timedelta(seconds=ago)

        jobs.update(rec.id, run)
    count, seconds = jobs.tenant_usage(tenant)
    assert count == 2 and seconds == pytest.approx(100.0 + 50.0, abs=1.0)
    # at its end the job's charge is gone: what it took is settled, not carried on
    jobs.mark_succeeded(late.id, {})
    assert jobs.tenant_usage(tenant)[0] == 1
    assert jobs.tenant_usage(tenant)[1] == pytest.approx(50.0, abs=1.0)
