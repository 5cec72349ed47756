"""The public view of a job: what ``GET /v1/jobs/{id}`` shows, its live events carry
and every webhook's ``data`` holds (one function, so the three never disagree).

Pydantic models only (no web framework): the API validates its answers with them and
the workers render webhook payloads with them.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, ValidationError, WithJsonSchema

from jobs.contract import JobKind, RouteInfo
from jobs.events import remaining
from jobs.store import JobRecord, JobStatusName

JOB_ID_EXAMPLE = "j_5d0c1f9a2b3e4d5f6a7b8c9d"

#: A job's kind as the API documents it: the public kinds. A test deployment's
#: test-only kinds (jobs.contract.testing) are shown too, but never documented.
ShownKind = Annotated[
    str, WithJsonSchema({"enum": list(get_args(JobKind)), "title": "Kind", "type": "string"})
]


class JobErrorPublic(BaseModel):
    """Why a job failed: RFC 9457 fields plus ``kind`` (input = your data, internal = ours)."""

    model_config = ConfigDict(extra="allow")

    type: str
    title: str
    status: int
    detail: str
    code: str
    kind: Literal["input", "internal"]


class JobPublic(BaseModel):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "id": JOB_ID_EXAMPLE,
                    "kind": "lineup",
                    "status": "running",
                    "progress": 0.4,
                    "stage": "basis sedan",
                    "info": {},
                    "params": {"method": "spectral", "prototype_set": "builtin"},
                    "created_at": "2026-01-01T12:00:00Z",
                    "started_at": "2026-01-01T12:00:01Z",
                    "finished_at": None,
                    "updated_at": "2026-01-01T12:00:03Z",
                    "attempts": 1,
                    "cache_hit": False,
                    "cancel_requested": False,
                    "reused_from": None,
                    "error": None,
                    "result": None,
                    "links": {"self": f"/v1/jobs/{JOB_ID_EXAMPLE}"},
                }
            ]
        }
    )

    id: str
    kind: ShownKind
    status: JobStatusName
    progress: float = Field(ge=0, le=1)
    stage: str
    info: dict[str, Any] = Field(description="Live details of the stage (iteration, losses).")
    params: dict[str, Any]
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    updated_at: datetime
    attempts: int
    cache_hit: bool = Field(description="The result was reused from an identical earlier job.")
    cancel_requested: bool = Field(
        False, description="DELETE was called; a running job stops at its next progress step."
    )
    reused_from: str | None
    error: JobErrorPublic | None
    result: JobResult | None
    links: dict[str, str]
    estimated_seconds: float | None = Field(
        None, description="Predicted seconds until the job ends (queued: its whole "
        "computation; running: what is left of it), from the measured cost model of its "
        "eigensolves; null when there is no estimate (cache hits, finished jobs).")
    queue_position: int | None = Field(
        None, description="While queued: how many jobs of its queue will start before it "
        "(0 = next): under fair scheduling the jobs already given to the workers' queue, "
        "then the other tenants' pending jobs of earlier turns; FIFO: the jobs queued "
        "before it that have not started.")
    estimate_note: str | None = Field(
        None, description="Set when the estimate is long: why, and what is faster.")
    callback_url: str | None = Field(
        None, description="The one-off webhook this job notifies when it ends.")
    callback_secret: str | None = Field(
        None, description="whsec_... secret of the callback's signatures; only in the 202 "
        "answer that created the job.")


class JobResult(BaseModel):
    """Links to a succeeded job's artifacts (relative URLs), plus small extras."""

    glb: str | None = Field(None, description="The whole result (a line-up scene) as GLB.")
    members: dict[str, str] = Field(default_factory=dict, description="Member name -> GLB URL.")
    losses_json: str | None = None
    losses_png: str | None = None
    metrics: dict[str, Any] | None = None
    route_info: RouteInfo | None = Field(
        None, description="A line-up's or mix's route (also in ``extra.route_info``).")
    extra: dict[str, Any] = Field(default_factory=dict)



def job_public(rec: JobRecord, *, queue_position: int | None = None,
               callback_secret: str | None = None) -> JobPublic:
    """The job as the API shows it (``queue_position`` comes from the queue's index)."""
    base = f"/v1/jobs/{rec.id}"
    result: JobResult | None = None
    if rec.status.value == "succeeded":
        r: dict[str, Any] = rec.result or {}
        members = r.get("members") or {}
        extra = {k: v for k, v in r.items()
                 if k not in ("glb", "members", "metrics", "losses", "losses_png")}
        result = JobResult(
            glb=f"{base}/result.glb" if r.get("glb") else None,
            members={name: f"{base}/members/{name}.glb" for name in members},
            losses_json=f"{base}/losses.json" if isinstance(r.get("losses"), str) else None,
            losses_png=f"{base}/losses.png" if isinstance(r.get("losses_png"), str) else None,
            metrics=r.get("metrics") if isinstance(r.get("metrics"), dict) else None,
            route_info=_route_info(r),
            extra=_with_deprecated_copies(
                {k: v for k, v in extra.items() if not _looks_like_key(v)}),
        )
    error = None
    if rec.error:
        e = dict(rec.error)
        e.setdefault("type", "about:blank")
        e.setdefault("title", "Job failed")
        e.setdefault("status", 500)
        e.setdefault("detail", "the job failed")
        e.setdefault("code", "internal-error")
        e.setdefault("kind", "internal")
        if e["kind"] not in ("input", "internal"):
            e["kind"] = "internal"
        error = JobErrorPublic.model_validate(e)
    links = {"self": base}
    if result is not None and result.glb:
        links["result"] = result.glb
    return JobPublic(
        id=rec.id,
        kind=rec.kind,
        status=rec.status.value,
        progress=rec.progress,
        stage=rec.stage,
        info=rec.info,
        params=rec.params,
        created_at=rec.created_at,
        started_at=rec.started_at,
        finished_at=rec.finished_at,
        updated_at=rec.updated_at,
        attempts=rec.attempts,
        cache_hit=rec.cache_hit,
        cancel_requested=rec.cancel_requested,
        reused_from=rec.reused_from,
        error=error,
        result=result,
        links=links,
        estimated_seconds=remaining(rec.estimate_s, rec.progress, rec.status.value),
        estimate_note=rec.estimate_note if not rec.status.terminal else None,
        queue_position=queue_position,
        callback_url=rec.callback_url,
        callback_secret=callback_secret,
    )


def _route_info(r: dict[str, Any]) -> RouteInfo | None:
    # a record written by an older worker may lack fields: it shows in extra only
    info = r.get("route_info", r.get("route"))
    try:
        return RouteInfo.model_validate(info) if isinstance(info, dict) else None
    except ValidationError:
        return None


def _with_deprecated_copies(extra: dict[str, Any]) -> dict[str, Any]:
    """A line-up's or mix's ``route_info`` also under its old key ``route`` (0.2.x,
    deprecated), and a result stored before the rename under its new one."""
    info = extra.get("route_info", extra.get("route"))
    if not isinstance(info, dict):
        return extra
    return {**extra, "route_info": info, "route": info}


def _looks_like_key(v: Any) -> bool:
    # artifact-store keys are internal; never show them
    return isinstance(v, str) and (v.startswith(("results/", "meshes/", "bases/")))
