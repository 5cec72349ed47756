"""Fair scheduling across tenants (issue 20, item 5): per-tenant pending sets and a
dispatcher that keeps only the live workers' processes' worth of jobs in Celery's
queue, the tenant with the fewest in flight first (jobs.store.fair).

Against the real Redis: the dispatcher's order, truthful ``queue_position`` per
tenant, cancel, and what a process that dies at any point leaves (nothing lost,
nothing run twice). Against real ``celery worker`` processes with the ``sleep`` kind:
tenant b's first job starts after at most the jobs that were in flight when it was
submitted, however long tenant a's backlog; a SIGKILLed worker under a backlog loses
no job and runs none twice.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest

from jobs import reaper
from jobs.config import Settings
from jobs.dispatch import dispatch_ready, submit
from jobs.runtime import get_job_store
from jobs.store import JobRecord, JobStatus, JobStore, wait_for
from tests.jobs.liveness_helpers import backdate
from tests.queue_fixtures import WorkerPool, make_settings, purge, wait_running
from tests.waiting import wait_until

pytestmark = pytest.mark.integration

LANE = "spectral"  # the sleep kind's lane


def _job(jobs: JobStore, s: Settings, tenant: str, **params: object) -> JobRecord:
    return submit(jobs, JobRecord(tenant=tenant, kind="sleep", params=params), s, use_cache=False)


def _finish(jobs: JobStore, job_id: str) -> None:
    """What a worker does to a job, without a worker: claim it, end it."""
    got = jobs.claim_job(job_id, "test:1", 5.0, lambda _: False)
    assert got.outcome == "claimed", got
    jobs.mark_succeeded(job_id, {"slept": 0.0}, attempt=got.attempt)


@pytest.fixture()
def fair(redis_up: None, tmp_path: Path) -> Iterator[tuple[Settings, JobStore]]:
    """A namespace no worker serves, with a dispatch window of 2 processes (as if one
    worker of concurrency 2 had published its slots)."""
    s = make_settings(tmp_path, "-fair")
    assert s.scheduling == "fair"
    jobs = get_job_store(s)
    jobs.publish_slots(LANE, "w1@test", 2, 600)
    yield s, jobs
    purge(s)


def test_the_dispatcher_serves_the_tenant_with_fewest_in_flight(
    fair: tuple[Settings, JobStore]
) -> None:
    s, jobs = fair
    a = [_job(jobs, s, "a", n=i) for i in range(10)]
    # the window (2 processes) holds a's first two; the rest wait in a's pending set
    assert set(jobs.in_flight(LANE)) == {a[0].id, a[1].id}
    assert [jobs.queue_position(jobs.get(r.id)) for r in a] == list(range(10))
    b = _job(jobs, s, "b")
    # b waits only for the two already given to Celery, not for a's eight pending
    assert jobs.queue_position(jobs.get(b.id)) == 2
    assert jobs.queue_position(jobs.get(a[2].id)) == 3  # b's turn comes before a's next
    # a slot frees: b's job is dispatched, not a's third
    _finish(jobs, a[0].id)
    assert dispatch_ready(jobs, s) == 1 and b.id in jobs.in_flight(LANE)
    assert a[2].id not in jobs.in_flight(LANE)
    # a canceled pending job is never dispatched; a's next one is
    jobs.request_cancel(a[2].id)  # a queued job: canceled at once
    assert jobs.get(a[2].id).status is JobStatus.canceled  # type: ignore[union-attr]
    _finish(jobs, a[1].id)
    assert dispatch_ready(jobs, s) == 1 and a[3].id in jobs.in_flight(LANE)
    assert jobs.queue_position(jobs.get(a[4].id)) == 2  # b and a[3] given out first
    assert jobs.dispatch_counts(LANE) == {"in_flight": 2, "dispatched": 2, "window": 2}


def test_no_worker_no_dispatch_and_a_new_worker_gets_the_backlog(
    fair: tuple[Settings, JobStore]
) -> None:
    s, jobs = fair
    jobs.withdraw_slots(LANE, "w1@test")
    recs = [_job(jobs, s, "a", n=i) for i in range(3)]
    assert jobs.in_flight(LANE) == [] and all(jobs.is_pending(r) for r in recs)
    jobs.publish_slots(LANE, "w2@test", 1, 600)
    assert dispatch_ready(jobs, s) == 1
    jobs.publish_slots(LANE, "w2@test", 1, -1)  # its heartbeat stopped: its slots lapse
    _finish(jobs, jobs.in_flight(LANE)[0])
    assert dispatch_ready(jobs, s) == 0 and jobs.in_flight(LANE) == []


def test_a_dispatcher_that_dies_loses_no_job(fair: tuple[Settings, JobStore]
                                             ) -> None:
    """A process killed between the script and the send leaves an in-flight job with
    no message: the reaper sends it once ``lost_message_seconds`` passed since it was
    given out. A stored job in no set (its submit died before the pending entry: a
    record written by another path) is made pending again. Pending jobs are never
    sent by the reaper: they have no message to lose."""
    s, jobs = fair
    recs = [jobs.create(JobRecord(tenant="a", kind="sleep", params={"n": i},
                                  status=JobStatus.queued), pending=True) for i in range(3)]
    given = jobs.fill(LANE)  # the dispatcher's script ran; its process died before sending
    assert given == [recs[0].id, recs[1].id]
    orphan = jobs.create(JobRecord(tenant="a", kind="sleep", params={"n": 9},
                                   status=JobStatus.queued))
    for rec in (*recs, orphan):
        backdate(jobs, rec, s.lost_message_seconds + 1)
    sent: list[str] = []
    r = reaper.Reaper(s, jobs, lambda rec, _s: sent.append(rec.id), "test")
    later = time.time() + s.lost_message_seconds + 1
    assert r.resend_lost(now=later) == 3
    assert sorted(sent) == sorted(given)  # the two in flight sent; recs[2] still pending
    assert jobs.is_pending(orphan) and jobs.is_pending(recs[2])
    # a pending job's position counts the in-flight ones ahead of it
    assert jobs.queue_position(jobs.get(recs[2].id)) == 2


@pytest.mark.slow
def test_a_backlog_delays_another_tenants_first_job_by_one_job(
    pool: WorkerPool, tmp_path: Path
) -> None:
    """One worker process, tenant a's 30 jobs queued first: b's job starts after at
    most the one a-job that was in flight when b submitted (FIFO: after all 30)."""
    s = make_settings(tmp_path, "-fairw")
    jobs = get_job_store(s)
    mine = []
    try:
        mine.append(pool.start(s))
        flood = [_job(jobs, s, "a", seconds=0.5, n=i) for i in range(30)]
        wait_running(jobs, flood[0].id, "sleeping", 60)
        # the a-jobs in flight around b's submit (read before and after: one may end
        # in between and hand its slot on)
        in_flight_then = set(jobs.in_flight(LANE))
        b = _job(jobs, s, "b", seconds=0.5)
        position = jobs.queue_position(jobs.get(b.id))  # type: ignore[arg-type]
        in_flight_then |= set(jobs.in_flight(LANE)) - {b.id}
        done = wait_for(jobs, b.id, timeout=120)
        assert done.status is JobStatus.succeeded and done.started_at is not None
        before_b = [r for r in jobs.records([f.id for f in flood])
                    if r is not None and r.started_at is not None
                    and r.started_at < done.started_at]
        print(f"\nb's position at submit {position}; a's jobs started before b's: "
              f"{len(before_b)} of 30 (in flight at b's submit: {len(in_flight_then)})")
        assert position is None or position <= 1  # None: b started at once
        assert {r.id for r in before_b} <= in_flight_then
        assert len(before_b) <= 2  # the window is one worker process (FIFO: 30)
        for f in flood:
            assert wait_for(jobs, f.id, timeout=120).status is JobStatus.succeeded
    finally:
        for p in mine:
            pool.stop(p)
        jobs.purge_namespace()


@pytest.mark.slow
def test_a_sigkilled_worker_under_a_backlog_loses_and_repeats_no_job(
    pool: WorkerPool, tmp_path: Path
) -> None:
    s = make_settings(tmp_path, "-fairk", fast_recovery=True)
    jobs = get_job_store(s)
    mine = []
    try:
        victim = pool.start(s)
        mine.append(victim)
        recs = [_job(jobs, s, t, seconds=0.4, n=i) for i in range(6) for t in ("a", "b")]
        wait_until(lambda: any(r is not None and r.status is JobStatus.running
                               for r in jobs.records([x.id for x in recs])),
                   60, message="a job running")
        os.killpg(victim.pid, signal.SIGKILL)
        with contextlib.suppress(Exception):
            victim.wait(10)
        mine.append(pool.start(s))
        ends = [wait_for(jobs, r.id, timeout=120) for r in recs]
        assert all(e.status is JobStatus.succeeded for e in ends), ends
        runs = Counter(x.decode() if isinstance(x, bytes) else x
                       for x in jobs.r.lrange(jobs.system_key("test:completions"), 0, -1))
        assert all(runs[r.id] == 1 for r in recs), runs  # each completed exactly once
        assert jobs.in_flight(LANE) == [] and not any(jobs.is_pending(r) for r in recs)
    finally:
        for p in mine:
            pool.stop(p)
        jobs.purge_namespace()
