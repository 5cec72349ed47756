"""``POST /v1/stylizations``: neural style transfer (MeshNet Gram matrices) or cubic
stylization (Liu & Jacobson 2019), any topology, each result on its mesh's own vertices.

``content`` is one mesh id or several (several -> one line-up GLB with a member per
content mesh); ``style`` is a built-in solid (cube, octahedron, decahedron,
icosahedron) or a mesh id (``method: "cubic"``: ``cube`` only). ``overrides`` are
fields of :class:`lineup.neural.params.StylizeParams` (neural) or
:class:`lineup.cubic.CubicParams` (cubic), validated by the request model (neither
imports torch), so a typo or an out-of-range value is a 422 ``invalid-overrides``
before anything is queued.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from jobs.contract import StylizationParams
from lineup.errors import LineupInputError
from lineup.neural.params import StylizeParams, estimate_seconds
from service.api.common import member_names, resolve_mesh
from service.api.deps import Ctx, Tenant
from service.api.submit import JOB_POST, Submit
from service.core.problems import ApiProblem
from service.models import JobPublic, StylizationCreate

router = APIRouter(prefix="/v1", tags=["jobs"])

BUILTIN_STYLES = ("cube", "octahedron", "decahedron", "icosahedron")
MAX_CONTENTS = 16


#: Share of the soft time limit an estimated stylization may use (the estimate is for
#: this CPU, and a loaded machine is slower).
BUDGET_SHARE = 0.8


def check_compute_budget(settings: StylizeParams, n_contents: int, soft_limit: float) -> None:
    """422 ``stylization-too-long`` when size x iterations cannot finish in time:
    ``lineup.neural.params.estimate_seconds`` against ``BUDGET_SHARE`` of the soft
    time limit, so a job is refused at the door rather than killed after an hour."""
    estimate = estimate_seconds(settings, n_contents)
    budget = BUDGET_SHARE * soft_limit
    if estimate > budget:
        raise LineupInputError(
            f"this stylization would take about {estimate:.0f} s ({n_contents} mesh(es) x "
            f"iterations x target_faces), more than the {budget:.0f} s a job may run here: "
            "lower overrides.iterations or overrides.target_faces, or split the content",
            code="stylization-too-long", estimate_seconds=round(estimate, 1),
            limit_seconds=round(budget, 1),
        )


@router.post("/stylizations", **JOB_POST,
             summary="Start a neural stylization (one mesh, or a line-up of several)")
def create_stylization(
    body: StylizationCreate, tenant: Tenant, ctx: Ctx, submit: Submit
) -> JobPublic:
    ids = [body.content] if isinstance(body.content, str) else list(body.content)
    if not ids:
        raise LineupInputError("content must name at least one mesh", code="invalid-request")
    if len(ids) > MAX_CONTENTS:
        raise LineupInputError(
            f"at most {MAX_CONTENTS} content meshes per stylization ({len(ids)} given)",
            code="invalid-request",
        )
    contents = member_names([resolve_mesh(ctx.jobs, tenant, m) for m in ids])
    style_key = None
    style_mesh_id = None
    if body.method == "cubic" and body.style != "cube":
        raise LineupInputError(
            f"cubic stylization has the cube style only (got {body.style!r})",
            code="invalid-request",
        )
    if body.style in BUILTIN_STYLES:
        style_spec = body.style
    else:
        try:
            style_rec = resolve_mesh(ctx.jobs, tenant, body.style)
        except ApiProblem as exc:
            exc.detail += f"; the style is a mesh id or one of {', '.join(BUILTIN_STYLES)}"
            raise
        style_spec, style_key, style_mesh_id = "mesh", style_rec.key, style_rec.id
    if isinstance(body.overrides, StylizeParams):  # the estimate is of the Adam optimisation
        check_compute_budget(body.overrides, len(contents), ctx.settings.task_soft_time_limit)
    # content_meshes {member name: mesh id}: what the studio shows each result over
    params = StylizationParams.of(style_spec, body.method,
                                  {n: r.id for n, r in contents.items()}, body.overrides)
    inputs: dict[str, Any] = {"content": {n: r.key for n, r in contents.items()},
                              "style": style_key}
    rec = submit(
        kind="stylization", inputs=inputs, params=params,
        body={**body.model_dump(mode="json"), "style_mesh": style_mesh_id},
    )
    return submit.public(rec)
