"""Liveness: leases, fenced finishes, the reaper, cancel and time limits that do not
depend on the job's cooperation -- against the real Redis and real ``celery worker``
processes with the production lease/reaper defaults.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from datetime import timedelta
from pathlib import Path

import pytest

from jobs import liveness
from jobs.config import Settings
from jobs.dispatch import celery_for, submit
from jobs.queue import queue_for_kind, queue_redis_keys
from jobs.records import JobRecord, JobStatus, JobStore, utcnow, wait_for
from jobs.runtime import get_job_store
from tests.queue_fixtures import WorkerPool, make_settings, wait_running
from tests.waiting import wait_until

pytestmark = pytest.mark.integration


def _record(jobs: JobStore, **params: object) -> JobRecord:
    return jobs.create(JobRecord(tenant="tenant-l", kind="sleep", params=params))


# --------------------------------------------------------------------------- records level


def test_claim_is_exclusive_and_counts_attempts(jobs: JobStore) -> None:
    rec = _record(jobs, seconds=1)
    first = liveness.claim(jobs, rec.id, "w1", lease_seconds=30)
    assert first.outcome == "claimed" and first.attempt == 1
    assert jobs.get(rec.id).status is JobStatus.running  # type: ignore[union-attr]
    # a duplicate delivery while the lease is held does nothing
    again = liveness.claim(jobs, rec.id, "w2", lease_seconds=30)
    assert again.outcome == "held" and jobs.get(rec.id).attempts == 1  # type: ignore[union-attr]
    # the runner died (lease gone): the next delivery takes over as attempt 2
    jobs.r.delete(jobs.lease_key(rec.id))
    took = liveness.claim(jobs, rec.id, "w2", lease_seconds=30)
    assert (took.outcome, took.attempt) == ("claimed", 2)
    jobs.mark_succeeded(rec.id, {"ok": True}, attempt=2)
    assert liveness.claim(jobs, rec.id, "w3", lease_seconds=30).outcome == "finished"


def test_finishing_writes_are_fenced_by_the_attempt(jobs: JobStore) -> None:
    """A runner whose job was re-queued and taken by another attempt cannot end it."""
    rec = _record(jobs, seconds=1)
    stale = liveness.claim(jobs, rec.id, "w1", lease_seconds=30)
    jobs.r.delete(jobs.lease_key(rec.id))
    assert liveness.requeue_orphan(jobs, rec.id, max_attempts=3) == "requeued"
    assert jobs.get(rec.id).status is JobStatus.queued  # type: ignore[union-attr]
    fresh = liveness.claim(jobs, rec.id, "w2", lease_seconds=30)
    got = jobs.mark_failed(rec.id, {"code": "late", "detail": "stale runner"},
                           attempt=stale.attempt)
    assert got is not None and got.status is JobStatus.running  # refused
    assert not liveness.renew(jobs, rec.id, stale.lease, 30)  # and it learns it lost
    done = jobs.mark_succeeded(rec.id, {"ok": 1}, attempt=fresh.attempt)
    assert done is not None and done.status is JobStatus.succeeded and done.attempts == 2


def test_reaper_requeues_fails_and_cancels_orphans(jobs: JobStore, wsettings: Settings
                                                   ) -> None:
    """One pass: an orphan under max_attempts goes back to the queue (and its task is
    sent), one at max_attempts fails ``worker-lost``, one with a cancel request ends
    canceled; a job with a live lease is left alone."""
    sent: list[str] = []
    reaper = liveness.Reaper(wsettings, jobs, lambda rec, s: sent.append(rec.id), "test")
    orphan, spent, cancel, alive = (_record(jobs, seconds=1) for _ in range(4))
    for rec in (orphan, spent, cancel, alive):
        liveness.claim(jobs, rec.id, "dead-worker", lease_seconds=30)
    for _ in range(wsettings.max_attempts - 1):  # `spent` was started max_attempts times
        jobs.r.delete(jobs.lease_key(spent.id))
        liveness.claim(jobs, spent.id, "dead-worker", lease_seconds=30)
    jobs.r.set(jobs.cancel_key(cancel.id), "1")
    for rec in (orphan, spent, cancel):
        jobs.r.delete(jobs.lease_key(rec.id))
    jobs.r.delete(reaper.lock_key)
    reaper.tick()
    assert jobs.get(orphan.id).status is JobStatus.queued and sent == [orphan.id]  # type: ignore[union-attr]
    lost = jobs.get(spent.id)
    assert lost is not None and lost.status is JobStatus.failed and lost.error is not None
    assert lost.error["code"] == "worker-lost" and lost.error["attempts"] == 3
    assert jobs.get(cancel.id).status is JobStatus.canceled  # type: ignore[union-attr]
    assert jobs.get(alive.id).status is JobStatus.running  # type: ignore[union-attr]
    # one reaper at a time: another owner does not get the lock while it is held
    other = liveness.Reaper(wsettings, jobs, lambda rec, s: None, "other")
    assert other.tick() == {}


def test_reaper_resends_queued_jobs_after_a_redis_restart(jobs: JobStore,
                                                          wsettings: Settings) -> None:
    """A restart is a new ``run_id``; queued jobs' messages may be lost with the AOF's
    last second, so they are sent again (duplicates are harmless: claims)."""
    sent: list[str] = []
    reaper = liveness.Reaper(wsettings, jobs, lambda rec, s: sent.append(rec.id), "test")
    queued = _record(jobs, seconds=1)
    jobs.r.delete(reaper.lock_key)
    reaper.tick()  # first sight of this server: nothing to re-send
    assert queued.id not in sent
    jobs.r.set(reaper.run_id_key, "a-previous-server")
    reaper.tick()
    assert queued.id in sent


def _backdate(jobs: JobStore, rec: JobRecord, seconds: float) -> None:
    """The record as if it had last changed ``seconds`` ago (its submit, for a queued
    job), written as it is stored."""
    rec = jobs.get(rec.id)  # type: ignore[assignment]
    rec.updated_at = utcnow() - timedelta(seconds=seconds)
    jobs.r.set(jobs.job_key(rec.id), rec.model_dump_json())


def test_reaper_resends_queued_jobs_whose_message_is_lost(tmp_path: Path, redis_up: None
                                                          ) -> None:
    """Production defaults, a namespace no worker serves, the broker's real state: a
    queued job is sent again only when its message is in no queue and taken by no
    worker lately, and only once per ``lost_message_seconds``."""
    s = make_settings(tmp_path, "-lost", production=True)
    jobs, limit = get_job_store(s), s.lost_message_seconds
    with contextlib.ExitStack() as stack:
        stack.callback(jobs.purge_namespace)
        lost = _record(jobs, seconds=1)  # stored; its message popped and gone with a worker
        waiting = submit(jobs, JobRecord(tenant="t", kind="sleep", params={"n": 1}), s)
        taken = submit(jobs, JobRecord(tenant="t", kind="sleep", params={"n": 2}), s)
        fresh = _record(jobs, seconds=2)
        # a consumer takes `taken`'s message without acknowledging it, as a worker does
        # (kombu moves it to the unacknowledged hash), and `waiting`'s stays in the
        # queue; the connection stays open to the end (closing it would put it back)
        conn = stack.enter_context(celery_for(s).connection_for_read())
        ch = conn.default_channel
        got = [ch.basic_get(queue_for_kind(s, "sleep"), no_ack=False) for _ in range(2)]
        ids = [m.headers["id"] if m is not None else None for m in got]
        assert sorted(map(str, ids)) == sorted([waiting.id, taken.id])
        back = got[ids.index(waiting.id)]
        ch.basic_reject(back.delivery_tag, requeue=True)
        for rec in (lost, waiting, taken):
            _backdate(jobs, rec, limit + 1)
        sent: list[str] = []
        reaper = liveness.Reaper(s, jobs, lambda rec, _s: sent.append(rec.id), "test")
        assert reaper.resend_lost() == 1 and sent == [lost.id]
        assert reaper.resend_lost() == 0  # re-sent just now: not again yet
        # a limit later: `lost` is still nowhere, `taken` was taken too long ago (its
        # worker died before starting it), `fresh` has now waited; `waiting` still waits
        sent.clear()
        later = time.time() + limit + 1
        assert reaper.resend_lost(now=later) == 3
        assert sorted(sent) == sorted([lost.id, taken.id, fresh.id])
        # a job that is no longer queued is forgotten
        jobs.update(lost.id, lambda r: setattr(r, "status", JobStatus.canceled))
        reaper.resend_lost(now=later)
        assert jobs.r.hget(reaper.resent_key, lost.id) is None


# --------------------------------------------------------------------------- real workers


@pytest.mark.slow
def test_sigkilled_worker_job_runs_again_within_the_lease(pool: WorkerPool, tmp_path: Path
                                                          ) -> None:
    """Production defaults (visibility_timeout 4200 s): the job of a SIGKILLed worker
    (main process and pool child) is re-queued by the other worker's reaper once its
    lease expires, and finishes -- long before any visibility timeout."""
    s = make_settings(tmp_path, "-lease", production=True)
    assert s.visibility_timeout >= 3600
    jobs = get_job_store(s)
    try:
        victim, survivor = pool.start(s), pool.start(s)
        rec = submit(jobs, JobRecord(tenant="t", kind="sleep", params={"seconds": 4.0}), s)
        running = wait_running(jobs, rec.id, "sleeping", 60)
        worker = victim if os.getpgid(int(running.info["pid"])) == victim.pid else survivor
        os.killpg(worker.pid, signal.SIGKILL)
        t_kill = time.monotonic()
        worker.wait(10)
        # the lease expires, a reaper re-queues the job, the survivor claims it: attempt 2
        wait_until(lambda: (again := jobs.get(rec.id)) is not None and again.attempts >= 2,
                   60 - (time.monotonic() - t_kill),
                   message=lambda: f"the job's second attempt: {jobs.get(rec.id)}")
        took = time.monotonic() - t_kill
        done = wait_for(jobs, rec.id, timeout=60)
        assert done.status is JobStatus.succeeded and done.attempts == 2, done
        print(f"\nre-queued and running again {took:.1f} s after the SIGKILL "
              f"(lease {s.lease_seconds} s, reaper every {s.reaper_interval} s)")
        assert took < 60 < s.visibility_timeout
    finally:
        jobs.purge_namespace()


@pytest.mark.slow
def test_a_job_whose_message_a_dying_worker_popped_still_runs(pool: WorkerPool,
                                                               tmp_path: Path) -> None:
    """Production defaults: kombu pops a message and only then records it as taken, so
    a worker SIGKILLed in between leaves a ``queued`` job with no message anywhere
    (seen once in a CI chaos run). Popped here by hand, as that worker did, with the
    record as it is ``lost_message_seconds`` later: a worker's reaper sends it again
    and the job runs once."""
    s = make_settings(tmp_path, "-popped", production=True)
    jobs = get_job_store(s)
    try:
        rec = submit(jobs, JobRecord(tenant="t", kind="sleep", params={"seconds": 0.2}), s)
        popped = [m for key in queue_redis_keys(s, s.queue_spectral)
                  if (m := jobs.r.rpop(key)) is not None]
        assert len(popped) == 1 and rec.id.encode() in popped[0]
        _backdate(jobs, rec, s.lost_message_seconds)
        t0 = time.monotonic()
        pool.start(s)
        done = wait_for(jobs, rec.id, timeout=90)
        assert done.status is JobStatus.succeeded and done.attempts == 1, done
        print(f"\nthe lost job ran {time.monotonic() - t0:.1f} s after its worker started")
    finally:
        jobs.purge_namespace()


@pytest.mark.slow
def test_cancel_and_soft_limit_stop_a_job_that_never_reports(pool: WorkerPool, tmp_path: Path
                                                            ) -> None:
    """A job stuck in one long native call (``block``: one time.sleep, like a dense
    LAPACK solve) cannot stop at a progress report: cancel ends it through its pool
    process, and so does the soft time limit; the worker serves on."""
    s = make_settings(tmp_path, "-cancel").model_copy(
        update={"task_soft_time_limit": 4, "task_time_limit": 60})
    jobs = get_job_store(s)
    try:
        w = pool.start(s)
        rec = submit(jobs, JobRecord(tenant="t", kind="sleep",
                                     params={"seconds": 30.0, "block": True}), s)
        wait_running(jobs, rec.id, "blocking", 60)
        t0 = time.monotonic()
        jobs.request_cancel(rec.id)
        got = wait_for(jobs, rec.id, timeout=10)
        took = time.monotonic() - t0
        assert got.status is JobStatus.canceled
        print(f"\ncanceled inside an uninterruptible call in {took:.2f} s")
        limited = submit(jobs, JobRecord(tenant="t", kind="sleep",
                                         params={"seconds": 30.0, "block": True, "n": 2}), s)
        t1 = time.monotonic()
        failed = wait_for(jobs, limited.id, timeout=30)
        assert failed.status is JobStatus.failed and failed.error is not None
        assert failed.error["code"] == "time-limit" and failed.attempts == 1
        assert time.monotonic() - t1 < 20  # the soft limit (4 s), not the 30 s sleep
        assert w.poll() is None
        nxt = wait_for(jobs, submit(jobs, JobRecord(tenant="t", kind="sleep",
                                                    params={"seconds": 0.2}), s).id, timeout=60)
        assert nxt.status is JobStatus.succeeded
    finally:
        jobs.purge_namespace()


@pytest.mark.slow
def test_a_job_holding_the_gil_keeps_its_lease_and_can_be_canceled(
    pool: WorkerPool, tmp_path: Path
) -> None:
    """``7 ** 12e6`` holds the GIL for longer than the lease (5 s) on this machine: the
    job's own watch thread cannot run, the worker's main process keeps the lease (no
    redelivery, attempts stays 1), and a cancel still ends it by killing the child."""
    s = make_settings(tmp_path, "-gil", production=True)
    jobs = get_job_store(s)
    try:
        w = pool.start(s)
        slow = submit(jobs, JobRecord(tenant="t", kind="sleep",
                                      params={"seconds": 0.1, "hold_gil": 12_000_000}), s)
        done = wait_for(jobs, slow.id, timeout=300)
        assert done.status is JobStatus.succeeded and done.attempts == 1, done
        assert (done.duration_s or 0) > s.lease_seconds  # it really outlived one lease
        held = submit(jobs, JobRecord(tenant="t", kind="sleep",
                                      params={"seconds": 0.1, "hold_gil": 40_000_000}), s)
        wait_running(jobs, held.id, "holding the GIL", 60)
        t0 = time.monotonic()
        jobs.request_cancel(held.id)
        got = wait_for(jobs, held.id, timeout=30)
        assert got.status is JobStatus.canceled
        print(f"\ncanceled while holding the GIL in {time.monotonic() - t0:.2f} s")
        assert w.poll() is None
    finally:
        jobs.purge_namespace()


def test_artifacts_of_expired_jobs_are_swept(jobs: JobStore, wsettings: Settings,
                                             tmp_path: Path) -> None:
    """results/<job>/ goes once the record is gone and the files are older than the
    record TTL; a job with a record, or with young files, keeps its files."""
    from lineup.store import LocalStore

    store = LocalStore(tmp_path / "store")
    live = _record(jobs, seconds=1)
    old_t = time.time() - wsettings.result_ttl_seconds - 60
    for job_id in ("j_gone", live.id, "j_young"):
        store.put_bytes(f"results/{job_id}/lineup.glb", b"x")
        store.put_bytes(f"results/{job_id}/members/a.glb", b"y")
    for job_id in ("j_gone", live.id):
        for p in (tmp_path / "store" / "results" / job_id).rglob("*.glb"):
            os.utime(p, (old_t, old_t))
    assert liveness.sweep_expired_artifacts(wsettings, jobs, store) == 2
    left = {k.split("/")[1] for k in store.list("results/")}
    assert left == {live.id, "j_young"}
