"""Job records in the real Redis: create, read, list, change, cancel, survive."""

from __future__ import annotations

import threading

import pytest
from redis import Redis

from jobs.config import Settings
from jobs.store import JobStatus, JobStore
from tests.jobs.store.conftest import NewJob

pytestmark = pytest.mark.integration


def test_create_get_unknown_and_other_tenant(jobs: JobStore, new_job: NewJob) -> None:
    rec = jobs.create(new_job(params={"x": 1}))
    got = jobs.get(rec.id)
    assert got is not None and got.model_dump() == rec.model_dump()
    assert jobs.get(rec.id, "tenant-a") is not None
    # another tenant sees nothing, an unknown id is None (never "pending")
    assert jobs.get(rec.id, "tenant-b") is None
    assert jobs.get("j_doesnotexist") is None
    assert jobs.request_cancel(rec.id, "tenant-b") is None


def test_lifecycle_fields(jobs: JobStore, new_job: NewJob) -> None:
    rec = jobs.create(new_job())
    assert rec.status is JobStatus.queued and rec.attempts == 0
    r1 = jobs.mark_running(rec.id, worker="w1")
    assert r1 is not None and r1.status is JobStatus.running and r1.attempts == 1
    assert r1.started_at is not None and r1.worker == "w1"
    r2 = jobs.set_progress(rec.id, 0.25, "eigensolve", {"iteration": 3})
    assert r2 is not None
    assert (r2.progress, r2.stage, r2.info) == (0.25, "eigensolve", {"iteration": 3})
    # out-of-range fractions are clamped, not stored
    assert jobs.set_progress(rec.id, 7.0, "x").progress == 1.0  # type: ignore[union-attr]
    done = jobs.mark_succeeded(rec.id, {"glb": "results/x/lineup.glb"})
    assert done is not None and done.status is JobStatus.succeeded and done.progress == 1.0
    assert done.finished_at is not None and done.finished_at >= done.started_at  # type: ignore[operator]
    # terminal is final: no more progress, no failing, no cancel
    assert jobs.set_progress(rec.id, 0.1, "late").status is JobStatus.succeeded  # type: ignore[union-attr]
    assert jobs.mark_failed(rec.id, {"code": "x"}).status is JobStatus.succeeded  # type: ignore[union-attr]
    assert jobs.request_cancel(rec.id).status is JobStatus.succeeded  # type: ignore[union-attr]
    # a finished record expires (result_ttl_days), a running one does not
    assert 0 < jobs.r.ttl(jobs.keys.job(rec.id)) <= jobs.ttl
    other = jobs.create(new_job())
    assert jobs.r.ttl(jobs.keys.job(other.id)) == -1


def test_list_by_tenant_and_status(jobs: JobStore, new_job: NewJob) -> None:
    t = "tenant-list"
    ids = [jobs.create(new_job(t)).id for _ in range(5)]
    jobs.mark_running(ids[1])
    jobs.mark_failed(ids[1], {"code": "boom", "kind": "internal"})
    listed = [r.id for r in jobs.list(t)]
    assert listed == ids[::-1]  # newest first
    assert [r.id for r in jobs.list(t, status="failed")] == [ids[1]]
    assert [r.id for r in jobs.list(t, limit=2)] == ids[::-1][:2]
    assert [r.id for r in jobs.list(t, limit=2, offset=2)] == ids[::-1][2:4]
    assert jobs.list("tenant-nobody") == []


def test_cancel_queued_is_immediate(jobs: JobStore, new_job: NewJob) -> None:
    rec = jobs.create(new_job())
    got = jobs.request_cancel(rec.id, "tenant-a")
    assert got is not None and got.status is JobStatus.canceled and got.cancel_requested
    assert jobs.is_cancel_requested(rec.id)
    running = jobs.create(new_job())
    jobs.mark_running(running.id)
    got = jobs.request_cancel(running.id)
    # a running job only gets the flag; the worker stops it at its next progress report
    assert got is not None and got.status is JobStatus.running and got.cancel_requested
    assert jobs.is_cancel_requested(running.id)


def test_requeue_is_fenced_by_the_attempt(jobs: JobStore, new_job: NewJob) -> None:
    rec = jobs.create(new_job())
    jobs.mark_running(rec.id)
    assert jobs.requeue(rec.id, 2, "back").status is JobStatus.running  # type: ignore[union-attr]
    back = jobs.requeue(rec.id, 1, "back", charge=False)
    assert back is not None and back.status is JobStatus.queued and back.attempts == 0
    assert jobs.queue_position(back) is not None and back.worker is None


def test_update_is_atomic_under_concurrency(jobs: JobStore, new_job: NewJob) -> None:
    """8 threads x 25 read-modify-writes each: no update is lost (WATCH/MULTI)."""
    rec = jobs.create(new_job(info={"n": 0}))

    def bump() -> None:
        for _ in range(25):
            jobs.update(rec.id, lambda r: r.info.__setitem__("n", r.info["n"] + 1))

    threads = [threading.Thread(target=bump) for _ in range(8)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert jobs.get(rec.id).info["n"] == 200  # type: ignore[union-attr]


def test_records_survive_a_new_connection(jobs: JobStore, wsettings: Settings,
                                          new_job: NewJob) -> None:
    """What an API restart sees: a fresh client and store object read the same history."""
    rec = jobs.create(new_job("tenant-restart"))
    jobs.mark_running(rec.id)
    jobs.mark_succeeded(rec.id, {"glb": "k"})
    fresh = JobStore(Redis.from_url(wsettings.redis_url), wsettings.namespace)
    got = fresh.get(rec.id)
    assert got is not None and got.status is JobStatus.succeeded and got.result == {"glb": "k"}
    assert [r.id for r in fresh.list("tenant-restart")] == [rec.id]


def test_every_change_is_an_event(jobs: JobStore, new_job: NewJob) -> None:
    """The stream of a job gets one entry per change, written with the record."""
    rec = jobs.create(new_job())
    jobs.mark_running(rec.id)
    jobs.set_progress(rec.id, 0.5, "mixing")
    jobs.mark_succeeded(rec.id, {})
    names = [f[b"event"] for _, f in jobs.r.xrange(jobs.keys.job_events(rec.id))]
    assert names == [b"status", b"status", b"stage", b"status"]
