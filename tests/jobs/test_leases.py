"""Leases in the real Redis: exclusive claims, fenced finishes, renewal, the keeper."""

from __future__ import annotations

import socket
import subprocess
import sys
from collections.abc import Iterator

import pytest

from jobs import leases
from jobs.config import Settings
from jobs.reaper import requeue_orphan
from jobs.store import JobStatus, JobStore
from tests.jobs.liveness_helpers import sleep_job

pytestmark = pytest.mark.integration


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


@pytest.fixture()
def live_pid() -> Iterator[int]:
    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    yield p.pid
    p.kill()
    p.wait()


def test_claim_is_exclusive_and_counts_attempts(jobs: JobStore) -> None:
    rec = sleep_job(jobs, seconds=1)
    first = leases.claim(jobs, rec.id, "w1", lease_seconds=30)
    assert first.outcome == "claimed" and first.attempt == 1
    assert jobs.get(rec.id).status is JobStatus.running  # type: ignore[union-attr]
    # a duplicate delivery while the lease is held does nothing
    again = leases.claim(jobs, rec.id, "w2", lease_seconds=30)
    assert again.outcome == "held" and jobs.get(rec.id).attempts == 1  # type: ignore[union-attr]
    # the runner died (lease gone): the next delivery takes over as attempt 2
    jobs.drop_lease(rec.id)
    took = leases.claim(jobs, rec.id, "w2", lease_seconds=30)
    assert (took.outcome, took.attempt) == ("claimed", 2)
    jobs.mark_succeeded(rec.id, {"ok": True}, attempt=2)
    assert leases.claim(jobs, rec.id, "w3", lease_seconds=30).outcome == "finished"
    assert leases.claim(jobs, "j_unknown", "w3", lease_seconds=30).outcome == "missing"


def test_a_canceled_job_is_not_started(jobs: JobStore) -> None:
    rec = sleep_job(jobs, seconds=1)
    leases.claim(jobs, rec.id, "w1", lease_seconds=30)
    jobs.request_cancel(rec.id)
    jobs.drop_lease(rec.id)
    assert leases.claim(jobs, rec.id, "w2", lease_seconds=30).outcome == "canceled"


def test_a_dead_holder_on_this_machine_is_taken_over_at_once(jobs: JobStore) -> None:
    """A pool child that died (OOM, segfault) need not wait for its lease's TTL."""
    rec = sleep_job(jobs, seconds=1)
    dead = f"{socket.gethostname()}:{_dead_pid()}"
    assert leases.holder_is_dead(f"1|{dead}")
    assert not leases.holder_is_dead("1|another-host:1")  # never judged from here
    leases.claim(jobs, rec.id, dead, lease_seconds=30)
    took = leases.claim(jobs, rec.id, "w2", lease_seconds=30)
    assert (took.outcome, took.attempt) == ("claimed", 2)


def test_finishing_writes_are_fenced_by_the_attempt(jobs: JobStore) -> None:
    """A runner whose job was re-queued and taken by another attempt cannot end it."""
    rec = sleep_job(jobs, seconds=1)
    stale = leases.claim(jobs, rec.id, "w1", lease_seconds=30)
    jobs.drop_lease(rec.id)
    assert requeue_orphan(jobs, rec.id, max_attempts=3) == "requeued"
    assert jobs.get(rec.id).status is JobStatus.queued  # type: ignore[union-attr]
    fresh = leases.claim(jobs, rec.id, "w2", lease_seconds=30)
    got = jobs.mark_failed(rec.id, {"code": "late", "detail": "stale runner"},
                           attempt=stale.attempt)
    assert got is not None and got.status is JobStatus.running  # refused
    assert not leases.renew(jobs, rec.id, stale.lease, 30)  # and it learns it lost
    done = jobs.mark_succeeded(rec.id, {"ok": 1}, attempt=fresh.attempt)
    assert done is not None and done.status is JobStatus.succeeded and done.attempts == 2


def test_a_lapsed_lease_is_taken_back_by_its_own_attempt(jobs: JobStore) -> None:
    """A stalled renewal (the lease expired, nobody took the job) is not a loss."""
    rec = sleep_job(jobs, seconds=1)
    got = leases.claim(jobs, rec.id, "w1", lease_seconds=30)
    jobs.drop_lease(rec.id)
    assert leases.renew(jobs, rec.id, got.lease, 30) and jobs.lease_of(rec.id) == got.lease
    leases.release(jobs, rec.id, "1|someone-else")  # compare-and-delete: not theirs
    assert jobs.has_lease(rec.id)
    leases.release(jobs, rec.id, got.lease)
    assert not jobs.has_lease(rec.id)


def test_the_keeper_renews_live_children_and_forgets_dead_ones(
    jobs: JobStore, wsettings: Settings, live_pid: int
) -> None:
    keeper = leases.LeaseKeeper(wsettings, jobs)
    alive, gone = sleep_job(jobs, seconds=1), sleep_job(jobs, seconds=1)
    host = socket.gethostname()
    a = leases.claim(jobs, alive.id, f"{host}:{live_pid}", lease_seconds=1)
    leases.claim(jobs, gone.id, f"{host}:{_dead_pid()}", lease_seconds=30)
    for rec in (alive, gone):
        jobs.keep_job(host, keeper.pid, rec.id)
    # what the live child's JobWatch writes: the job it runs
    marker = leases.running_marker(keeper.pid, live_pid)
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text(alive.id)
    try:
        keeper.tick()
        assert jobs.kept_jobs(host, keeper.pid) == [alive.id]
        assert jobs.r.pttl(jobs.keys.lease(alive.id)) > 1000  # renewed to lease_seconds
        assert jobs.lease_of(alive.id) == a.lease
        # the live child now runs another job (its "done" lost with Redis's last
        # second): the keeper lets this lease go, and the reaper will re-queue the job
        marker.write_text("j_another")
        keeper.tick()
        assert jobs.kept_jobs(host, keeper.pid) == []
    finally:
        marker.unlink(missing_ok=True)
        for rec in (alive, gone):
            jobs.unkeep_job(host, keeper.pid, rec.id)
