"""The Redis side of leases: the claim transaction, compare-and-renew, the keepers' sets.

A running job holds ``{ns}:lease:{id}`` = ``"<attempt>|<host>:<pid>"`` with a short
TTL. What a lease *means* -- who may take a job, when a holder is dead, who renews --
is :mod:`jobs.leases`'s; this part only does the atomic operations on the keys, so
the key layout is used from the store alone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from redis.client import Pipeline

from jobs.store.lifecycle import Lifecycle
from jobs.store.models import JobRecord, JobStatus, utcnow
from jobs.store.part import Writes, text

ClaimOutcome = Literal["claimed", "missing", "finished", "held", "canceled"]

#: compare-and-renew: PEXPIRE only while the lease is still ours (1); 0: no lease;
#: -1: someone else's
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


def lease_attempt(lease: str) -> int:
    """The attempt a lease value was taken for."""
    return int(lease.split("|", 1)[0])


def lease_holder_name(lease: str) -> str:
    """The ``<host>:<pid>`` (or other worker name) a lease value names."""
    return lease.split("|", 1)[-1]


def _ms(seconds: float) -> int:
    return int(seconds * 1000)


@dataclass(frozen=True)
class Claim:
    outcome: ClaimOutcome
    record: JobRecord | None
    #: the attempt number this delivery runs as (fences its finishing writes)
    attempt: int = 0
    lease: str = ""


class Leases(Lifecycle):
    """Lease keys of running jobs and the keepers' sets of kept jobs."""

    def claim_job(
        self, job_id: str, worker: str, lease_seconds: float,
        holder_is_dead: Callable[[str], bool],
    ) -> Claim:
        """In one WATCH/MULTI transaction over the record and its lease: take a
        ``queued`` job (or a ``running`` one whose lease is gone or whose holder
        ``holder_is_dead``) to ``running``, count the attempt and set the lease."""
        key, lkey = self.keys.job(job_id), self.keys.lease(job_id)

        def step(pipe: Pipeline, raw: bytes) -> tuple[Claim, Writes | None]:
            rec = JobRecord.model_validate_json(raw)
            if rec.status.terminal:
                return Claim("finished", rec), None
            holder = text(pipe.get(lkey))
            if rec.status is JobStatus.running and holder and not holder_is_dead(holder):
                return Claim("held", rec), None
            if pipe.exists(self.keys.cancel(job_id)):
                return Claim("canceled", rec), None
            old = rec.model_copy(deep=True)
            rec.status = JobStatus.running
            rec.attempts += 1
            rec.started_at = utcnow()
            rec.stage = "starting"
            rec.worker = worker
            rec.updated_at = utcnow()
            value = lease_value(rec.attempts, worker)

            def writes(pipe: Pipeline) -> None:
                pipe.set(key, rec.model_dump_json())
                pipe.set(lkey, value, px=_ms(lease_seconds))
                self.change_writes(pipe, old, rec)  # indexes, live event: as update()

            return Claim("claimed", rec, rec.attempts, value), writes

        got = self.watched([key, lkey], step)
        return got if got is not None else Claim("missing", None)

    def renew_lease(self, job_id: str, lease: str, lease_seconds: float, *,
                    retake: bool = True) -> bool:
        """Extend ``lease`` if it is still the job's; ``False`` when it is no longer
        ours. ``retake``: a lease that merely expired (a stalled renewal) is taken
        back while the record still names its attempt as the running one."""
        lkey = self.keys.lease(job_id)
        got = int(self.r.eval(_RENEW, 1, lkey, lease, _ms(lease_seconds)))
        if got == 1:
            return True
        if got == -1 or not retake:
            return False
        rec = self.get(job_id)
        ours = (rec is not None and rec.status is JobStatus.running
                and rec.attempts == lease_attempt(lease))
        if not ours:
            return False
        return bool(self.r.set(lkey, lease, px=_ms(lease_seconds), nx=True))

    def release_lease(self, job_id: str, lease: str) -> None:
        """Delete the lease if it is still ``lease`` (compare-and-delete)."""
        self.r.eval(_RELEASE, 1, self.keys.lease(job_id), lease)

    def lease_of(self, job_id: str) -> str | None:
        """The job's lease value, ``None`` when nobody holds one."""
        return text(self.r.get(self.keys.lease(job_id)))

    def has_lease(self, job_id: str) -> bool:
        return bool(self.r.exists(self.keys.lease(job_id)))

    def drop_lease(self, job_id: str) -> None:
        """Delete the lease whoever holds it (its holder is known to be dead)."""
        self.r.delete(self.keys.lease(job_id))

    # ---------------------------------------------------------------- keepers
    def keep_job(self, host: str, main_pid: int, job_id: str) -> None:
        """Hand the lease of ``job_id`` to the keeper of worker ``main_pid`` on ``host``."""
        self.r.sadd(self.keys.keeper(host, main_pid), job_id)

    def unkeep_job(self, host: str, main_pid: int, job_id: str) -> None:
        self.r.srem(self.keys.keeper(host, main_pid), job_id)

    def kept_jobs(self, host: str, main_pid: int) -> list[str]:
        """The jobs whose leases the keeper of worker ``main_pid`` renews."""
        return [i for i in (text(x) for x in self.r.smembers(self.keys.keeper(host, main_pid)))
                if i]
