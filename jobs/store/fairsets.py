"""The writes that keep the fair-scheduling sets (:mod:`jobs.store.fair`) in step with
the records: queued in the record's own MULTI by :class:`~jobs.store.lifecycle.Lifecycle`
(its create, every status change, its delete), so no path can forget one."""

from __future__ import annotations

import time

from redis.client import Pipeline

from jobs.store.keys import Keys
from jobs.store.models import JobRecord, JobStatus, lane


def admit_writes(pipe: Pipeline, k: Keys, rec: JobRecord) -> None:
    """Queue ``rec`` as pending for its tenant (in the caller's MULTI)."""
    ln = lane(rec.kind)
    pipe.zadd(k.pending(ln, rec.tenant), {rec.id: time.time()})
    # a tenant new to the ring has never been served: it goes first among equals
    pipe.zadd(k.pending_tenants(ln), {rec.tenant: 0}, nx=True)


def status_writes(pipe: Pipeline, k: Keys, old: JobRecord, rec: JobRecord) -> None:
    """The fair-scheduling sets after a status change (in the change's MULTI)."""
    ln = lane(rec.kind)
    if old.status is JobStatus.queued:  # started, canceled or failed: not waiting any more
        pipe.zrem(k.pending(ln, rec.tenant), rec.id)
        pipe.zrem(k.dispatched(ln), rec.id)
    if rec.status.terminal:  # its slot is free
        pipe.zrem(k.inflight(ln), rec.id)
        pipe.zrem(k.inflight_of(ln, rec.tenant), rec.id)


def forget_writes(pipe: Pipeline, k: Keys, rec: JobRecord) -> None:
    """Drop a deleted record from every fair-scheduling set."""
    ln = lane(rec.kind)
    for key in (k.pending(ln, rec.tenant), k.dispatched(ln), k.inflight(ln),
                k.inflight_of(ln, rec.tenant)):
        pipe.zrem(key, rec.id)
