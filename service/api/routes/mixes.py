"""``POST /v1/mixes``: one content mesh with one style mesh (202 + job)."""

from __future__ import annotations

from fastapi import APIRouter

from jobs.contract import MixParams
from service.api.common import resolve_mesh
from service.api.deps import Ctx, Tenant
from service.api.submit import JOB_POST, Submit
from service.api.validation import check_bands, check_same_topology, spectrum_size
from service.models import JobPublic, MixCreate

router = APIRouter(prefix="/v1", tags=["jobs"])

@router.post("/mixes", summary="Mix one content mesh with one style mesh", **JOB_POST)
def create_mix(body: MixCreate, tenant: Tenant, ctx: Ctx, submit: Submit) -> JobPublic:
    content = resolve_mesh(ctx.jobs, tenant, body.content)
    style = resolve_mesh(ctx.jobs, tenant, body.style)
    if body.fit == "never":  # with "auto" the job fits the content's connectivity first
        check_same_topology(content, "content", {"style mesh": style})
    if body.method != "mean":  # the vertex average uses no spectrum
        check_bands(body.weights, spectrum_size(content))
    params = MixParams.from_fields(body, content_mesh=content.id, style_mesh=style.id)
    rec = submit(
        kind="mix",
        inputs={"content": content.key, "style": style.key}, params=params,
        body=body.model_dump(mode="json"),
    )
    return submit.public(rec)
