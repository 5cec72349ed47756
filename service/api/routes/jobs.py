"""``/v1/jobs``: status, listing, cancel, and the result downloads.

An unknown job id -- or another tenant's -- is 404, never "pending": the records are
ours (:mod:`jobs.store`), not Celery's.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request, Response

from jobs.contract import JobKind
from jobs.store import JobRecord, JobStatusName
from lineup.meshio import export_mesh, load_mesh
from service.api.common import DataLossHeader, job_public, resolve_job
from service.api.deps import Ctx, Tenant
from service.core.downloads import content_disposition
from service.core.problems import ApiProblem, problem_responses
from service.models import JobList, JobPublic

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

_BINARY = {"schema": {"type": "string", "format": "binary"}}
_MEDIA = {"glb": "model/gltf-binary", "obj": "model/obj", "ply": "application/octet-stream"}


def _track(request: Request, job_id: str) -> None:
    request.state.job_id = job_id


@router.get(
    "",
    response_model=JobList,
    summary="List this tenant's jobs, newest first",
    responses=problem_responses(401, 422),
    dependencies=[DataLossHeader],
)
def list_jobs(
    tenant: Tenant,
    ctx: Ctx,
    status: Annotated[JobStatusName | None, Query()] = None,
    kind: Annotated[JobKind | None, Query()] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=100_000)] = 0,
) -> JobList:
    if kind is None:
        recs = ctx.jobs.list(tenant, status=status, limit=limit, offset=offset)
    else:
        recs = [r for r in ctx.jobs.list(tenant, status=status, limit=10_000) if r.kind == kind]
        recs = recs[offset : offset + limit]
    items = [job_public(r, queue_position=ctx.jobs.queue_position(r)) for r in recs]
    return JobList(items=items, count=len(items))


@router.get(
    "/{job_id}",
    response_model=JobPublic,
    summary="A job's status, progress, parameters, error and result links",
    responses=problem_responses(401, 404, 410),
)
async def get_job(job_id: str, request: Request, tenant: Tenant, ctx: Ctx) -> Response:
    # the endpoint clients poll: async (no thread-pool hop; the one Redis GET on a pooled
    # connection takes well under a millisecond) and serialised once, by the model
    _track(request, job_id)
    rec = resolve_job(ctx.jobs, tenant, job_id)
    pub = job_public(rec, queue_position=ctx.jobs.queue_position(rec))
    return Response(pub.model_dump_json(), media_type="application/json")


@router.delete(
    "/{job_id}",
    response_model=JobPublic,
    summary="Cancel a job",
    description="A queued job is canceled at once; a running one stops at its next "
    "progress report (the record shows cancel_requested until then). Canceling a "
    "finished job changes nothing.",
    responses=problem_responses(401, 404, 410),
)
def cancel_job(job_id: str, request: Request, tenant: Tenant, ctx: Ctx) -> JobPublic:
    _track(request, job_id)
    resolve_job(ctx.jobs, tenant, job_id)
    rec = ctx.jobs.request_cancel(job_id, tenant)
    if rec is None:  # expired between the two reads
        raise ApiProblem(404, "job-not-found", f"no job with id {job_id!r}")
    return job_public(rec)


def _succeeded(rec: JobRecord) -> dict[str, Any]:
    if rec.status.value != "succeeded":
        raise ApiProblem(
            409,
            "job-not-finished" if not rec.status.terminal else "job-has-no-result",
            f"job {rec.id} is {rec.status.value}; results exist once it has succeeded",
            job_status=rec.status.value,
        )
    return rec.result or {}


def _artifact(ctx: Ctx, key: Any, what: str) -> bytes:
    if not isinstance(key, str):
        raise ApiProblem(404, "artifact-not-found", f"this job has no {what}")
    try:
        return ctx.store.get_bytes(key)
    except KeyError:
        raise ApiProblem(
            410, "artifact-expired", f"the {what} of this job is no longer in the store"
        ) from None


@router.get(
    "/{job_id}/result.glb",
    summary="The whole result as one GLB (the line-up scene)",
    response_class=Response,
    responses={200: {"description": "glTF 2.0 binary", "content": {"model/gltf-binary": _BINARY}},
               **problem_responses(401, 404, 409, 410)},
)
def result_glb(job_id: str, request: Request, tenant: Tenant, ctx: Ctx) -> Response:
    _track(request, job_id)
    rec = resolve_job(ctx.jobs, tenant, job_id)
    data = _artifact(ctx, _succeeded(rec).get("glb"), "GLB result")
    return Response(
        data, media_type="model/gltf-binary",
        headers={"Content-Disposition": content_disposition(f"{rec.kind}-{rec.id}.glb")},
    )


@router.get(
    "/{job_id}/members/{name}.glb",
    summary="One member of the result (GLB, or ?format=obj|ply with vertex order kept)",
    response_class=Response,
    responses={
        200: {"description": "The member mesh.",
              "content": {m: _BINARY for m in sorted(set(_MEDIA.values()))}},
        **problem_responses(401, 404, 409, 410),
    },
)
def member_glb(
    job_id: str,
    name: str,
    request: Request,
    tenant: Tenant,
    ctx: Ctx,
    format: Annotated[Literal["glb", "obj", "ply"], Query()] = "glb",
) -> Response:
    _track(request, job_id)
    rec = resolve_job(ctx.jobs, tenant, job_id)
    members = _succeeded(rec).get("members") or {}
    if name not in members:
        raise ApiProblem(
            404, "member-not-found",
            f"job {rec.id} has no member {name!r}; members: {', '.join(members) or 'none'}",
        )
    data = _artifact(ctx, members[name], f"member {name!r}")
    if format != "glb":
        # the member GLB is our own file; reading it back keeps the vertex order
        data = export_mesh(load_mesh(data, "glb", name=name), format)
    return Response(
        data, media_type=_MEDIA[format],
        headers={"Content-Disposition": content_disposition(f"{name}.{format}")},
    )


@router.get(
    "/{job_id}/losses.json",
    summary="Loss curve of a stylization (per content mesh, per iteration)",
    responses={200: {"description": "{member: [{iteration, loss terms...}, ...]}",
                     "content": {"application/json": {"schema": {"type": "object"}}}},
               **problem_responses(401, 404, 409, 410)},
    response_class=Response,
)
def losses_json(job_id: str, request: Request, tenant: Tenant, ctx: Ctx) -> Response:
    _track(request, job_id)
    rec = resolve_job(ctx.jobs, tenant, job_id)
    r = _succeeded(rec)
    return Response(_artifact(ctx, r.get("losses"), "loss curve"), media_type="application/json")


@router.get(
    "/{job_id}/losses.png",
    summary="Loss curve of a stylization as a PNG plot",
    response_class=Response,
    responses={200: {"description": "PNG", "content": {"image/png": _BINARY}},
               **problem_responses(401, 404, 409, 410)},
)
def losses_png(job_id: str, request: Request, tenant: Tenant, ctx: Ctx) -> Response:
    _track(request, job_id)
    rec = resolve_job(ctx.jobs, tenant, job_id)
    r = _succeeded(rec)
    return Response(_artifact(ctx, r.get("losses_png"), "loss plot"),
                    media_type="image/png")
