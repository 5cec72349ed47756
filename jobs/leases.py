"""Leases of running jobs: the claim, the watch that renews them, the keeper.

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
* :class:`LeaseKeeper`, a thread of the worker's main process, does the same for the
  jobs of its pool children, which may hold the GIL for minutes.
* the finishing writes are **fenced** by the attempt
  (:meth:`~jobs.store.JobStore.mark_succeeded` ``attempt=``): a runner whose job was
  re-queued meanwhile cannot overwrite the record of the attempt that replaced it.

What happens to a job whose lease lapsed is :mod:`jobs.reaper`'s. Both talk to Redis
only through the store (:mod:`jobs.store.leases` holds the atomic operations).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import tempfile
import threading
import time
from pathlib import Path
from typing import Literal

from redis.exceptions import RedisError

from jobs.config import Settings
from jobs.periodic import Periodic
from jobs.problems import time_limit_problem
from jobs.store import Claim, JobStore, utcnow
from jobs.store.leases import lease_attempt, lease_holder_name

log = logging.getLogger("lineup.liveness")

ProcessState = Literal["alive", "dead", "unknown"]


def _process_state(pid: int) -> ProcessState:
    """What this machine says about ``pid``: a zombie (died, not yet reaped by the pool)
    is dead; ``unknown`` when ``/proc`` cannot say."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return "dead"
    except PermissionError:
        return "alive"
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return "dead" if fh.read().rsplit(")", 1)[-1].split()[0] in ("Z", "X") else "alive"
    except OSError:
        return "unknown"


def holder_is_dead(lease: str) -> bool:
    """Whether the lease's holder is a process of *this* machine that no longer exists.

    The fast path for a pool child that died (OOM, segfault, a poison job): Celery
    re-queues its task at once (``task_reject_on_worker_lost``) and the redelivery,
    usually on the same machine, need not wait for the lease to expire. Another
    machine's holder is never judged from here.
    """
    host, _, pid = lease_holder_name(lease).rpartition(":")
    if host != socket.gethostname() or not pid.isdigit():
        return False
    return _process_state(int(pid)) == "dead"


def running_marker(main_pid: int, child_pid: int) -> Path:
    """The local file in which a pool child says which job it runs (its main process's
    lease keeper reads it). Local, not in Redis: a kill -9 of Redis loses the last
    second of writes, and with it the child's "done" (the keeper's set, the lease's
    release), so the keeper renewed the lease of a job its live child no longer ran --
    "running" for ever; the file is the child's word that survives it."""
    return Path(tempfile.gettempdir()) / "lineup-running" / f"{main_pid}-{child_pid}"


def _marked_job(main_pid: int, child_pid: int) -> str | None:
    try:
        return running_marker(main_pid, child_pid).read_text().strip() or None
    except OSError:
        return None


def claim(jobs: JobStore, job_id: str, worker: str, lease_seconds: float) -> Claim:
    """Start one delivery of ``job_id`` if nobody else runs it (see the module doc)."""
    return jobs.claim_job(job_id, worker, lease_seconds, holder_is_dead)


def renew(jobs: JobStore, job_id: str, lease: str, lease_seconds: float) -> bool:
    """Extend our lease; ``False`` when it is no longer ours (the job was re-queued,
    finished or deleted). A lease that merely expired (a stalled renewal) is taken
    back when the record still names our attempt as the running one."""
    return jobs.renew_lease(job_id, lease, lease_seconds)


def release(jobs: JobStore, job_id: str, lease: str) -> None:
    """Give the lease back (best effort: it expires anyway)."""
    with contextlib.suppress(RedisError):
        jobs.release_lease(job_id, lease)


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
            with contextlib.suppress(OSError):
                marker = running_marker(os.getppid(), os.getpid())
                marker.parent.mkdir(parents=True, exist_ok=True)
                marker.write_text(self.job_id)
            with contextlib.suppress(RedisError):
                self.jobs.keep_job(socket.gethostname(), os.getppid(), self.job_id)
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
            with contextlib.suppress(OSError):
                running_marker(os.getppid(), os.getpid()).unlink()
            # Retried through a Redis outage: the keeper renews the lease of every kept
            # job whose holder process lives, and a pool process lives on after its
            # task. A job that ended while Redis was down (its last writes lost) stayed
            # kept, so its lease was renewed for ever and the reaper never re-queued it:
            # "running" for good (bench/reliability.py, ~1 run in 10 with a kill -9 of
            # Redis). Once it is unkept, the lease expires and the reaper re-queues it.
            deadline = time.monotonic() + 2 * self.s.lease_seconds
            while True:
                try:
                    self.jobs.unkeep_job(socket.gethostname(), os.getppid(), self.job_id)
                    break
                except RedisError:
                    if time.monotonic() >= deadline:
                        break
                    time.sleep(0.5)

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


class LeaseKeeper(Periodic):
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
        self.host, self.pid = socket.gethostname(), os.getpid()
        self._kill_at: dict[str, float] = {}

    def tick(self) -> None:
        for job_id in self.jobs.kept_jobs(self.host, self.pid):
            lease = self.jobs.lease_of(job_id)
            if lease is None:
                continue  # finished (the child removes it) or already lost
            pid_s = lease_holder_name(lease).rpartition(":")[2]
            if not pid_s.isdigit() or _process_state(int(pid_s)) != "alive":
                self.jobs.unkeep_job(self.host, self.pid, job_id)
                continue
            if _marked_job(self.pid, int(pid_s)) != job_id:
                # the live child runs another job or none (running_marker): its "done"
                # was lost with Redis's last second; the lease expires, the reaper
                # re-queues the job
                self.jobs.unkeep_job(self.host, self.pid, job_id)
                continue
            self.jobs.renew_lease(job_id, lease, self.s.lease_seconds, retake=False)
            self._enforce(job_id, int(pid_s), lease_attempt(lease))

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
