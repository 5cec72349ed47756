"""Typed results: the JSON objects of the API as ``TypedDict`` s.

They are plain dicts at run time (``job["status"]`` works, and so does JSON
round-tripping), typed for editors and type checkers. Fields the service adds later
arrive in the dicts as well; those listed here are the documented ones
(``openapi/openapi.json`` is the reference).
"""

from __future__ import annotations

from typing import Any, Literal, TypedDict

JobStatus = Literal["queued", "running", "succeeded", "failed", "canceled"]
TERMINAL_STATUSES: tuple[JobStatus, ...] = ("succeeded", "failed", "canceled")
WebhookEvent = Literal["job.succeeded", "job.failed", "job.canceled", "job.progress"]


class Problem(TypedDict, total=False):
    type: str
    title: str
    status: int
    detail: str
    code: str
    kind: str


class Job(TypedDict, total=False):
    id: str
    kind: str
    status: JobStatus
    progress: float
    stage: str
    created_at: str
    started_at: str | None
    finished_at: str | None
    estimated_seconds: float | None
    queue_position: int | None
    params: dict[str, Any]
    result: dict[str, Any]
    error: Problem | None
    info: dict[str, Any]
    cache_hit: bool
    reused_from: str | None
    callback_url: str | None


class JobEvent(TypedDict, total=False):
    """One Server-Sent Event of ``GET /v1/jobs/{id}/events`` (its ``data``)."""

    id: str
    status: JobStatus
    progress: float
    stage: str
    estimated_seconds: float | None
    queue_position: int | None


class Mesh(TypedDict, total=False):
    id: str
    name: str
    topology_id: str
    n_vertices: int
    n_faces: int
    builtin: bool


class PrototypeSet(TypedDict, total=False):
    name: str
    meshes: list[str]
    topology_id: str
    bases_ready: bool


class Webhook(TypedDict, total=False):
    id: str
    url: str
    events: list[WebhookEvent]
    description: str | None
    created_at: str
    secret: str  # only in the answer of the creating POST


class Delivery(TypedDict, total=False):
    id: str
    webhook_id: str | None
    event: WebhookEvent
    job_id: str
    status: Literal["pending", "delivered", "failed"]
    attempts: int
    last_status_code: int | None
    last_error: str | None
    created_at: str
    delivered_at: str | None
    next_attempt_at: str | None
