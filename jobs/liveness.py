"""Liveness of running jobs: leases, the watch that renews them, the reaper.

Celery's own redelivery of a dead worker's task waits for ``visibility_timeout``
(70 minutes by default, because it must exceed the longest job). We do not wait for
it. Every running job holds a **lease**, a Redis key with a short TTL::

    {ns}:lease:{job id}    "<attempt>|<worker>"   PX = Settings.lease_seconds

* :func:`claim` is the only way a delivery starts a job: in one WATCH/MULTI
  transaction it takes a ``queued`` job (or a ``running`` one whose lease is gone, or
  held by a process of this machine that no longer exists: its runner is dead) to
  ``running``, counts the attempt and sets the lease. A
  delivery that finds the lease held, or the job finished, does nothing -- so any
  number of duplicate messages (Celery's late redelivery, the reaper's re-send, a
  re-send after a Redis restart) run a job once at a time.
* :class:`JobWatch`, a thread beside the job, renews the lease every third of its
  TTL, polls the cancel flag every ``cancel_poll_seconds`` and watches the soft time
  limit. On a cancel or a deadline it ends the record itself and, when the job runs in
  a pool child, SIGKILLs that child after ``cancel_grace_seconds`` unless the job
  stopped by itself: a dense LAPACK solve cannot be interrupted any other way. (The
  pool replaces the child; the message it leaves behind finds a finished job.)
* the finishing writes are **fenced** by the attempt
  (:meth:`~jobs.records.JobStore.mark_succeeded` ``attempt=``): a runner whose job was
  re-queued meanwhile cannot overwrite the record of the attempt that replaced it.
* :class:`Reaper`, a thread in every worker's main process, one of them active at a
  time (``{ns}:reaper:lock``, ``SET NX PX``), looks every ``reaper_interval`` seconds
  at the jobs the records call ``running``: one without a lease is re-queued
  (``attempts < max_attempts``) or failed ``worker-lost``; one with a cancel request is
  canceled. When Redis restarted (its ``run_id`` changed) it also re-sends every
  ``queued`` job, whose message may have been lost with the unsynced tail of the AOF.
  And every ``lost_message_seconds / 3`` it looks for ``queued`` jobs whose message
  the broker no longer holds (:meth:`Reaper.resend_lost`): kombu's Redis transport
  pops a message (``BRPOP``) and only then records it as unacknowledged, so a worker
  SIGKILLed between the two loses it for good, and Celery has nothing to restore.

Redelivery time after a SIGKILL is therefore at most ``lease_seconds`` +
``reaper_interval`` + the time a free worker needs to pick the message up, whatever
``visibility_timeout`` is (measured in docs/queue.md).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import signal
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any, Literal, Self

from redis.exceptions import RedisError, WatchError

from jobs.catalog import ensure_builtin
from jobs.config import Settings
from jobs.dispatch import enqueue, requeue
from jobs.epoch import current_epoch
from jobs.problems import time_limit_problem, worker_lost_problem
from jobs.queue import broker_task_ids
from jobs.records import JobRecord, JobStatus, JobStore, utcnow
from jobs.runtime import get_store

log = logging.getLogger("lineup.liveness")

def _text(v: Any) -> str | None:
    return None if v is None else v.decode() if isinstance(v, bytes) else str(v)


ClaimOutcome = Literal["claimed", "missing", "finished", "held", "canceled"]

#: compare-and-renew: PEXPIRE only while the lease is still ours
_RENEW = """
local v = redis.call('GET', KEYS[1])
if v == ARGV[1] then redis.call('PEXPIRE', KEYS[1], ARGV[2]) return 1 end
if not v then return 0 end
return -1
"""
#: compare-and-delete
_RELEASE = """
if redis.call('GET', KEYS[1]) == ARGV[1] then return redis.call('DEL', KEYS[1]) end
return 0
"""


def lease_value(attempt: int, worker: str) -> str:
    return f"{attempt}|{worker}"


@dataclass(frozen=True)
class Claim:
    outcome: ClaimOutcome
    record: JobRecord | None
    #: the attempt number this delivery runs as (fences its finishing writes)
    attempt: int = 0
    lease: str = ""


def claim(jobs: JobStore, job_id: str, worker: str, lease_seconds: float) -> Claim:
    """Start one delivery of ``job_id`` if nobody else runs it (see the module doc)."""
    key, lkey = jobs.job_key(job_id), jobs.lease_key(job_id)
    while True:
        with jobs.r.pipeline() as pipe:
            try:
                pipe.watch(key, lkey)
                raw = pipe.get(key)
                if raw is None:
                    pipe.unwatch()
                    return Claim("missing", None)
                rec = JobRecord.model_validate_json(raw)
                if rec.status.terminal:
                    pipe.unwatch()
                    return Claim("finished", rec)
                holder = _text(pipe.get(lkey))
                if rec.status is JobStatus.running and holder and not _holder_is_dead(holder):
                    pipe.unwatch()
                    return Claim("held", rec)
                if pipe.exists(jobs.cancel_key(job_id)):
                    pipe.unwatch()
                    return Claim("canceled", rec)
                old = rec.model_copy(deep=True)
                rec.status = JobStatus.running
                rec.attempts += 1
                rec.started_at = utcnow()
                rec.stage = "starting"
                rec.worker = worker
                rec.updated_at = utcnow()
                value = lease_value(rec.attempts, worker)
                pipe.multi()
                pipe.set(key, rec.model_dump_json())
                pipe.set(lkey, value, px=int(lease_seconds * 1000))
                jobs.change_writes(pipe, old, rec)  # indexes, live event: as update()
                pipe.execute()
                return Claim("claimed", rec, rec.attempts, value)
            except WatchError:
                continue


def _holder_is_dead(lease: str) -> bool:
    """Whether the lease's holder is a process of *this* machine that no longer exists.

    The fast path for a pool child that died (OOM, segfault, a poison job): Celery
    re-queues its task at once (``task_reject_on_worker_lost``) and the redelivery,
    usually on the same machine, need not wait for the lease to expire. Another
    machine's holder is never judged from here.
    """
    worker = lease.split("|", 1)[-1]
    host, _, pid = worker.rpartition(":")
    if host != socket.gethostname() or not pid.isdigit():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    try:  # a zombie (died, not yet reaped by the pool) is dead too
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[-1].split()[0] in ("Z", "X")
    except OSError:
        return False


def renew(jobs: JobStore, job_id: str, lease: str, lease_seconds: float) -> bool:
    """Extend our lease; ``False`` when it is no longer ours (the job was re-queued,
    finished or deleted). A lease that merely expired (a stalled renewal) is taken
    back when the record still names our attempt as the running one."""
    lkey = jobs.lease_key(job_id)
    got = int(jobs.r.eval(_RENEW, 1, lkey, lease, int(lease_seconds * 1000)))
    if got == 1:
        return True
    if got == -1:
        return False
    rec = jobs.get(job_id)
    attempt = int(lease.split("|", 1)[0])
    if rec is None or rec.status is not JobStatus.running or rec.attempts != attempt:
        return False
    return bool(jobs.r.set(lkey, lease, px=int(lease_seconds * 1000), nx=True))


def release(jobs: JobStore, job_id: str, lease: str) -> None:
    with contextlib.suppress(RedisError):
        jobs.r.eval(_RELEASE, 1, jobs.lease_key(job_id), lease)


# --------------------------------------------------------------------------- the watch


class JobWatch:
    """The thread beside a running job (see the module docstring).

    Args:
        jobs, job_id, attempt, lease: what :func:`claim` returned.
        settings: ``lease_seconds``, ``cancel_poll_seconds``, ``cancel_grace_seconds``,
            ``task_soft_time_limit``.
        killable: the job runs in a process that may be SIGKILLed (a Celery pool
            child); otherwise cancel and deadline stay cooperative (in-process tests).
    """

    def __init__(
        self, jobs: JobStore, job_id: str, attempt: int, lease: str, settings: Settings,
        *, killable: bool = False,
    ) -> None:
        self.jobs, self.job_id, self.attempt, self.lease = jobs, job_id, attempt, lease
        self.s = settings
        self.killable = killable
        self.deadline = time.monotonic() + settings.task_soft_time_limit
        self.lost = threading.Event()  # the lease went to someone else
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=f"watch-{job_id}", daemon=True)

    def __enter__(self) -> JobWatch:
        if self.killable:  # a pool child: its worker's main process keeps the lease too
            with contextlib.suppress(RedisError):
                self.jobs.r.sadd(keeper_key(self.jobs, os.getppid()), self.job_id)
        self._thread.start()
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self._done.set()
        self._thread.join(timeout=5)
        if exc_type is None:
            release(self.jobs, self.job_id, self.lease)
        # else the process is being torn down (SIGTERM of a shutting-down pool): the
        # lease stays until its TTL, so whoever stops the worker can hand the job back
        # uncharged (requeue_abandoned) before the reaper sees it
        if self.killable:
            with contextlib.suppress(RedisError):
                self.jobs.r.srem(keeper_key(self.jobs, os.getppid()), self.job_id)

    def _loop(self) -> None:
        renew_every = self.s.lease_seconds / 3
        next_renew = time.monotonic() + renew_every
        while not self._done.wait(self.s.cancel_poll_seconds):
            try:
                now = time.monotonic()
                if now >= next_renew:
                    next_renew = now + renew_every
                    if not renew(self.jobs, self.job_id, self.lease, self.s.lease_seconds):
                        log.warning("lease lost: the job was re-queued or ended elsewhere")
                        self.lost.set()
                        self._stop_the_job("lost")
                        return
                if self.jobs.is_cancel_requested(self.job_id):
                    self.jobs.mark_canceled(self.job_id, attempt=self.attempt)
                    self._stop_the_job("canceled")
                    return
                if now >= self.deadline:
                    self.jobs.mark_failed(
                        self.job_id, time_limit_problem(self.s.task_soft_time_limit),
                        attempt=self.attempt,
                    )
                    self._stop_the_job("time-limit")
                    return
            except RedisError:  # Redis away for a moment: the lease has slack
                continue

    def _stop_the_job(self, why: str) -> None:
        """Give the job ``cancel_grace_seconds`` to stop at a progress report, then
        kill its process (the record is already final)."""
        if not self.killable or self._done.wait(self.s.cancel_grace_seconds):
            return
        log.info("stopping the job's process (%s)", why)
        release(self.jobs, self.job_id, self.lease)
        os.kill(os.getpid(), signal.SIGKILL)


# --------------------------------------------------------------------------- the keeper


def keeper_key(jobs: JobStore, main_pid: int) -> str:
    """The set of jobs the pool children of worker ``main_pid`` on this host run."""
    return jobs.system_key(f"keeper:{socket.gethostname()}:{main_pid}")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie (died, not yet reaped by the pool) is dead
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[-1].split()[0] not in ("Z", "X")
    except OSError:
        return False


class _Periodic:
    """A daemon thread calling :meth:`tick` every ``interval`` seconds until stopped;
    a Redis outage skips a pass, anything else is logged and never ends the thread."""

    interval: float
    name = "lineup-periodic"

    def __init__(self) -> None:
        self._halt = threading.Event()

    def start(self) -> Self:
        threading.Thread(target=self._loop, name=self.name, daemon=True).start()
        return self

    def stop(self) -> None:
        self._halt.set()

    def tick(self) -> Any:  # pragma: no cover - overridden
        raise NotImplementedError

    def _loop(self) -> None:
        while not self._halt.wait(self.interval):
            try:
                self.tick()
            except RedisError:  # Redis away: try again next pass
                continue
            except Exception:  # never let the thread die
                log.exception("%s pass failed", self.name)


class LeaseKeeper(_Periodic):
    """The worker main process's thread that keeps its pool children's leases.

    A pool child inside a long native call that holds the GIL (a dense ``eigh`` of a
    6000-vertex car runs minutes in LAPACK) cannot run its own :class:`JobWatch`
    thread, so the main process -- never busy computing -- renews the lease of every
    job a live child of its own runs, and enforces cancel and the soft time limit by
    SIGKILLing that child (after ``cancel_grace_seconds``). A SIGKILL of the whole
    worker stops this thread too: the leases then expire and the reaper re-queues.
    """

    name = "lineup-lease-keeper"

    def __init__(self, settings: Settings, jobs: JobStore) -> None:
        super().__init__()
        self.s, self.jobs = settings, jobs
        self.interval = settings.cancel_poll_seconds
        self.key = keeper_key(jobs, os.getpid())
        self._kill_at: dict[str, float] = {}

    def tick(self) -> None:
        r = self.jobs.r
        for raw in r.smembers(self.key):
            job_id = _text(raw) or ""
            lease = _text(r.get(self.jobs.lease_key(job_id)))
            if lease is None:
                continue  # finished (the child removes it) or already lost
            attempt_s, _, holder = lease.partition("|")
            pid_s = holder.rpartition(":")[2]
            if not pid_s.isdigit() or not _pid_alive(int(pid_s)):
                r.srem(self.key, job_id)
                continue
            pid, attempt = int(pid_s), int(attempt_s)
            r.eval(_RENEW, 1, self.jobs.lease_key(job_id), lease,
                   int(self.s.lease_seconds * 1000))
            self._enforce(job_id, pid, attempt)

    def _enforce(self, job_id: str, pid: int, attempt: int) -> None:
        """Cancel and the soft time limit, for a child that cannot do it itself."""
        now = time.monotonic()
        if job_id in self._kill_at:
            if now >= self._kill_at[job_id]:
                log.info("killing pool process %d of a stopped job", pid,
                         extra={"job_id": job_id})
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
                del self._kill_at[job_id]
            return
        if self.jobs.is_cancel_requested(job_id):
            self.jobs.mark_canceled(job_id, attempt=attempt)
        else:
            rec = self.jobs.get(job_id)
            if rec is None or rec.started_at is None:
                return
            if (utcnow() - rec.started_at).total_seconds() < self.s.task_soft_time_limit:
                return
            self.jobs.mark_failed(job_id, time_limit_problem(self.s.task_soft_time_limit),
                                  attempt=attempt)
        self._kill_at[job_id] = now + self.s.cancel_grace_seconds


def start_lease_keeper(settings: Settings, jobs: JobStore) -> LeaseKeeper:
    return LeaseKeeper(settings, jobs).start()


# --------------------------------------------------------------------------- the reaper


def requeue_orphan(
    jobs: JobStore, job_id: str, max_attempts: int, *, charge: bool = True
) -> str:
    """One ``running`` job without a lease: re-queue it, or end it. Returns what was
    done: ``requeued``, ``failed``, ``canceled`` or ``skipped`` (it has a lease again,
    or it is not running any more). ``charge=False`` (an orderly shutdown took the job
    away, not a fault): the attempt is given back."""
    # plain reads, no transaction: every write below is fenced by the attempt, so a
    # claim that slips in between makes them no-ops
    raw = jobs.r.get(jobs.job_key(job_id))
    if raw is None:
        jobs.r.srem(jobs.state_key("running"), job_id)  # index of a lost record
        return "skipped"
    rec = JobRecord.model_validate_json(raw)
    if rec.status is not JobStatus.running or jobs.r.exists(jobs.lease_key(job_id)):
        return "skipped"
    cancel = bool(jobs.r.exists(jobs.cancel_key(job_id)))
    if cancel:
        jobs.mark_canceled(job_id, attempt=rec.attempts)
        return "canceled"
    if charge and rec.attempts >= max_attempts:
        jobs.mark_failed(job_id, worker_lost_problem(rec.attempts, max_attempts),
                         attempt=rec.attempts)
        return "failed"

    def back_to_queue(r: JobRecord) -> None:
        if r.status is JobStatus.running and r.attempts == rec.attempts:
            r.status = JobStatus.queued
            r.stage = "re-queued: its worker stopped"
            r.worker = None
            if not charge:
                r.attempts = max(0, r.attempts - 1)

    got = jobs.update(job_id, back_to_queue)
    return "requeued" if got is not None and got.status is JobStatus.queued else "skipped"


class Reaper(_Periodic):
    """Re-queues jobs whose lease expired; one active at a time across all workers.

    Args:
        settings: ``reaper_interval``, ``max_attempts``, ``lease_seconds``.
        enqueue: sends a record's task again (``jobs.dispatch.enqueue``).
        owner: this process's name in the lock.
    """

    name = "lineup-reaper"

    def __init__(
        self, settings: Settings, jobs: JobStore, enqueue: Any, owner: str, *,
        store: Any = None, on_data_loss: Any = None, resend: Any = None,
    ) -> None:
        super().__init__()
        self.s, self.jobs, self.enqueue, self.owner = settings, jobs, enqueue, owner
        # queued jobs re-sent after a Redis restart go at the normal priority: a job
        # re-queued after losing its worker must not wait behind all of them
        self.resend = resend or enqueue
        self.interval = settings.reaper_interval
        self.store, self.on_data_loss = store, on_data_loss
        self.lock_key = jobs.system_key("reaper:lock")
        #: the Redis run_id last seen by any reaper (survives a restart with AOF)
        self.run_id_key = jobs.system_key("reaper:redis-run-id")
        #: job id -> unix time this reaper (or another) last re-sent its lost message
        self.resent_key = jobs.system_key("reaper:lost-resent")
        self.stats = {"requeued": 0, "failed": 0, "canceled": 0, "resent": 0, "lost": 0}
        self._next_sweep = time.monotonic() + 60.0  # not in the first minute of a start
        self._next_lost_check = time.monotonic()

    def _hold_lock(self) -> bool:
        ttl = int(self.s.reaper_interval * 2000)  # a dead holder blocks 2 passes at most
        r = self.jobs.r
        if r.set(self.lock_key, self.owner, nx=True, px=ttl):
            return True
        if _text(r.get(self.lock_key)) == self.owner:
            r.pexpire(self.lock_key, ttl)
            return True
        return False

    def tick(self) -> dict[str, int]:
        """One pass (public for tests): reconcile ``running`` records, and re-send the
        ``queued`` ones after a Redis restart. Every reaper also checks the epoch
        (:mod:`jobs.epoch`) and re-seeds after a data loss."""
        _, lost = current_epoch(self.jobs, self.store)
        if lost and self.on_data_loss is not None:
            self.on_data_loss()
        if not self._hold_lock():
            return {}
        done: dict[str, int] = {}
        restarted = self._redis_restarted()
        for raw in self.jobs.r.smembers(self.jobs.state_key("running")):
            job_id = _text(raw)
            if job_id is None or self.jobs.r.exists(self.jobs.lease_key(job_id)):
                continue
            what = requeue_orphan(self.jobs, job_id, self.s.max_attempts)
            if what == "requeued":
                rec = self.jobs.get(job_id)
                if rec is not None:
                    self.enqueue(rec, self.s)
                log.warning("job re-queued: its worker stopped renewing the lease",
                            extra={"job_id": job_id})
            if what != "skipped":
                done[what] = done.get(what, 0) + 1
                self.stats[what] += 1
        if self.store is not None and time.monotonic() >= self._next_sweep:
            self._next_sweep = time.monotonic() + ARTIFACT_SWEEP_INTERVAL
            done["artifacts_deleted"] = sweep_expired_artifacts(self.s, self.jobs, self.store)
        if restarted:
            for raw in self.jobs.r.smembers(self.jobs.state_key("queued")):
                rec = self.jobs.get(_text(raw) or "")
                if rec is not None and rec.status is JobStatus.queued:
                    self.resend(rec, self.s)
                    done["resent"] = done.get("resent", 0) + 1
                    self.stats["resent"] += 1
        elif time.monotonic() >= self._next_lost_check:
            self._next_lost_check = time.monotonic() + max(
                self.interval, self.s.lost_message_seconds / 3)
            if lost := self.resend_lost():
                done["lost"] = lost
                self.stats["lost"] += lost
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
        the queue (it has waited its turn); a duplicate is harmless (:func:`claim`).
        Returns how many were sent.
        """
        s, r = self.s, self.jobs.r
        now = time.time() if now is None else now
        ids = [i for i in (_text(x) for x in r.smembers(self.jobs.state_key("queued"))) if i]
        last = {_text(k) or "": float(v) for k, v in r.hgetall(self.resent_key).items()}
        if gone := set(last) - set(ids):  # no longer queued: forget our re-sends
            r.hdel(self.resent_key, *gone)
        suspects: list[JobRecord] = []
        raws = r.mget([self.jobs.job_key(i) for i in ids]) if ids else []
        for job_id, raw in zip(ids, raws, strict=True):
            if raw is None:
                continue
            rec = JobRecord.model_validate_json(raw)
            since = max(rec.updated_at.timestamp(), last.get(job_id, 0.0))
            if rec.status is JobStatus.queued and now - since >= s.lost_message_seconds:
                suspects.append(rec)
        if not suspects:
            return 0
        waiting, taken = broker_task_ids(s, r)
        sent = 0
        for rec in suspects:
            if rec.id in waiting or now - taken.get(rec.id, -math.inf) < s.lost_message_seconds:
                continue
            self.enqueue(rec, s)
            r.hset(self.resent_key, rec.id, now)
            sent += 1
            log.warning("job re-sent: its task message was lost", extra={"job_id": rec.id})
        return sent

    def _redis_restarted(self) -> bool:
        """Whether Redis restarted since the last pass: its ``run_id`` is new per start;
        the one we stored came back from the AOF (no stored one: first start, or the
        data is gone, and then there is nothing queued to re-send)."""
        run_id = str(self.jobs.r.info("server").get("run_id", ""))
        seen = _text(self.jobs.r.getset(self.run_id_key, run_id))
        return seen is not None and seen != run_id


def requeue_abandoned(settings: Settings, jobs: JobStore) -> int:
    """Re-queue, now and without charging an attempt, every running job whose lease
    holder is a dead process of this machine (``lineup serve`` after stopping its
    workers, before it stops Redis): the next start runs them first."""
    n = 0
    for raw in jobs.r.smembers(jobs.state_key("running")):
        job_id = _text(raw) or ""
        holder = _text(jobs.r.get(jobs.lease_key(job_id)))
        if holder is not None and not _holder_is_dead(holder):
            continue
        if holder is not None:
            jobs.r.delete(jobs.lease_key(job_id))
        if requeue_orphan(jobs, job_id, settings.max_attempts, charge=False) == "requeued":
            rec = jobs.get(job_id)
            if rec is not None:
                requeue(rec, settings)
                n += 1
    return n


#: Seconds between artifact sweeps of the active reaper.
ARTIFACT_SWEEP_INTERVAL = 3600.0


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
        if jobs.r.exists(jobs.job_key(job_id)):
            continue
        ages = [a for a in (store.age_seconds(k) for k in keys) if a is not None]
        if ages and min(ages) > settings.result_ttl_seconds:
            deleted += store.delete_prefix(f"results/{job_id}")
    if deleted:
        log.info("deleted %d artifact(s) of expired jobs", deleted)
    return deleted


def start_reaper(settings: Settings, jobs: JobStore, role: str) -> Reaper:
    """The reaper thread of a worker's main process or of an API process."""
    def reseed() -> None:
        if settings.register_builtin:
            ensure_builtin(settings)

    owner = f"{role}:{socket.gethostname()}:{os.getpid()}"
    return Reaper(settings, jobs, requeue, owner, store=get_store(settings),
                  on_data_loss=reseed, resend=enqueue).start()
