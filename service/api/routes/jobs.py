"""``/v1/jobs``: status, listing, cancel, and the result downloads.

An unknown job id -- or another tenant's -- is 404, never "pending": the records are
ours (:mod:`jobs.store`), not Celery's.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request, Response

from jobs.contract import JobKind
from jobs.store import JobRecord, JobStatusName
from lineup.exports import MEDIA_TYPES, SUFFIXES
from lineup.gltf_compression import COMPRESSIONS, Compression
from lineup.meshio import export_mesh, load_mesh
from service.api.common import DataLossHeader, job_public, resolve_job
from service.api.deps import Ctx, Tenant
from service.core.downloads import content_disposition
from service.core.problems import ApiProblem, problem_responses
from service.models import JobList, JobPublic

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

_BINARY = {"schema": {"type": "string", "format": "binary"}}
_MEDIA = {"glb": "model/gltf-binary", "obj": "model/obj", "ply": "application/octet-stream",
          **MEDIA_TYPES}
#: ``?format=`` of the result scene (lineup.exports): made on the first request from the
#: stored GLB and kept beside it in the store, like the compressed forms
SceneFormat = Literal["glb", "usdz", "usd", "step"]
_FORMAT_HELP = (
    "glb (default); usdz (USD package: one prim per member, UsdPreviewSurface materials "
    "with their textures), usd (one text .usda layer: materials without textures) or step "
    "(tessellated AP242: one named triangulated body per member, no UVs or textures; "
    "docs/formats.md says what each carries)"
)


#: ``?compression=`` of every GLB download (the stored GLB is uncompressed; the
#: compressed form is made on the first request and kept beside it in the store)
CompressionQuery = Annotated[Compression, Query(
    description="none (default), meshopt (EXT_meshopt_compression + KHR_mesh_quantization: "
    "about a fifth of the bytes, geometry within 1e-5 of the bounding-box diagonal) or draco "
    "(KHR_draco_mesh_compression); vertex order and faces are kept by all three. "
    f"One of: {', '.join(COMPRESSIONS)}.",
)]


def _derived(ctx: Ctx, cached: str, make: Callable[[], bytes]) -> bytes:
    """A file derived from a stored result, made on the first request and kept in the
    store under ``cached``."""
    try:
        return ctx.store.get_bytes(cached)
    except KeyError:
        pass
    out = make()
    ctx.store.put_bytes(cached, out)
    return out


def _compressed(ctx: Ctx, key: str, data: bytes, compression: str) -> bytes:
    """``data`` (the GLB stored at ``key``) re-encoded, cached in the store by key."""
    if compression == "none":
        return data
    from lineup.gltf import recompress_glb  # lazy: the encoders load on first use

    return _derived(ctx, f"{key}.{compression}.glb", lambda: recompress_glb(data, compression))


def _converted(ctx: Ctx, key: str, data: bytes, fmt: str) -> bytes:
    """``data`` (the GLB stored at ``key``) as ``fmt``, cached in the store by key."""
    if fmt == "glb":
        return data
    from lineup.exports import convert_glb  # lazy: usd-core / OCP load on first use

    return _derived(ctx, f"{key}.{fmt}", lambda: convert_glb(data, fmt))


def _glb_only(fmt: str, compression: str) -> None:
    if fmt != "glb" and compression != "none":
        raise ApiProblem(422, "invalid-compression",
                         f"compression={compression} applies to GLB downloads, not {fmt}")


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


def _artifact(ctx: Ctx, key: Any, what: str, read: Callable[[str], bytes] | None = None
              ) -> bytes:
    if not isinstance(key, str):
        raise ApiProblem(404, "artifact-not-found", f"this job has no {what}")
    try:
        return (read or ctx.store.get_bytes)(key)
    except (KeyError, ValueError):  # ValueError: a member part whose line-up GLB changed
        raise ApiProblem(
            410, "artifact-expired", f"the {what} of this job is no longer in the store"
        ) from None


@router.get(
    "/{job_id}/result.glb",
    summary="The whole result as one scene: GLB, or ?format=usdz|usd|step",
    response_class=Response,
    responses={200: {"description": "glTF 2.0 binary, or the scene in ?format",
                     "content": {m: _BINARY for m in sorted(set(MEDIA_TYPES.values()))}},
               **problem_responses(401, 404, 406, 409, 410, 422)},
)
def result_glb(job_id: str, request: Request, tenant: Tenant, ctx: Ctx,
               compression: CompressionQuery = "none",
               format: Annotated[SceneFormat, Query(description=_FORMAT_HELP)] = "glb",
               ) -> Response:
    _track(request, job_id)
    rec = resolve_job(ctx.jobs, tenant, job_id)
    _glb_only(format, compression)
    key = _succeeded(rec).get("glb")
    data = _artifact(ctx, key, "GLB result")
    data = _converted(ctx, key, _compressed(ctx, key, data, compression), format)
    name = f"{rec.kind}-{rec.id}.{SUFFIXES[format]}"
    return Response(data, media_type=MEDIA_TYPES[format],
                    headers={"Content-Disposition": content_disposition(name)})


@router.get(
    "/{job_id}/members/{name}.glb",
    summary="One member of the result (GLB, or ?format=obj|ply with vertex order kept, "
    "or usdz|usd|step)",
    response_class=Response,
    responses={
        200: {"description": "The member mesh.",
              "content": {m: _BINARY for m in sorted(set(_MEDIA.values()))}},
        **problem_responses(401, 404, 406, 409, 410, 422),
    },
)
def member_glb(
    job_id: str,
    name: str,
    request: Request,
    tenant: Tenant,
    ctx: Ctx,
    format: Annotated[Literal["glb", "obj", "ply", "usdz", "usd", "step"], Query()] = "glb",
    compression: CompressionQuery = "none",
) -> Response:
    _track(request, job_id)
    rec = resolve_job(ctx.jobs, tenant, job_id)
    members = _succeeded(rec).get("members") or {}
    if name not in members:
        raise ApiProblem(
            404, "member-not-found",
            f"job {rec.id} has no member {name!r}; members: {', '.join(members) or 'none'}",
        )
    _glb_only(format, compression)
    from lineup.glb_parts import read_member_glb  # lazy, as the encoders below

    # a whole file, or a part assembled from ranges of the line-up GLB (lineup.glb_parts)
    data = _artifact(ctx, members[name], f"member {name!r}",
                     lambda key: read_member_glb(ctx.store, key))
    data = _compressed(ctx, members[name], data, compression)
    if format in ("obj", "ply"):
        # the member GLB is our own file; reading it back keeps the vertex order
        data = export_mesh(load_mesh(data, "glb", name=name), format)
    else:
        data = _converted(ctx, members[name], data, format)
    suffix = SUFFIXES.get(format, format)
    return Response(
        data, media_type=_MEDIA[format],
        headers={"Content-Disposition": content_disposition(f"{name}.{suffix}")},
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
