"""The reaper: what happens to jobs whose worker stopped, and to lost task messages.

:class:`Reaper`, a thread in every worker's main process and every API process, one
of them active at a time (``{ns}:reaper:lock``, ``SET NX PX``), looks every
``reaper_interval`` seconds at the jobs the records call ``running``: one without a
lease (:mod:`jobs.leases`) is re-queued (``attempts < max_attempts``) or failed
``worker-lost``; one with a cancel request is canceled. When Redis restarted (its
``run_id`` changed) it also re-sends every ``queued`` job, whose message may have been
lost with the unsynced tail of the AOF. And every ``lost_message_seconds / 3`` it looks
for ``queued`` jobs whose message the broker no longer holds
(:meth:`Reaper.resend_lost`): kombu's Redis transport pops a message (``BRPOP``) and
only then records it as unacknowledged, so a worker SIGKILLed between the two loses it
for good, and Celery has nothing to restore. Once an hour the active reaper also
deletes the artifacts of expired jobs (:func:`sweep_expired_artifacts`).

Redelivery time after a SIGKILL is therefore at most ``lease_seconds`` +
``reaper_interval`` + the time a free worker needs to pick the message up, whatever
``visibility_timeout`` is (measured in docs/queue.md). Every Redis operation goes
through the store; only the broker's own keys are read by :mod:`jobs.queue`.
"""

from __future__ import annotations

import logging
import math
import os
import socket
import time
from collections.abc import Callable
from typing import Any, Literal

from jobs.catalog import ensure_builtin
from jobs.config import Settings
from jobs.dispatch import LANES, dispatch_ready, enqueue, requeue, restore_queued
from jobs.epoch import current_epoch
from jobs.leases import holder_is_dead
from jobs.periodic import Periodic
from jobs.problems import worker_lost_problem
from jobs.queue import broker_task_ids
from jobs.runtime import get_store
from jobs.store import JobRecord, JobStatus, JobStore

log = logging.getLogger("lineup.liveness")

Reaped = Literal["requeued", "failed", "canceled", "skipped"]
#: sends a record's task (``jobs.dispatch.enqueue`` / ``requeue``)
Send = Callable[[JobRecord, Settings], Any]

#: Seconds between artifact sweeps of the active reaper.
ARTIFACT_SWEEP_INTERVAL = 3600.0


def requeue_orphan(
    jobs: JobStore, job_id: str, max_attempts: int, *, charge: bool = True
) -> Reaped:
    """One ``running`` job without a lease: re-queue it, or end it. Returns what was
    done: ``requeued``, ``failed``, ``canceled`` or ``skipped`` (it has a lease again,
    or it is not running any more). ``charge=False`` (an orderly shutdown took the job
    away, not a fault): the attempt is given back."""
    # plain reads, no transaction: every write below is fenced by the attempt, so a
    # claim that slips in between makes them no-ops
    rec = jobs.get(job_id)
    if rec is None:
        jobs.forget_in_state("running", job_id)  # index of a lost record
        return "skipped"
    if rec.status is not JobStatus.running or jobs.has_lease(job_id):
        return "skipped"
    if jobs.is_cancel_requested(job_id):
        jobs.mark_canceled(job_id, attempt=rec.attempts)
        return "canceled"
    if charge and rec.attempts >= max_attempts:
        jobs.mark_failed(job_id, worker_lost_problem(rec.attempts, max_attempts),
                         attempt=rec.attempts)
        return "failed"
    got = jobs.requeue(job_id, rec.attempts, "re-queued: its worker stopped", charge=charge)
    return "requeued" if got is not None and got.status is JobStatus.queued else "skipped"


class Reaper(Periodic):
    """Re-queues jobs whose lease expired; one active at a time across all workers.

    Args:
        settings: ``reaper_interval``, ``max_attempts``, ``lease_seconds``.
        enqueue: sends a record's task again (``jobs.dispatch.enqueue``).
        owner: this process's name in the lock.
    """

    name = "lineup-reaper"

    def __init__(
        self, settings: Settings, jobs: JobStore, enqueue: Send, owner: str, *,
        store: Any = None, on_data_loss: Callable[[], None] | None = None,
        resend: Send | None = None,
    ) -> None:
        super().__init__()
        self.s, self.jobs, self.enqueue, self.owner = settings, jobs, enqueue, owner
        # queued jobs re-sent after a Redis restart go at the normal priority: a job
        # re-queued after losing its worker must not wait behind all of them
        self.resend = resend or enqueue
        self.interval = settings.reaper_interval
        self.store, self.on_data_loss = store, on_data_loss
        self.stats = {"requeued": 0, "failed": 0, "canceled": 0, "resent": 0, "lost": 0}
        self._next_sweep = time.monotonic() + 60.0  # not in the first minute of a start
        self._next_lost_check = time.monotonic()
        self._migrated = False

    def _hold_lock(self) -> bool:
        # a dead holder blocks 2 passes at most
        return self.jobs.hold_reaper_lock(self.owner, int(self.s.reaper_interval * 2000))

    def _count(self, done: dict[str, int], what: str, n: int = 1) -> None:
        done[what] = done.get(what, 0) + n
        self.stats[what] += n

    def tick(self) -> dict[str, int]:
        """One pass (public for tests): reconcile ``running`` records, and re-send the
        ``queued`` ones after a Redis restart. Every reaper also checks the epoch
        (:mod:`jobs.epoch`) and re-seeds after a data loss."""
        if not self._migrated:
            # here and not only at start: a process that starts while Redis is down
            # must still start (and answer 503s), and migrates once Redis is back
            self.jobs.migrate_keys()
            self._migrated = True
        _, lost = current_epoch(self.jobs, self.store)
        if lost and self.on_data_loss is not None:
            self.on_data_loss()
        if not self._hold_lock():
            return {}
        done: dict[str, int] = {}
        restarted = self.jobs.redis_restarted()
        for job_id in self.jobs.ids_in_state("running"):
            if self.jobs.has_lease(job_id):
                continue
            what = requeue_orphan(self.jobs, job_id, self.s.max_attempts)
            if what == "requeued":
                rec = self.jobs.get(job_id)
                if rec is not None:
                    self.enqueue(rec, self.s)
                log.warning("job re-queued: its worker stopped renewing the lease",
                            extra={"job_id": job_id})
            if what != "skipped":
                self._count(done, what)
        if self.store is not None and time.monotonic() >= self._next_sweep:
            self._next_sweep = time.monotonic() + ARTIFACT_SWEEP_INTERVAL
            done["artifacts_deleted"] = sweep_expired_artifacts(self.s, self.jobs, self.store)
        if restarted:
            for job_id in self.jobs.ids_in_state("queued"):
                rec = self.jobs.get(job_id)
                # a pending job has no message to lose: it waits for its turn
                if (rec is not None and rec.status is JobStatus.queued
                        and restore_queued(self.jobs, self.s, rec, self.resend) != "pending"):
                    self._count(done, "resent")
        elif time.monotonic() >= self._next_lost_check:
            self._next_lost_check = time.monotonic() + max(
                self.interval, self.s.lost_message_seconds / 3)
            if lost := self.resend_lost():
                self._count(done, "lost", lost)
        if self.s.scheduling == "fair":
            # the backstop of the fair dispatcher: slots freed without a dispatch (a
            # worker killed, a record lost) and a window grown by a new worker
            for ln in LANES:
                self.jobs.prune_in_flight(ln)
            if sent := dispatch_ready(self.jobs, self.s):
                done["dispatched"] = sent
        return done

    def resend_lost(self, now: float | None = None) -> int:
        """Send again every ``queued`` job whose task message is gone (public for tests).

        A job is a suspect when it has been ``queued`` for ``lost_message_seconds``
        since its record last changed (its submit, or its re-queue) and since our last
        re-send of it; only then is the broker read (:func:`jobs.queue.broker_task_ids`,
        one pass over the queues and the unacknowledged hash). A suspect whose message
        waits in a queue is just behind others. One that a worker took less than
        ``lost_message_seconds`` ago is about to start. Anything else lost its message:
        a worker killed between popping it and recording it as taken (gone for good),
        one killed after taking it but before starting it (Celery would restore it
        only after ``visibility_timeout``, 70 min), or an API process that stopped
        between storing the record and sending the task. It is sent again ahead of
        the queue (it has waited its turn); a duplicate is harmless
        (:func:`jobs.leases.claim`). Under fair scheduling a *pending* job is no
        suspect (it has no message until its turn), the clock of an in-flight one
        starts when the dispatcher gave it out, and a job in no set at all is made
        pending again (:func:`jobs.dispatch.restore_queued`). Returns how many were
        sent or made pending.
        """
        s, jobs = self.s, self.jobs
        now = time.time() if now is None else now
        ids = jobs.ids_in_state("queued")
        last = jobs.resent_times()
        jobs.forget_resent(set(last) - set(ids))  # no longer queued: forget our re-sends
        queued = [r for r in jobs.records(ids) if r is not None and r.status is JobStatus.queued]
        states = jobs.fair_states(queued) if s.scheduling == "fair" else [(False, None)] * len(
            queued)
        suspects: list[JobRecord] = []
        for rec, (pending, flying_since) in zip(queued, states, strict=True):
            if pending:  # waits for its turn (fair scheduling): it has no message yet
                continue
            since = max(rec.updated_at.timestamp(), last.get(rec.id, 0.0), flying_since or 0.0)
            if now - since >= s.lost_message_seconds:
                suspects.append(rec)
        if not suspects:
            return 0
        # the broker's keys are Celery's: jobs.queue reads them on the store's client
        waiting, taken = broker_task_ids(s, jobs.r)
        sent = 0
        for rec in suspects:
            if rec.id in waiting or now - taken.get(rec.id, -math.inf) < s.lost_message_seconds:
                continue
            what = restore_queued(jobs, s, rec, self.enqueue)  # fair: maybe made pending
            jobs.note_resent(rec.id, now)
            sent += 1
            log.warning("job re-sent: its task message was lost" if what == "sent" else
                        "job made pending again: it was in no queue", extra={"job_id": rec.id})
        return sent


def requeue_abandoned(settings: Settings, jobs: JobStore) -> int:
    """Re-queue, now and without charging an attempt, every running job whose lease
    holder is a dead process of this machine (``lineup serve`` after stopping its
    workers, before it stops Redis): the next start runs them first."""
    n = 0
    for job_id in jobs.ids_in_state("running"):
        holder = jobs.lease_of(job_id)
        if holder is not None and not holder_is_dead(holder):
            continue
        if holder is not None:
            jobs.drop_lease(job_id)
        if requeue_orphan(jobs, job_id, settings.max_attempts, charge=False) == "requeued":
            rec = jobs.get(job_id)
            if rec is not None:
                requeue(rec, settings)
                n += 1
    return n


def sweep_expired_artifacts(settings: Settings, jobs: JobStore, store: Any) -> int:
    """Delete ``results/<job>/`` of every job whose record is gone (expired after
    ``result_ttl_days``, or deleted) once its newest file is older than that TTL too.

    The age check keeps the result of a job whose record was lost with Redis data for
    one more TTL (410 ``job-lost`` tells its owner; the files are not reachable
    through the API any more). Returns the number of files deleted.
    """
    by_job: dict[str, list[str]] = {}
    for key in store.list("results/"):
        parts = key.split("/")
        if len(parts) >= 3:
            by_job.setdefault(parts[1], []).append(key)
    deleted = 0
    for job_id, keys in by_job.items():
        if jobs.exists(job_id):
            continue
        ages = [a for a in (store.age_seconds(k) for k in keys) if a is not None]
        if ages and min(ages) > settings.result_ttl_seconds:
            deleted += store.delete_prefix(f"results/{job_id}")
    if deleted:
        log.info("deleted %d artifact(s) of expired jobs", deleted)
    return deleted


def start_reaper(settings: Settings, jobs: JobStore, role: str) -> Reaper:
    """The reaper thread of a worker's main process or of an API process.

    Its first pass also moves the keys an older layout wrote (:meth:`JobStore.migrate_keys`):
    every worker and every API with a reaper runs one (Redis down at start: once it is
    back).
    """
    def reseed() -> None:
        if settings.register_builtin:
            ensure_builtin(settings)

    owner = f"{role}:{socket.gethostname()}:{os.getpid()}"
    return Reaper(settings, jobs, requeue, owner, store=get_store(settings),
                  on_data_loss=reseed, resend=enqueue).start()
