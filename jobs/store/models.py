"""The records the store keeps: jobs, their errors, meshes and prototype sets.

Plain pydantic models and the small functions that name them (ids, hashes, the queue
lane of a kind); no Redis here, so the API's models and the views can use them
without a connection.

What a job carries: ``inputs`` hold artifact-store keys (:func:`lineup.store.mesh_key`),
``params`` and ``result`` the typed models of its kind in :mod:`jobs.contract` (stored
here as their JSON dicts, so the store needs neither the models nor their imports).
"""

from __future__ import annotations

import hashlib
import json
import time
import uuid
from datetime import UTC, datetime
from enum import StrEnum
from typing import Any, Literal

from pydantic import BaseModel, Field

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
    #: a kind of the job contract (jobs.contract.job_kinds(): the registry checks it,
    #: so the store needs no list of kinds, test kinds included)
    kind: str
    status: JobStatus = JobStatus.queued
    progress: float = Field(0.0, ge=0.0, le=1.0)
    stage: str = "queued"
    #: live details of the running stage (e.g. ``iteration``, ``loss`` for neural jobs)
    info: dict[str, Any] = Field(default_factory=dict)
    params: dict[str, Any] = Field(default_factory=dict)
    #: internal: artifact-store keys of the input meshes (see the module's table)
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
    #: predicted peak bytes (jobs.budget), set at submit: the worker caps the job a
    #: little above it; and the peak the job's run reached (sampled by the worker)
    memory_estimate_bytes: int | None = None
    memory_peak_bytes: int | None = None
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
    #: lineup.meshio.repair_mesh's report on the mesh as stored (applied false: the blob
    #: is the mesh as uploaded; a fit or a stylization repairs it the same way on use)
    repair: dict[str, Any] | None = None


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
