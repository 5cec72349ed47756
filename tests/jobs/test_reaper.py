"""The reaper in the real Redis: orphans, restarts, lost messages, expired artifacts."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from jobs import leases, reaper
from jobs.config import Settings
from jobs.dispatch import celery_for, submit
from jobs.queue import queue_for_kind
from jobs.runtime import get_job_store
from jobs.store import JobRecord, JobStatus, JobStore
from tests.jobs.liveness_helpers import backdate, sleep_job
from tests.queue_fixtures import make_settings

pytestmark = pytest.mark.integration


@pytest.fixture()
def private(tmp_path: Path, redis_up: None) -> Iterator[tuple[Settings, JobStore]]:
    """Settings and a store of a namespace of this test alone: a pass of the reaper
    sees only the jobs the test made."""
    s = make_settings(tmp_path, "-reaper")
    jobs = get_job_store(s)
    yield s, jobs
    jobs.purge_namespace()


def test_reaper_requeues_fails_and_cancels_orphans(
    private: tuple[Settings, JobStore]
) -> None:
    """One pass: an orphan under max_attempts goes back to the queue (and its task is
    sent), one at max_attempts fails ``worker-lost``, one with a cancel request ends
    canceled; a job with a live lease is left alone."""
    wsettings, jobs = private
    sent: list[str] = []
    r = reaper.Reaper(wsettings, jobs, lambda rec, s: sent.append(rec.id), "test")
    orphan, spent, cancel, alive = (sleep_job(jobs, seconds=1) for _ in range(4))
    for rec in (orphan, spent, cancel, alive):
        leases.claim(jobs, rec.id, "dead-worker", lease_seconds=30)
    for _ in range(wsettings.max_attempts - 1):  # `spent` was started max_attempts times
        jobs.drop_lease(spent.id)
        leases.claim(jobs, spent.id, "dead-worker", lease_seconds=30)
    jobs.r.set(jobs.keys.cancel(cancel.id), "1")
    for rec in (orphan, spent, cancel):
        jobs.drop_lease(rec.id)
    jobs.release_reaper_lock()
    r.tick()
    assert jobs.get(orphan.id).status is JobStatus.queued and sent == [orphan.id]  # type: ignore[union-attr]
    lost = jobs.get(spent.id)
    assert lost is not None and lost.status is JobStatus.failed and lost.error is not None
    assert lost.error["code"] == "worker-lost" and lost.error["attempts"] == 3
    assert jobs.get(cancel.id).status is JobStatus.canceled  # type: ignore[union-attr]
    assert jobs.get(alive.id).status is JobStatus.running  # type: ignore[union-attr]
    # one reaper at a time: another owner does not get the lock while it is held
    other = reaper.Reaper(wsettings, jobs, lambda rec, s: None, "other")
    assert other.tick() == {}


def test_reaper_resends_queued_jobs_after_a_redis_restart(
    private: tuple[Settings, JobStore]
) -> None:
    """A restart is a new ``run_id``; queued jobs' messages may be lost with the AOF's
    last second, so they are sent again (duplicates are harmless: claims)."""
    wsettings, jobs = private
    sent: list[str] = []
    r = reaper.Reaper(wsettings, jobs, lambda rec, s: sent.append(rec.id), "test")
    queued = sleep_job(jobs, seconds=1)
    jobs.release_reaper_lock()
    r.tick()  # first sight of this server: nothing to re-send
    assert queued.id not in sent
    jobs.r.set(jobs.keys.reaper_run_id, "a-previous-server")
    r.tick()
    if wsettings.scheduling == "fifo":
        assert queued.id in sent
    else:  # fair: a queued job in no set gets back in its tenant's line (no worker here)
        assert queued.id not in sent and jobs.is_pending(queued)


def test_reaper_resends_queued_jobs_whose_message_is_lost(tmp_path: Path, redis_up: None
                                                          ) -> None:
    """Production defaults, a namespace no worker serves, the broker's real state: a
    queued job is sent again only when its message is in no queue and taken by no
    worker lately, and only once per ``lost_message_seconds``."""
    # FIFO: every message in Celery's queue from the submit (fair scheduling's own
    # cases of lost messages: tests/worker/test_fair_scheduling.py)
    s = make_settings(tmp_path, "-lost", production=True, scheduling="fifo")
    jobs, limit = get_job_store(s), s.lost_message_seconds
    with contextlib.ExitStack() as stack:
        stack.callback(jobs.purge_namespace)
        lost = sleep_job(jobs, seconds=1)  # stored; its message popped and gone with a worker
        waiting = submit(jobs, JobRecord(tenant="t", kind="sleep", params={"n": 1}), s)
        taken = submit(jobs, JobRecord(tenant="t", kind="sleep", params={"n": 2}), s)
        fresh = sleep_job(jobs, seconds=2)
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
            backdate(jobs, rec, limit + 1)
        sent: list[str] = []
        r = reaper.Reaper(s, jobs, lambda rec, _s: sent.append(rec.id), "test")
        assert r.resend_lost() == 1 and sent == [lost.id]
        assert r.resend_lost() == 0  # re-sent just now: not again yet
        # a limit later: `lost` is still nowhere, `taken` was taken too long ago (its
        # worker died before starting it), `fresh` has now waited; `waiting` still waits
        sent.clear()
        later = time.time() + limit + 1
        assert r.resend_lost(now=later) == 3
        assert sorted(sent) == sorted([lost.id, taken.id, fresh.id])
        # a job that is no longer queued is forgotten
        jobs.update(lost.id, lambda rec: setattr(rec, "status", JobStatus.canceled))
        r.resend_lost(now=later)
        assert lost.id not in jobs.resent_times()


def test_abandoned_jobs_go_back_uncharged(private: tuple[Settings, JobStore]) -> None:
    """``lineup serve`` stopping: a job whose holder process is gone is re-queued at
    once, its attempt given back; one held elsewhere stays."""
    s, jobs = private
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    mine, elsewhere = sleep_job(jobs, seconds=1), sleep_job(jobs, seconds=1)
    leases.claim(jobs, mine.id, f"{socket.gethostname()}:{p.pid}", lease_seconds=30)
    leases.claim(jobs, elsewhere.id, "another-host:1", lease_seconds=30)
    assert reaper.requeue_abandoned(s, jobs) == 1
    back = jobs.get(mine.id)
    assert back is not None and back.status is JobStatus.queued and back.attempts == 0
    assert jobs.get(elsewhere.id).status is JobStatus.running  # type: ignore[union-attr]


def test_the_reapers_first_pass_migrates_the_key_layout(private: tuple[Settings, JobStore]
                                                         ) -> None:
    """Every API and worker starts a reaper; its first pass (not its start, which must
    work with Redis down) moves the old layout's keys."""
    s, jobs = private
    jobs.r.sadd(f"{jobs.ns}:psets:t", "cars")
    r = reaper.start_reaper(s, jobs, "test")
    r.stop()
    assert jobs.r.smembers(jobs.keys.prototype_sets("t")) == set()
    r.tick()
    assert jobs.r.smembers(jobs.keys.prototype_sets("t")) == {b"cars"}


def test_artifacts_of_expired_jobs_are_swept(jobs: JobStore, wsettings: Settings,
                                             tmp_path: Path) -> None:
    """results/<job>/ goes once the record is gone and the files are older than the
    record TTL; a job with a record, or with young files, keeps its files."""
    from lineup.store import LocalStore

    store = LocalStore(tmp_path / "store")
    live = sleep_job(jobs, seconds=1)
    old_t = time.time() - wsettings.result_ttl_seconds - 60
    for job_id in ("j_gone", live.id, "j_young"):
        store.put_bytes(f"results/{job_id}/lineup.glb", b"x")
        store.put_bytes(f"results/{job_id}/members/a.glb", b"y")
    for job_id in ("j_gone", live.id):
        for p in (tmp_path / "store" / "results" / job_id).rglob("*.glb"):
            os.utime(p, (old_t, old_t))
    assert reaper.sweep_expired_artifacts(wsettings, jobs, store) == 2
    left = {k.split("/")[1] for k in store.list("results/")}
    assert left == {live.id, "j_young"}
