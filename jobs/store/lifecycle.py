"""A job record's life in Redis: create, read, list, change, delete.

Every read-modify-write of a record goes through :meth:`Lifecycle.update` (a
WATCH/MULTI transaction), so a worker's progress report and the API's cancel never
overwrite each other; and every transaction that changes a record adds
:meth:`Lifecycle.change_writes` to it, so the indexes, counters, the live event and
the webhook notifications can never disagree with the record.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable

from redis.client import Pipeline

from jobs import events
from jobs.store.counters import Counters
from jobs.store.fairsets import admit_writes, forget_writes, status_writes
from jobs.store.models import TERMINAL, JobRecord, JobStatus, lane, utcnow
from jobs.store.part import Writes, text

#: record ids read per MGET when listing
_CHUNK = 200


class Lifecycle(Counters):
    """Job records: the store's core part (the others read records through it)."""

    def _queued_key(self, kind: str) -> str:
        return self.keys.queued(lane(kind))

    def create(self, record: JobRecord, *, pending: bool = False) -> JobRecord:
        """Store a new record (status as given, normally ``queued``). ``pending``: a
        queued job waits in its tenant's pending set for the fair dispatcher
        (:mod:`jobs.store.fair`), in the same MULTI as the record."""
        key = self.keys.job(record.id)
        pipe = self.r.pipeline()
        pipe.set(key, record.model_dump_json())
        pipe.zadd(self.keys.tenant_jobs(record.tenant), {record.id: record.created_at.timestamp()})
        self._count_created(pipe, record.kind)
        if record.status.terminal:
            pipe.expire(key, self.ttl)
            self._count_finished(pipe, record.kind, record.status)
        else:
            pipe.sadd(self.keys.state(record.status.value), record.id)
            # the tenant's active jobs, scored by their estimate (quotas read it)
            pipe.zadd(self.keys.active(record.tenant), {record.id: record.estimate_s or 0.0})
            if record.status is JobStatus.queued:
                pipe.zadd(self._queued_key(record.kind), {record.id: time.time()})
                if pending:
                    admit_writes(pipe, self.keys, record)
        events.record_change(pipe, self.keys, self.ttl, None, record)
        pipe.execute()
        return record

    def get(self, job_id: str, tenant: str | None = None) -> JobRecord | None:
        """The record, or ``None`` if unknown (or owned by another tenant)."""
        raw = self.r.get(self.keys.job(job_id))
        if raw is None:
            return None
        rec = JobRecord.model_validate_json(raw)
        if tenant is not None and rec.tenant != tenant:
            return None
        return rec

    def exists(self, job_id: str) -> bool:
        """Whether the job still has a record (it expires ``ttl`` after the end)."""
        return bool(self.r.exists(self.keys.job(job_id)))

    def records(self, job_ids: list[str]) -> list[JobRecord | None]:
        """The records of ``job_ids`` in one round trip (``None``: gone)."""
        if not job_ids:
            return []
        raws = self.r.mget([self.keys.job(i) for i in job_ids])
        return [None if raw is None else JobRecord.model_validate_json(raw) for raw in raws]

    def ids_in_state(self, status: str) -> list[str]:
        """The ids the ``queued`` / ``running`` index holds (the reaper's work list)."""
        return [i for i in (text(x) for x in self.r.smembers(self.keys.state(status))) if i]

    def forget_in_state(self, status: str, job_id: str) -> None:
        """Drop an id from a state index (its record was lost by another path)."""
        self.r.srem(self.keys.state(status), job_id)

    def list(
        self, tenant: str, status: JobStatus | str | None = None, limit: int = 50, offset: int = 0
    ) -> list[JobRecord]:
        """The tenant's jobs, newest first, optionally of one status."""
        index = self.keys.tenant_jobs(tenant)
        ids = [text(i) or "" for i in self.r.zrevrange(index, 0, -1)]
        out: list[JobRecord] = []
        skipped = 0
        for chunk_start in range(0, len(ids), _CHUNK):
            chunk = ids[chunk_start : chunk_start + _CHUNK]
            recs = self.records(chunk)
            stale = [i for i, rec in zip(chunk, recs, strict=True) if rec is None]
            if stale:  # expired records: drop them from the index
                self.r.zrem(index, *stale)
            for rec in recs:
                if rec is None:
                    continue
                if status is not None and rec.status != JobStatus(status):
                    continue
                if skipped < offset:
                    skipped += 1
                    continue
                out.append(rec)
                if len(out) >= limit:
                    return out
        return out

    def queue_position(self, rec: JobRecord) -> int | None:
        """Jobs of the same queue queued before ``rec`` and not started (0 = next)."""
        if rec.status is not JobStatus.queued:
            return None
        rank = self.r.zrank(self._queued_key(rec.kind), rec.id)
        return None if rank is None else int(rank)

    def update(
        self, job_id: str, fn: Callable[[JobRecord], JobRecord | None],
        also: Callable[[Pipeline, JobRecord], None] | None = None,
    ) -> JobRecord | None:
        """Atomically apply ``fn`` to the record (WATCH/MULTI retry loop).

        ``fn`` changes the record in place (or returns a new one); returning ``None``
        from ``fn`` after changing nothing is fine. Status changes keep the
        ``state`` sets in step; ``also(pipe, record)`` adds writes to the same
        transaction. Returns the stored record, or ``None`` if unknown.
        """
        key = self.keys.job(job_id)

        def step(_: Pipeline, raw: bytes) -> tuple[JobRecord, Writes | None]:
            old = JobRecord.model_validate_json(raw)
            rec = old.model_copy(deep=True)
            got = fn(rec)
            # re-validate: fn assigns fields directly (status as a plain string ...)
            rec = JobRecord.model_validate((got or rec).model_dump())
            if rec == old:  # nothing changed: no write (and the TTL stays)
                return old, None
            rec.updated_at = utcnow()

            def writes(pipe: Pipeline) -> None:
                if old.status.terminal:
                    pipe.set(key, rec.model_dump_json(), keepttl=True)
                elif rec.status.terminal:
                    pipe.set(key, rec.model_dump_json(), ex=self.ttl)
                else:
                    pipe.set(key, rec.model_dump_json())
                self.change_writes(pipe, old, rec)
                if also is not None:
                    also(pipe, rec)

            return rec, writes

        return self.watched(key, step)

    def change_writes(self, pipe: Pipeline, old: JobRecord, rec: JobRecord) -> None:
        """Everything a record change writes besides the record itself, in its MULTI.

        The status indexes (state sets, the queue order, the tenant's active jobs, the fair
        scheduling's pending and in-flight sets), the
        finished counters and durations, the live event and webhook notifications. Every
        transaction that changes a stored record calls it (:meth:`update` and the claim
        of a lease, :meth:`jobs.store.leases.Leases.claim_job`), so no path can forget
        one of them.
        """
        job_id = rec.id
        if rec.status != old.status:
            pipe.srem(self.keys.state(old.status.value), job_id)
            pipe.zrem(self._queued_key(rec.kind), job_id)
            if rec.status is JobStatus.queued:  # back in the queue (the reaper)
                pipe.zadd(self._queued_key(rec.kind), {job_id: time.time()})
            if not rec.status.terminal:
                pipe.sadd(self.keys.state(rec.status.value), job_id)
            else:
                pipe.zrem(self.keys.active(rec.tenant), job_id)
                self._count_finished(pipe, rec.kind, rec.status)
                if rec.duration_s is not None:
                    self._observe_duration(pipe, rec.kind, rec.duration_s)
            status_writes(pipe, self.keys, old, rec)  # pending, dispatched, in flight
        # the live event and any webhook notification, in the same transaction
        events.record_change(pipe, self.keys, self.ttl, old, rec)

    def delete(self, job_id: str) -> None:
        rec = self.get(job_id)
        if rec is None:
            return
        self.r.delete(self.keys.job(job_id), self.keys.cancel(job_id))
        self.r.zrem(self.keys.tenant_jobs(rec.tenant), job_id)
        self.r.srem(self.keys.state(rec.status.value), job_id)
        self.r.zrem(self._queued_key(rec.kind), job_id)
        self.r.zrem(self.keys.active(rec.tenant), job_id)
        pipe = self.r.pipeline()
        forget_writes(pipe, self.keys, rec)
        pipe.execute()


def wait_for(
    store: Lifecycle,
    job_id: str,
    statuses: Iterable[JobStatus] = TERMINAL,
    timeout: float = 60.0,
    interval: float = 0.1,
) -> JobRecord:
    """Poll until the job reaches one of ``statuses`` (tests, CLI); TimeoutError if not."""
    want = set(statuses)
    deadline = time.monotonic() + timeout
    while True:
        rec = store.get(job_id)
        if rec is not None and rec.status in want:
            return rec
        if time.monotonic() > deadline:
            raise TimeoutError(f"job {job_id} still {rec.status if rec else 'missing'}")
        time.sleep(interval)
