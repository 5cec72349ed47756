"""``POST /v1/mixes``: one content mesh with one style mesh (202 + job)."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response

from lineup.errors import LineupInputError
from service.api.common import job_public, resolve_mesh
from service.api.deps import Ctx, JsonBody, Tenant
from service.api.routes.lineups import ACCEPTED, IdempotencyKey
from service.api.submit import submit_job
from service.api.validation import check_bands, check_same_topology, spectrum_size
from service.core.problems import problem_responses
from service.models import JobPublic, MixCreate

router = APIRouter(prefix="/v1", tags=["jobs"])

#: API method -> the library's ``mixing.mix(basis=...)``
BASIS_OF_METHOD = {
    "spectral": "own",
    "spectral-shared": "shared",
    "spectral-combinatorial": "combinatorial",
    "mean": None,
}


def _worker_mix_methods() -> tuple[str, ...]:
    """Mix methods the workers implement (``worker.handlers.MIX_METHODS`` when declared).

    A worker that does not declare it computes every mix spectrally, so ``mean`` would
    silently give a spectral result: refuse it rather than answer wrongly.
    """
    from worker import handlers

    return tuple(getattr(handlers, "MIX_METHODS", ("spectral", "spectral-shared",
                                                    "spectral-combinatorial")))


@router.post(
    "/mixes",
    status_code=202,
    response_model=JobPublic,
    summary="Mix one content mesh with one style mesh",
    dependencies=[JsonBody],
    responses={202: ACCEPTED, **problem_responses(400, 401, 404, 413, 415, 422, 503)},
)
def create_mix(
    body: MixCreate,
    request: Request,
    response: Response,
    tenant: Tenant,
    ctx: Ctx,
    idempotency_key: IdempotencyKey = None,
) -> JobPublic:
    if body.method not in _worker_mix_methods():
        raise LineupInputError(
            f"method {body.method!r} is not available for a single mix on this server; for "
            "the vertex average use POST /v1/lineups with prototypes=[content] and "
            "method='mean'",
            code="unsupported-method",
        )
    content = resolve_mesh(ctx.jobs, tenant, body.content)
    style = resolve_mesh(ctx.jobs, tenant, body.style)
    check_same_topology(content, "content", {"style mesh": style})
    if body.method != "mean":  # the vertex average uses no spectrum
        check_bands(body.weights, spectrum_size(content))
    params = {
        "weights": body.weights.model_dump(mode="json"),
        "method": body.method,
        "basis": BASIS_OF_METHOD[body.method],
        "solver": body.solver,
        "content_mesh": content.id,
        "style_mesh": style.id,
    }
    rec = submit_job(
        ctx, request, response, tenant, kind="mix",
        inputs={"content": content.key, "style": style.key}, params=params,
        body=body.model_dump(mode="json"), idempotency_key=idempotency_key,
    )
    return job_public(rec)
