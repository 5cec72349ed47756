"""The Prometheus exposition of the Redis-held counters (what /metrics serves)."""

from __future__ import annotations

from datetime import timedelta

import pytest
from prometheus_client.parser import text_string_to_metric_families

from jobs import metrics
from jobs.config import Settings
from jobs.store import JobRecord, JobStatus, JobStore, utcnow

pytestmark = pytest.mark.integration


def _samples(store: JobStore) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    text = metrics.render_metrics(store)[0].decode()
    return {
        (s.name, tuple(sorted(s.labels.items()))): s.value
        for fam in text_string_to_metric_families(text) for s in fam.samples
    }


def test_counts_states_and_a_known_duration(jobs: JobStore, wsettings: Settings) -> None:
    store = JobStore(jobs.r, wsettings.namespace + "-metrics")
    try:
        a = store.create(JobRecord(tenant="t", kind="mix"))
        b = store.create(JobRecord(tenant="t", kind="mix"))
        store.create(JobRecord(tenant="t", kind="lineup"))
        store.mark_running(b.id)
        # a job that ran exactly 3 s: in the 5 s bucket, not in the 2 s one
        t0 = utcnow()
        store.update(a.id, lambda r: setattr(r, "started_at", t0))

        def finish(r: JobRecord) -> None:
            r.status, r.finished_at = JobStatus.succeeded, t0 + timedelta(seconds=3)

        store.update(a.id, finish)
        store.incr_counter(metrics.CACHE_HITS, "mix", 2)
        got = _samples(store)
        assert got[("lineup_jobs", (("state", "queued"),))] == 1  # the lineup
        assert got[("lineup_jobs", (("state", "running"),))] == 1  # b
        assert got[("lineup_jobs_created_total", (("kind", "mix"),))] == 2
        assert got[("lineup_jobs_finished_total", (("kind", "mix"), ("status", "succeeded")))] == 1
        h = "lineup_job_duration_seconds_bucket"
        assert got[(h, (("kind", "mix"), ("le", "2.0")))] == 0
        assert got[(h, (("kind", "mix"), ("le", "5.0")))] == 1
        assert got[(h, (("kind", "mix"), ("le", "+Inf")))] == 1
        assert got[("lineup_job_duration_seconds_sum", (("kind", "mix"),))] == pytest.approx(3.0)
        assert got[("lineup_cache_hits_total", (("kind", "mix"),))] == 2
    finally:
        store.purge_namespace()
