"""The status changes of a job: progress, running, the three ends, and cancel.

Each is one :meth:`~jobs.store.lifecycle.Lifecycle.update`. The finishing writes
take the runner's ``attempt`` and are **fenced** by it: a runner whose job was
re-queued and taken over by another attempt cannot end the record of its successor
(:mod:`jobs.leases`).
"""

from __future__ import annotations

from typing import Any

from redis.client import Pipeline

from jobs.store.lifecycle import Lifecycle
from jobs.store.models import JobError, JobRecord, JobStatus, utcnow


class Transitions(Lifecycle):
    """Status changes of job records (see the module docstring)."""

    def set_progress(
        self, job_id: str, progress: float, stage: str, info: dict[str, Any] | None = None
    ) -> JobRecord | None:
        """Report progress of a running job (ignored once the job is terminal)."""

        def fn(rec: JobRecord) -> None:
            if rec.status.terminal:
                return
            rec.progress = min(1.0, max(0.0, float(progress)))
            rec.stage = stage
            if info is not None:
                rec.info = dict(info)

        return self.update(job_id, fn)

    def mark_running(
        self, job_id: str, worker: str | None = None, lease_seconds: float = 60.0
    ) -> JobRecord | None:
        """Mark a job running (``attempts += 1``) with a lease of ``lease_seconds``.

        Workers start jobs through :func:`jobs.leases.claim` (exclusive, a short
        lease that the job's watch renews); this direct form is for tools and tests
        that need a running record the reaper leaves alone for a while.
        """

        def fn(rec: JobRecord) -> None:
            if rec.status.terminal:
                return
            rec.status = JobStatus.running
            rec.attempts += 1
            rec.started_at = utcnow()
            rec.stage = "starting"
            rec.worker = worker

        def lease(pipe: Pipeline, rec: JobRecord) -> None:
            if rec.status is JobStatus.running:
                pipe.set(self.keys.lease(rec.id), f"{rec.attempts}|{worker or 'manual'}",
                         px=int(lease_seconds * 1000))

        return self.update(job_id, fn, lease)

    @staticmethod
    def _stale(rec: JobRecord, attempt: int | None) -> bool:
        """A finishing write that must not land: the job ended already, or ``attempt``
        (the runner's) is not the attempt the record now runs (it was re-queued and
        taken over; see :mod:`jobs.leases`)."""
        if rec.status.terminal:
            return True
        return attempt is not None and (rec.status is not JobStatus.running
                                        or rec.attempts != attempt)

    def mark_succeeded(
        self, job_id: str, result: dict[str, Any], *, reused_from: str | None = None,
        attempt: int | None = None,
    ) -> JobRecord | None:
        """End the job succeeded (``attempt``: only if that attempt still runs it)."""

        def fn(rec: JobRecord) -> None:
            if self._stale(rec, attempt):
                return
            now = utcnow()
            rec.status = JobStatus.succeeded
            rec.result = result
            rec.progress = 1.0
            rec.stage = "done"
            rec.started_at = rec.started_at or now
            rec.finished_at = now
            rec.error = None
            if reused_from is not None:
                rec.cache_hit = True
                rec.reused_from = reused_from

        def cache(pipe: Pipeline, rec: JobRecord) -> None:
            # in the same transaction: whoever sees the job succeeded finds it cached
            if rec.status is JobStatus.succeeded and rec.cache_key:
                pipe.set(self.keys.cache(rec.tenant, rec.cache_key), rec.id, ex=self.ttl)

        return self.update(job_id, fn, cache)

    def mark_failed(
        self, job_id: str, error: dict[str, Any] | JobError, *, attempt: int | None = None
    ) -> JobRecord | None:
        err = error.model_dump() if isinstance(error, JobError) else dict(error)

        def fn(rec: JobRecord) -> None:
            if self._stale(rec, attempt):
                return
            now = utcnow()
            rec.status = JobStatus.failed
            rec.error = err
            rec.stage = "failed"
            rec.started_at = rec.started_at or now
            rec.finished_at = now

        return self.update(job_id, fn)

    def mark_canceled(self, job_id: str, *, attempt: int | None = None) -> JobRecord | None:
        def fn(rec: JobRecord) -> None:
            if self._stale(rec, attempt):
                return
            rec.status = JobStatus.canceled
            rec.stage = "canceled"
            rec.finished_at = utcnow()

        return self.update(job_id, fn)

    def requeue(self, job_id: str, attempt: int, stage: str, *, charge: bool = True
                ) -> JobRecord | None:
        """Put a ``running`` job back in the queue if ``attempt`` still runs it (the
        reaper, for a job whose worker stopped). ``charge=False``: the attempt is given
        back (an orderly shutdown took the job away, not a fault)."""

        def fn(rec: JobRecord) -> None:
            if rec.status is JobStatus.running and rec.attempts == attempt:
                rec.status = JobStatus.queued
                rec.stage = stage
                rec.worker = None
                if not charge:
                    rec.attempts = max(0, rec.attempts - 1)

        return self.update(job_id, fn)

    def request_cancel(self, job_id: str, tenant: str | None = None) -> JobRecord | None:
        """Ask for a job to stop: a queued job is canceled at once, a running one at its
        next stage boundary (the worker checks :meth:`is_cancel_requested`). Finished
        jobs are returned unchanged. ``None`` if unknown / another tenant's."""
        rec = self.get(job_id, tenant)
        if rec is None:
            return None
        if rec.status.terminal:
            return rec
        self.r.set(self.keys.cancel(job_id), "1", ex=self.ttl)

        def fn(rec: JobRecord) -> None:
            if rec.status.terminal:
                return
            rec.cancel_requested = True
            if rec.status is JobStatus.queued:
                rec.status = JobStatus.canceled
                rec.stage = "canceled"
                rec.finished_at = utcnow()

        return self.update(job_id, fn)

    def is_cancel_requested(self, job_id: str) -> bool:
        return bool(self.r.exists(self.keys.cancel(job_id)))
