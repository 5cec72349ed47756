"""Job records, and the mesh / prototype-set catalogue, kept in Redis.

This is the one record module both the API (``service/``) and the workers use. The
records are ours, not Celery's: an unknown job id is ``None`` (the API answers 404),
never Celery's ``PENDING``, and the records live in Redis, so they survive a restart
of the API or of every worker (Redis itself runs with AOF persistence).

Redis layout (``ns`` = ``Settings.namespace``)::

    {ns}:job:{id}                  JSON JobRecord
    {ns}:job:{id}:cancel           "1" once a cancel was requested
    {ns}:lease:{id}                "<attempt>|<host>:<pid>" while a worker runs the job
                                   (short TTL, renewed; jobs.liveness)
    {ns}:reaper:lock               the one active reaper; {ns}:reaper:redis-run-id
    {ns}:epoch                     JSON data epoch (jobs.epoch)
    {ns}:prepared:{tenant}         set of mesh keys whose bases this tenant prepared
    {ns}:jobs:{tenant}             sorted set of job ids by created_at (listing)
    {ns}:state:{queued|running}    set of job ids in that state (the metrics gauge)
    {ns}:cache:{tenant}:{key}      id of the tenant's succeeded job with that computation key
    {ns}:metrics:{name}            hashes of counters shared by the API and all workers
    {ns}:idem:{tenant}:{sha(key)}  JSON {"job_id", "body_hash"} (Idempotency-Key)
    {ns}:mesh:{tenant}:{mesh_id}   JSON MeshRecord
    {ns}:meshes:{tenant}           sorted set of mesh ids by created_at
    {ns}:pset:{tenant}:{name}      JSON PrototypeSetRecord
    {ns}:psets:{tenant}            set of prototype-set names

Every read-modify-write goes through a WATCH/MULTI transaction
(:meth:`JobStore.update`), so a worker's progress report and the API's cancel never
overwrite each other.

What a job carries (the contract between the API, which builds records, and
the worker's handlers, which run them). ``inputs`` hold artifact-store keys
(:func:`lineup.store.mesh_key`), ``params`` the normalized user parameters:

=================  ==============================================  ===========================
kind               inputs                                          params
=================  ==============================================  ===========================
``lineup``         ``style``: key; ``prototypes``: {name: key}      ``weights`` (MixWeights
                                                                   dict), ``method``,
                                                                   ``solver``, ``prototype_set``
``mix``            ``content``: key; ``style``: key                ``weights``, ``basis``,
                                                                   ``solver``
``basis``          ``mesh``: key                                   ``k``, ``laplacian``, ``mass``
``prototype-set``  ``members``: {name: key}                        ``set`` (name), ``k``,
                                                                   ``laplacian``, ``mass``
``stylization``    ``content``: {name: key}; ``style``: key|None   ``style`` (cube|... or
                                                                   "mesh"), ``method``
                                                                   (neural|cubic) + the
                                                                   StylizeParams or
                                                                   CubicParams fields set
``fit``            ``mesh``: key; ``template``: key;               FitParams fields,
                   ``prototypes``: {name: key}                     ``mesh_id``,
                                                                   ``prototype_set``,
                                                                   ``template`` (member name)
``sleep``          (test only)                                     ``seconds``, ``fail``
=================  ==============================================  ===========================

``result`` of a succeeded job: ``glb`` (key of the whole result), ``members``
({name: key of that member's GLB}), and extras (``metrics``, ``losses``, ``basis``;
a fit: ``mesh_id`` of the fitted mesh and ``report``; a line-up or mix whose style was
fitted first (``params["fit"] == "auto"``): ``fit_report``).
"""

from __future__ import annotations

import hashlib
import json
import time
import uuid
from collections.abc import Callable, Iterable
from datetime import UTC, datetime
from enum import StrEnum
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, Field
from redis import Redis
from redis.client import Pipeline
from redis.exceptions import WatchError

from jobs import events

T = TypeVar("T")
#: queues the writes of one optimistic transaction on a pipeline (see JobStore._watched)
Writes = Callable[[Pipeline], Any]

JobKind = Literal["lineup", "mix", "basis", "prototype-set", "stylization", "fit", "sleep"]

#: The tenant that owns the built-in meshes and prototype set; readable by every tenant.
BUILTIN_TENANT = "_builtin"
#: Name of the built-in car family's prototype set.
BUILTIN_SET = "builtin"


#: the statuses as a ``Literal`` (for API models); equal to :class:`JobStatus`'s values
JobStatusName = Literal["queued", "running", "succeeded", "failed", "canceled"]


class JobStatus(StrEnum):
    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    canceled = "canceled"

    @property
    def terminal(self) -> bool:
        return self in (JobStatus.succeeded, JobStatus.failed, JobStatus.canceled)


TERMINAL = frozenset({JobStatus.succeeded, JobStatus.failed, JobStatus.canceled})


def lane(kind: str) -> Literal["spectral", "neural"]:
    """The queue a job kind runs on (stylizations need the neural workers)."""
    return "neural" if kind == "stylization" else "spectral"


def utcnow() -> datetime:
    return datetime.now(UTC)


def new_job_id() -> str:
    """``j_`` + 10 hex digits of the creation time (Unix seconds) + 14 random ones.

    The time lets the API tell an id issued before a Redis data loss (410 ``job-lost``)
    from one that never existed (404) without keeping anything per id.
    """
    return f"j_{int(time.time()):010x}{uuid.uuid4().hex[:14]}"


def job_id_time(job_id: str) -> float | None:
    """Creation time (Unix seconds) encoded in a job id, ``None`` if it has none."""
    if len(job_id) != 26 or not job_id.startswith("j_"):
        return None
    try:
        return float(int(job_id[2:12], 16))
    except ValueError:
        return None


class JobError(BaseModel):
    """An RFC 9457 problem plus ``kind``: ``input`` (the user's data) or ``internal``."""

    model_config = {"extra": "allow"}

    type: str = "about:blank"
    title: str
    status: int
    detail: str
    code: str
    kind: Literal["input", "internal"]


class JobRecord(BaseModel):
    """One job, as stored in Redis and shown (mostly) by ``GET /v1/jobs/{id}``."""

    id: str = Field(default_factory=new_job_id)
    tenant: str
    kind: JobKind
    status: JobStatus = JobStatus.queued
    progress: float = Field(0.0, ge=0.0, le=1.0)
    stage: str = "queued"
    #: live details of the running stage (e.g. ``iteration``, ``loss`` for neural jobs)
    info: dict[str, Any] = Field(default_factory=dict)
    params: dict[str, Any] = Field(default_factory=dict)
    #: internal: artifact-store keys of the input meshes (see the table above)
    inputs: dict[str, Any] = Field(default_factory=dict)
    created_at: datetime = Field(default_factory=utcnow)
    started_at: datetime | None = None
    finished_at: datetime | None = None
    updated_at: datetime = Field(default_factory=utcnow)
    error: dict[str, Any] | None = None
    result: dict[str, Any] = Field(default_factory=dict)
    #: starts by a worker (redeliveries included); capped by Settings.max_attempts
    attempts: int = 0
    cache_key: str | None = None
    #: True when the result was reused from an earlier identical job (no computation)
    cache_hit: bool = False
    reused_from: str | None = None
    cancel_requested: bool = False
    worker: str | None = None
    #: predicted seconds of the whole computation (jobs.estimates), set at submit, and
    #: what is faster when that is long
    estimate_s: float | None = None
    estimate_note: str | None = None
    #: a one-off webhook notified when the job ends (its secret: jobs.webhooks)
    callback_url: str | None = None

    @property
    def duration_s(self) -> float | None:
        if self.started_at is None or self.finished_at is None:
            return None
        return (self.finished_at - self.started_at).total_seconds()


class MeshRecord(BaseModel):
    """An uploaded (or built-in) mesh in a tenant's catalogue."""

    id: str
    tenant: str
    name: str
    key: str  # artifact-store key (lineup.store.mesh_key(geometry_hash))
    geometry_hash: str
    topology_id: str
    n_vertices: int
    n_faces: int
    report: dict[str, Any] = Field(default_factory=dict)  # lineup.meshio.report() fields
    created_at: datetime = Field(default_factory=utcnow)
    #: a fitted mesh: the id of the mesh it was fitted onto, and the fit's quality report
    fitted_from: str | None = None
    fit_report: dict[str, Any] | None = None
    #: a mesh tessellated from STEP / IGES: lineup.cad.tessellate's report
    cad_report: dict[str, Any] | None = None


class PrototypeSetRecord(BaseModel):
    """A named family of meshes sharing one connectivity; bases computed once, reused."""

    name: str
    tenant: str
    members: dict[str, str]  # member name -> mesh id
    member_keys: dict[str, str]  # member name -> artifact-store key
    topology_id: str
    #: pending (not asked yet) | queued | running | ready | failed
    basis_status: str = "pending"
    basis_job_id: str | None = None
    basis_k: int | None = None
    builtin: bool = False
    created_at: datetime = Field(default_factory=utcnow)


def mesh_id_for(tenant: str, geometry_hash: str) -> str:
    """Tenant-scoped, content-addressed mesh id: same file twice -> same id; no leaks."""
    return "m_" + hashlib.sha256(f"{tenant}\x00{geometry_hash}".encode()).hexdigest()[:20]


def body_hash(body: Any) -> str:
    """Stable hash of a JSON-able request body (for Idempotency-Key comparisons)."""
    return hashlib.sha256(
        json.dumps(body, sort_keys=True, separators=(",", ":"), default=str).encode()
    ).hexdigest()


class JobStore:
    """Job records and the catalogue in Redis under ``namespace``.

    Args:
        redis: a client (``decode_responses`` either way).
        namespace: key prefix (``Settings.namespace``).
        ttl_seconds: finished jobs (and their cache entries) expire after this long.
    """

    def __init__(self, redis: Redis, namespace: str = "lineup", ttl_seconds: int = 7 * 86400):
        self.r = redis
        self.ns = namespace
        self.ttl = int(ttl_seconds)

    # ------------------------------------------------------------------ keys
    def _k(self, *parts: str) -> str:
        return ":".join((self.ns, *parts))

    def try_lock(self, name: str, ttl_seconds: int) -> bool:
        """Take the namespace-wide lock ``name`` unless someone holds it (expires by itself)."""
        return bool(self.r.set(self._k("lock", name), "1", nx=True, ex=ttl_seconds))

    def unlock(self, name: str) -> None:
        self.r.delete(self._k("lock", name))

    def is_locked(self, name: str) -> bool:
        return bool(self.r.exists(self._k("lock", name)))

    def queued_key(self, kind: str) -> str:
        return self._k("queued", lane(kind))

    def queue_position(self, rec: JobRecord) -> int | None:
        """Jobs of the same queue queued before ``rec`` and not started (0 = next)."""
        if rec.status is not JobStatus.queued:
            return None
        rank = self.r.zrank(self.queued_key(rec.kind), rec.id)
        return None if rank is None else int(rank)

    def record_key(self, job_id: str) -> str:
        """The Redis key of a job's record (readers that watch it: the event stream)."""
        return self._job_key(job_id)

    def _job_key(self, job_id: str) -> str:
        return self._k("job", job_id)

    # the keys jobs.liveness and jobs.epoch transact on (WATCH over several keys)
    def job_key(self, job_id: str) -> str:
        return self._job_key(job_id)

    def lease_key(self, job_id: str) -> str:
        return self._k("lease", job_id)

    def cancel_key(self, job_id: str) -> str:
        return self._k("job", job_id, "cancel")

    def state_key(self, status: str) -> str:
        return self._k("state", status)

    def system_key(self, name: str) -> str:
        """``{ns}:<name>`` for namespace-wide bookkeeping (epoch, reaper lock ...)."""
        return self._k(name)

    @staticmethod
    def _s(v: Any) -> str | None:
        if v is None:
            return None
        return v.decode() if isinstance(v, bytes) else str(v)

    def ping(self) -> bool:
        try:
            return bool(self.r.ping())
        except Exception:
            return False

    # ------------------------------------------------------------------ jobs
    def create(self, record: JobRecord) -> JobRecord:
        """Store a new record (status as given, normally ``queued``)."""
        pipe = self.r.pipeline()
        pipe.set(self._job_key(record.id), record.model_dump_json())
        pipe.zadd(self._k("jobs", record.tenant), {record.id: record.created_at.timestamp()})
        pipe.hincrby(self._k("metrics", "created"), record.kind, 1)
        if record.status.terminal:
            pipe.expire(self._job_key(record.id), self.ttl)
            pipe.hincrby(
                self._k("metrics", "finished"), f"{record.kind}|{record.status.value}", 1
            )
        else:
            pipe.sadd(self._k("state", record.status.value), record.id)
            # the tenant's active jobs, scored by their estimate (quotas read it)
            pipe.zadd(self.active_key(record.tenant), {record.id: record.estimate_s or 0.0})
            if record.status is JobStatus.queued:
                pipe.zadd(self.queued_key(record.kind), {record.id: time.time()})
        events.record_change(pipe, self.ns, self.ttl, None, record)
        pipe.execute()
        return record

    def get(self, job_id: str, tenant: str | None = None) -> JobRecord | None:
        """The record, or ``None`` if unknown (or owned by another tenant)."""
        raw = self.r.get(self._job_key(job_id))
        if raw is None:
            return None
        rec = JobRecord.model_validate_json(raw)
        if tenant is not None and rec.tenant != tenant:
            return None
        return rec

    def list(
        self, tenant: str, status: JobStatus | str | None = None, limit: int = 50, offset: int = 0
    ) -> list[JobRecord]:
        """The tenant's jobs, newest first, optionally of one status."""
        ids = [self._s(i) for i in self.r.zrevrange(self._k("jobs", tenant), 0, -1)]
        out: list[JobRecord] = []
        skipped = 0
        for chunk_start in range(0, len(ids), 200):
            chunk = ids[chunk_start : chunk_start + 200]
            raws = self.r.mget([self._job_key(i) for i in chunk])
            stale = [i for i, raw in zip(chunk, raws, strict=True) if raw is None]
            if stale:  # expired records: drop them from the index
                self.r.zrem(self._k("jobs", tenant), *stale)
            for raw in raws:
                if raw is None:
                    continue
                rec = JobRecord.model_validate_json(raw)
                if status is not None and rec.status != JobStatus(status):
                    continue
                if skipped < offset:
                    skipped += 1
                    continue
                out.append(rec)
                if len(out) >= limit:
                    return out
        return out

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
        key = self._job_key(job_id)

        def step(raw: bytes) -> tuple[JobRecord, Writes | None]:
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

        return self._watched(key, step)

    def change_writes(self, pipe: Pipeline, old: JobRecord, rec: JobRecord) -> None:
        """Everything a record change writes besides the record itself, in its MULTI.

        The status indexes (state sets, the queue order, the tenant's active jobs), the
        finished counters and durations, the live event and webhook notifications. Every
        transaction that changes a stored record calls it (:meth:`update` and
        :func:`jobs.liveness.claim`), so no path can forget one of them.
        """
        job_id = rec.id
        if rec.status != old.status:
            pipe.srem(self._k("state", old.status.value), job_id)
            pipe.zrem(self.queued_key(rec.kind), job_id)
            if rec.status is JobStatus.queued:  # back in the queue (the reaper)
                pipe.zadd(self.queued_key(rec.kind), {job_id: time.time()})
            if not rec.status.terminal:
                pipe.sadd(self._k("state", rec.status.value), job_id)
            else:
                pipe.zrem(self.active_key(rec.tenant), job_id)
                pipe.hincrby(self._k("metrics", "finished"), f"{rec.kind}|{rec.status.value}", 1)
                if rec.duration_s is not None:
                    self._observe_duration(pipe, rec.kind, rec.duration_s)
        # the live event and any webhook notification, in the same transaction
        events.record_change(pipe, self.ns, self.ttl, old, rec)

    def _watched(
        self, key: str, step: Callable[[bytes], tuple[T, Writes | None]]
    ) -> T | None:
        """Optimistic read-modify-write of ``key`` (the WATCH/MULTI retry loop).

        ``step(raw)`` returns ``(result, writes)``; ``writes(pipe)`` queues the changes,
        run in one MULTI/EXEC that fails if ``key`` changed since the read -- then the
        whole step runs again on the new value. ``writes=None``: nothing to write.
        Returns ``None`` when the key does not exist.
        """
        while True:
            with self.r.pipeline() as pipe:
                try:
                    pipe.watch(key)
                    raw = pipe.get(key)
                    if raw is None:
                        pipe.unwatch()
                        return None
                    result, writes = step(raw)
                    if writes is None:
                        pipe.unwatch()
                        return result
                    pipe.multi()
                    writes(pipe)
                    pipe.execute()
                    return result
                except WatchError:
                    continue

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

        Workers start jobs through :func:`jobs.liveness.claim` (exclusive, a short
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
                pipe.set(self.lease_key(rec.id), f"{rec.attempts}|{worker or 'manual'}",
                         px=int(lease_seconds * 1000))

        return self.update(job_id, fn, lease)

    @staticmethod
    def _stale(rec: JobRecord, attempt: int | None) -> bool:
        """A finishing write that must not land: the job ended already, or ``attempt``
        (the runner's) is not the attempt the record now runs (it was re-queued and
        taken over; see :mod:`jobs.liveness`)."""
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
                pipe.set(self._k("cache", rec.tenant, rec.cache_key), rec.id, ex=self.ttl)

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

    def request_cancel(self, job_id: str, tenant: str | None = None) -> JobRecord | None:
        """Ask for a job to stop: a queued job is canceled at once, a running one at its
        next stage boundary (the worker checks :meth:`is_cancel_requested`). Finished
        jobs are returned unchanged. ``None`` if unknown / another tenant's."""
        rec = self.get(job_id, tenant)
        if rec is None:
            return None
        if rec.status.terminal:
            return rec
        self.r.set(self._k("job", job_id, "cancel"), "1", ex=self.ttl)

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
        return bool(self.r.exists(self._k("job", job_id, "cancel")))

    def delete(self, job_id: str) -> None:
        rec = self.get(job_id)
        if rec is None:
            return
        self.r.delete(self._job_key(job_id), self._k("job", job_id, "cancel"))
        self.r.zrem(self._k("jobs", rec.tenant), job_id)
        self.r.srem(self._k("state", rec.status.value), job_id)
        self.r.zrem(self.queued_key(rec.kind), job_id)
        self.r.zrem(self.active_key(rec.tenant), job_id)

    # ------------------------------------------------------------------ quotas
    def active_key(self, tenant: str) -> str:
        return self._k("active", tenant)

    def tenant_usage(self, tenant: str) -> tuple[int, float]:
        """``(jobs, estimated seconds)`` the tenant has queued or running right now.

        Entries whose record ended or vanished by another path (a Redis restart, a
        record deleted) are dropped on the way, so a quota never counts ghosts.
        """
        entries = [(self._s(i), float(s)) for i, s in
                   self.r.zrange(self.active_key(tenant), 0, -1, withscores=True)]
        # one round trip for all records (this runs on every job POST)
        raws = self.r.mget([self._job_key(i) for i, _ in entries]) if entries else []
        count, seconds, stale = 0, 0.0, []
        for (job_id, score), raw in zip(entries, raws, strict=True):
            rec = None if raw is None else JobRecord.model_validate_json(raw)
            if rec is None or rec.status.terminal:
                stale.append(job_id)
                continue
            count += 1
            seconds += score
        if stale:
            self.r.zrem(self.active_key(tenant), *stale)
        return count, seconds

    # ------------------------------------------------------------------ computation cache
    def find_cached(self, cache_key: str, tenant: str) -> JobRecord | None:
        """The tenant's succeeded job with this computation key, if it still exists.

        Scoped by tenant so a reused record never names another tenant's job (the
        eigenbases underneath are shared across tenants by content in BasisCache).
        """
        job_id = self._s(self.r.get(self._k("cache", tenant, cache_key)))
        if job_id is None:
            return None
        rec = self.get(job_id, tenant)
        if rec is None or rec.status is not JobStatus.succeeded:
            return None
        return rec

    # ------------------------------------------------------------------ idempotency
    def _idem_key(self, tenant: str, key: str) -> str:
        return self._k("idem", tenant, hashlib.sha256(key.encode()).hexdigest()[:32])

    def get_idempotency(self, tenant: str, key: str) -> tuple[str, str] | None:
        """``(job_id, body_hash)`` stored for this tenant's Idempotency-Key, or ``None``."""
        raw = self.r.get(self._idem_key(tenant, key))
        if raw is None:
            return None
        d = json.loads(raw)
        return d["job_id"], d["body_hash"]

    # ------------------------------------------------------------------ prepared bases
    def mark_prepared(self, tenant: str, mesh_keys: Iterable[str]) -> None:
        """Record that ``tenant`` had bases computed (or found) for these meshes, so
        ``/v1/preview`` readiness reflects only what this tenant prepared -- the basis
        cache underneath is shared by content, which must not become an oracle."""
        keys = [k for k in mesh_keys if isinstance(k, str)]
        if keys:
            self.r.sadd(self._k("prepared", tenant), *keys)

    def is_prepared(self, tenant: str, mesh_key: str) -> bool:
        return bool(self.r.sismember(self._k("prepared", tenant), mesh_key))

    def clear_idempotency(self, tenant: str, key: str) -> None:
        """Forget a key whose request failed before its job existed."""
        self.r.delete(self._idem_key(tenant, key))

    def set_idempotency(
        self, tenant: str, key: str, job_id: str, body_hash_: str, ttl_seconds: int = 86400
    ) -> tuple[str, str]:
        """Remember the key -> job; if another request won the race, return *its* pair.

        (``SET NX``: the first writer wins, so two concurrent POSTs with one key end
        on one job; the loser should delete or cancel its own fresh record.)
        """
        ok = self.r.set(
            self._idem_key(tenant, key),
            json.dumps({"job_id": job_id, "body_hash": body_hash_}),
            nx=True,
            ex=ttl_seconds,
        )
        if ok:
            return job_id, body_hash_
        got = self.get_idempotency(tenant, key)
        return got if got is not None else (job_id, body_hash_)

    # ------------------------------------------------------------------ metrics
    DURATION_BUCKETS = (0.1, 0.5, 1, 2, 5, 10, 30, 60, 120, 300, 600, 1800, 3600)

    def _observe_duration(self, pipe: Any, kind: str, seconds: float) -> None:
        hk = self._k("metrics", "duration")
        for b in self.DURATION_BUCKETS:
            if seconds <= b:
                pipe.hincrby(hk, f"{kind}|{b}", 1)
        pipe.hincrby(hk, f"{kind}|+Inf", 1)
        pipe.hincrbyfloat(hk, f"{kind}|sum", seconds)

    def incr_counter(self, name: str, field: str = "", amount: int = 1) -> int:
        """Bump a named counter (e.g. ``cache_hits``/kind); kept in Redis so the API and
        every worker process count into one number."""
        return int(self.r.hincrby(self._k("metrics", name), field, amount))

    def counters(self, name: str) -> dict[str, float]:
        raw = self.r.hgetall(self._k("metrics", name))
        return {self._s(k): float(self._s(v)) for k, v in raw.items()}

    def state_counts(self) -> dict[str, int]:
        """Jobs now queued / running, and jobs ever finished per terminal status."""
        out = {s: int(self.r.scard(self._k("state", s))) for s in ("queued", "running")}
        for s in ("succeeded", "failed", "canceled"):
            out[s] = 0
        for field, n in self.counters("finished").items():
            out[field.split("|", 1)[1]] += int(n)
        return out

    # ------------------------------------------------------------------ mesh catalogue
    def put_mesh(self, rec: MeshRecord) -> MeshRecord:
        """Add a mesh record; if the same mesh exists already, return the stored one."""
        return self.add_mesh(rec)[0]

    def add_mesh(self, rec: MeshRecord) -> tuple[MeshRecord, bool]:
        """:meth:`put_mesh`, and whether *this* call created the record (``SET NX``: of
        any number of concurrent identical uploads exactly one gets ``True``)."""
        key = self._k("mesh", rec.tenant, rec.id)
        if self.r.set(key, rec.model_dump_json(), nx=True):
            self.r.zadd(self._k("meshes", rec.tenant), {rec.id: rec.created_at.timestamp()})
            return rec, True
        existing = self.get_mesh(rec.id, rec.tenant, builtin=False)
        return (existing if existing is not None else rec), False

    def get_mesh(self, mesh_id: str, tenant: str, *, builtin: bool = True) -> MeshRecord | None:
        """A tenant's mesh; built-in meshes are readable by every tenant."""
        raw = self.r.get(self._k("mesh", tenant, mesh_id))
        if raw is None and builtin and tenant != BUILTIN_TENANT:
            raw = self.r.get(self._k("mesh", BUILTIN_TENANT, mesh_id))
        return None if raw is None else MeshRecord.model_validate_json(raw)

    def list_meshes(
        self,
        tenant: str,
        topology_id: str | None = None,
        *,
        include_builtin: bool = False,
        limit: int = 1000,
    ) -> list[MeshRecord]:
        tenants = [tenant] + ([BUILTIN_TENANT] if include_builtin else [])
        out: list[MeshRecord] = []
        for t in tenants:
            ids = [self._s(i) for i in self.r.zrevrange(self._k("meshes", t), 0, -1)]
            if not ids:
                continue
            for raw in self.r.mget([self._k("mesh", t, i) for i in ids]):
                if raw is None:
                    continue
                m = MeshRecord.model_validate_json(raw)
                if topology_id is None or m.topology_id == topology_id:
                    out.append(m)
        return out[:limit]

    def delete_mesh(self, mesh_id: str, tenant: str) -> bool:
        """Remove a tenant's mesh record (the content-addressed blob may be shared and
        stays). Built-in meshes cannot be deleted through a tenant."""
        n = self.r.delete(self._k("mesh", tenant, mesh_id))
        self.r.zrem(self._k("meshes", tenant), mesh_id)
        return bool(n)

    # ------------------------------------------------------------------ prototype sets
    def put_prototype_set(self, rec: PrototypeSetRecord) -> PrototypeSetRecord:
        self.r.set(self._k("pset", rec.tenant, rec.name), rec.model_dump_json())
        self.r.sadd(self._k("psets", rec.tenant), rec.name)
        return rec

    def get_prototype_set(
        self, name: str, tenant: str, *, builtin: bool = True
    ) -> PrototypeSetRecord | None:
        """A tenant's set; the built-in set(s) are visible to everyone (tenant's own first)."""
        raw = self.r.get(self._k("pset", tenant, name))
        if raw is None and builtin and tenant != BUILTIN_TENANT:
            raw = self.r.get(self._k("pset", BUILTIN_TENANT, name))
        return None if raw is None else PrototypeSetRecord.model_validate_json(raw)

    def list_prototype_sets(
        self, tenant: str, *, include_builtin: bool = True
    ) -> list[PrototypeSetRecord]:
        tenants = [tenant] + ([BUILTIN_TENANT] if include_builtin and tenant != BUILTIN_TENANT
                              else [])
        out: list[PrototypeSetRecord] = []
        seen: set[str] = set()
        for t in tenants:
            names = sorted(self._s(n) for n in self.r.smembers(self._k("psets", t)))
            for n in names:
                if n in seen:
                    continue
                rec = self.get_prototype_set(n, t, builtin=False)
                if rec is not None:
                    out.append(rec)
                    seen.add(n)
        return out

    def update_prototype_set(
        self, name: str, tenant: str, fn: Callable[[PrototypeSetRecord], None]
    ) -> PrototypeSetRecord | None:
        key = self._k("pset", tenant, name)

        def step(raw: bytes) -> tuple[PrototypeSetRecord, Writes]:
            rec = PrototypeSetRecord.model_validate_json(raw)
            fn(rec)
            return rec, lambda pipe: pipe.set(key, rec.model_dump_json())

        return self._watched(key, step)

    def delete_prototype_set(self, name: str, tenant: str) -> bool:
        n = self.r.delete(self._k("pset", tenant, name))
        self.r.srem(self._k("psets", tenant), name)
        return bool(n)

    # ------------------------------------------------------------------ housekeeping
    def purge_namespace(self) -> int:
        """Delete every key of this namespace (tests); returns the count."""
        n = 0
        batch: list[Any] = []
        for k in self.r.scan_iter(match=f"{self.ns}:*", count=1000):
            batch.append(k)
            if len(batch) >= 500:
                n += self.r.delete(*batch)
                batch = []
        if batch:
            n += self.r.delete(*batch)
        return n


def wait_for(
    store: JobStore,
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
