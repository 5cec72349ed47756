"""The queue done right, against real ``celery worker`` subprocesses on the real Redis.

Uses the test-only ``sleep`` job kind (``LINEUP_ENABLE_TEST_TASKS``), which sleeps in
steps while reporting progress, and can fail or SIGKILL its own process on demand.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from jobs import metrics
from jobs.config import Settings
from jobs.dispatch import enqueue, submit
from jobs.queue import celery_config, live_workers
from jobs.runtime import get_job_store
from jobs.store import JobRecord, JobStatus, JobStore, wait_for
from tests.queue_fixtures import WorkerPool, make_settings, wait_running

pytestmark = pytest.mark.integration


def _sleep_job(tenant: str = "tenant-q", **params: object) -> JobRecord:
    return JobRecord(tenant=tenant, kind="sleep", params=params)


def test_config_sets_the_recovery_options(tmp_path: Path) -> None:
    s = make_settings(tmp_path, fast_recovery=True)
    conf = celery_config(s)
    opts = conf["broker_transport_options"]
    assert opts["visibility_timeout"] == 10 and opts["unacked_restore_interval"] == 5
    assert opts["unacked_restore_throttle"] == 1
    assert opts["global_keyprefix"] == f"{s.namespace}:celery:"
    assert conf["task_acks_late"] and conf["task_reject_on_worker_lost"]
    assert conf["worker_prefetch_multiplier"] == 1
    assert conf["accept_content"] == ["json"]
    assert conf["task_time_limit"] < opts["visibility_timeout"]


def test_settings_refuse_visibility_below_time_limit() -> None:
    with pytest.raises(ValueError, match="visibility_timeout"):
        Settings(visibility_timeout=60, task_time_limit=120, task_soft_time_limit=100)


def test_live_workers_are_listed(worker: subprocess.Popen[bytes], wsettings: Settings) -> None:
    assert worker.lineup_name in live_workers(wsettings)  # type: ignore[attr-defined]


def test_job_runs_and_reports_progress(
    worker: subprocess.Popen[bytes], jobs: JobStore, wsettings: Settings
) -> None:
    rec = submit(jobs, _sleep_job(seconds=1.0), wsettings)
    seen = wait_running(jobs, rec.id, "sleeping", 30)
    assert 0.0 <= seen.progress < 1.0 and seen.info.get("pid")
    done = wait_for(jobs, rec.id, timeout=30)
    assert done.status is JobStatus.succeeded, done.error
    assert done.attempts == 1 and done.progress == 1.0
    # the result artifact is in the store the API reads from
    from jobs.runtime import get_store

    assert get_store(wsettings).exists(done.result["json"])


def test_bad_input_fails_the_job_not_the_worker(
    worker: subprocess.Popen[bytes], jobs: JobStore, wsettings: Settings
) -> None:
    bad = submit(jobs, _sleep_job(fail="input"), wsettings)
    rec = wait_for(jobs, bad.id, timeout=30)
    assert rec.status is JobStatus.failed
    assert rec.error is not None
    assert rec.error["kind"] == "input" and rec.error["code"] == "test-input-error"
    assert rec.error["status"] == 422 and rec.error["type"] == "/problems/test-input-error"
    internal = wait_for(jobs, submit(jobs, _sleep_job(fail="internal"), wsettings).id, timeout=30)
    assert internal.error is not None and internal.error["kind"] == "internal"
    assert internal.error["code"] == "internal-error"
    assert "test asked" not in internal.error["detail"]  # internals stay in the log
    # the same worker process is alive and takes the next job
    assert worker.poll() is None
    nxt = wait_for(jobs, submit(jobs, _sleep_job(seconds=0.2), wsettings).id, timeout=30)
    assert nxt.status is JobStatus.succeeded


def test_missing_input_mesh_is_an_input_problem(
    worker: subprocess.Popen[bytes], jobs: JobStore, wsettings: Settings
) -> None:
    rec = JobRecord(tenant="tenant-q", kind="basis", params={"k": 10},
                    inputs={"mesh": "meshes/" + "0" * 40 + ".npz"})
    got = wait_for(jobs, submit(jobs, rec, wsettings).id, timeout=30)
    assert got.status is JobStatus.failed and got.error is not None
    assert (got.error["kind"], got.error["code"]) == ("input", "mesh-missing")


def test_cancel_running_and_queued(
    worker: subprocess.Popen[bytes], jobs: JobStore, wsettings: Settings
) -> None:
    rec = submit(jobs, _sleep_job(seconds=6.0), wsettings)
    wait_running(jobs, rec.id, "sleeping", 30)
    t0 = time.monotonic()
    jobs.request_cancel(rec.id, "tenant-q")
    got = wait_for(jobs, rec.id, timeout=10)
    assert got.status is JobStatus.canceled
    assert time.monotonic() - t0 < 4.0  # stopped at a progress report, not at the end
    # canceled while queued: the worker that later receives the task does not run it
    queued = jobs.create(_sleep_job(seconds=0.2))
    jobs.request_cancel(queued.id)
    enqueue(queued, wsettings)
    probe = wait_for(jobs, submit(jobs, _sleep_job(seconds=0.1), wsettings).id, timeout=30)
    assert probe.status is JobStatus.succeeded  # the queued task was consumed before it
    after = jobs.get(queued.id)
    assert after is not None and after.status is JobStatus.canceled and after.attempts == 0


def test_identical_request_reuses_the_result(
    worker: subprocess.Popen[bytes], jobs: JobStore, wsettings: Settings
) -> None:
    before = jobs.counters(metrics.CACHE_HITS).get("sleep", 0)
    first = wait_for(jobs, submit(jobs, _sleep_job(seconds=0.3, tag="c"), wsettings).id)
    assert first.status is JobStatus.succeeded and not first.cache_hit
    second = submit(jobs, _sleep_job(seconds=0.3, tag="c"), wsettings)
    # answered at submit time: never queued, never started by a worker
    assert second.status is JobStatus.succeeded and second.cache_hit
    assert second.reused_from == first.id and second.attempts == 0
    assert second.result == first.result and second.cache_key == first.cache_key
    assert jobs.counters(metrics.CACHE_HITS)["sleep"] == before + 1
    text = metrics.render_metrics(jobs)[0].decode()
    assert f'lineup_cache_hits_total{{kind="sleep"}} {before + 1:.1f}' in text
    # another tenant, or other parameters, compute again
    other = submit(jobs, _sleep_job("tenant-other", seconds=0.3, tag="c"), wsettings)
    changed = submit(jobs, _sleep_job(seconds=0.3, tag="d"), wsettings)
    assert not other.cache_hit and not changed.cache_hit
    assert wait_for(jobs, other.id).status is JobStatus.succeeded
    assert wait_for(jobs, changed.id).status is JobStatus.succeeded


def test_poison_job_is_failed_after_max_attempts(
    worker: subprocess.Popen[bytes], jobs: JobStore, wsettings: Settings
) -> None:
    """A job that SIGKILLs its pool process each time ends failed, never loops."""
    rec = submit(jobs, _sleep_job(crash=True), wsettings)
    got = wait_for(jobs, rec.id, timeout=60)
    assert got.status is JobStatus.failed and got.error is not None
    assert got.error["kind"] == "internal" and got.error["attempts"] == wsettings.max_attempts
    # two paths end it, both after exactly max_attempts starts: the next delivery finds
    # the dead child's lease (poison-job, counted as one more start), or the reaper finds
    # the lease expired first (worker-lost)
    if got.error["code"] == "poison-job":
        assert got.attempts == wsettings.max_attempts + 1
    else:
        assert got.error["code"] == "worker-lost" and got.attempts == wsettings.max_attempts
    assert jobs.counters(metrics.REDELIVERIES)["sleep"] >= wsettings.max_attempts - 1
    # the worker (main process) survived and serves on
    assert worker.poll() is None
    nxt = wait_for(jobs, submit(jobs, _sleep_job(seconds=0.1), wsettings).id, timeout=30)
    assert nxt.status is JobStatus.succeeded


@pytest.mark.slow
def test_sigkilled_worker_loses_no_job(pool: WorkerPool, tmp_path: Path) -> None:
    """SIGKILL a whole worker mid-job; a new worker gets the job back and finishes it.

    Own namespace, so no other worker of the session can pick the job up.
    """
    s = make_settings(tmp_path, "-kill", fast_recovery=True)
    jobs = get_job_store(s)
    try:
        first = pool.start(s)
        rec = submit(jobs, _sleep_job(seconds=3.0), s)
        running = wait_running(jobs, rec.id, "sleeping", 30)
        assert running.attempts == 1
        os.killpg(first.pid, signal.SIGKILL)  # main process and pool child, no goodbye
        first.wait(10)
        t_kill = time.monotonic()
        pool.start(s)
        got = wait_for(jobs, rec.id, timeout=60)
        recovered = time.monotonic() - t_kill
        assert got.status is JobStatus.succeeded, got.error
        assert got.attempts == 2  # one redelivery, counted
        print(f"\nSIGKILLed job recovered and finished {recovered:.1f} s after the kill")
        # a job past its soft time limit (7 s) is stopped and failed, the worker lives on
        slow = wait_for(jobs, submit(jobs, _sleep_job(seconds=9.0), s).id, timeout=30)
        assert slow.status is JobStatus.failed and slow.error is not None
        assert (slow.error["code"], slow.error["kind"]) == ("time-limit", "internal")
        # one that swallows the soft-limit signal is stopped all the same: its watch ends
        # the record and kills the pool process at the soft limit, before the hard one
        hard = submit(jobs, _sleep_job(seconds=12.0, ignore_soft_limit=True), s)
        hard_rec = wait_for(jobs, hard.id, timeout=30)
        assert hard_rec.status is JobStatus.failed and hard_rec.error is not None
        assert hard_rec.error["code"] == "time-limit" and hard_rec.attempts == 1
        after = wait_for(jobs, submit(jobs, _sleep_job(seconds=0.1), s).id, timeout=30)
        assert after.status is JobStatus.succeeded  # the pool replaced its killed process
    finally:
        jobs.purge_namespace()
