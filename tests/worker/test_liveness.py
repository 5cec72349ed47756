"""Liveness with real ``celery worker`` processes and the production lease/reaper
defaults: SIGKILLed workers, lost messages, cancel and time limits that do not depend
on the job's cooperation. (Leases and the reaper against Redis alone:
tests/jobs/test_leases.py, tests/jobs/test_reaper.py.)
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from jobs.dispatch import submit
from jobs.queue import queue_redis_keys
from jobs.runtime import get_job_store
from jobs.store import JobRecord, JobStatus, wait_for
from tests.jobs.liveness_helpers import backdate
from tests.queue_fixtures import WorkerPool, make_settings, wait_running
from tests.waiting import wait_until

pytestmark = pytest.mark.integration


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
    # FIFO: the message is in Celery's queue before any worker exists (under fair
    # scheduling it is given out when a worker has room: the same loss is then an
    # in-flight job without a message, tests/worker/test_fair_scheduling.py)
    s = make_settings(tmp_path, "-popped", production=True, scheduling="fifo")
    jobs = get_job_store(s)
    try:
        rec = submit(jobs, JobRecord(tenant="t", kind="sleep", params={"seconds": 0.2}), s)
        popped = [m for key in queue_redis_keys(s, s.queue_spectral)
                  if (m := jobs.r.rpop(key)) is not None]
        assert len(popped) == 1 and rec.id.encode() in popped[0]
        backdate(jobs, rec, s.lost_message_seconds)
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
