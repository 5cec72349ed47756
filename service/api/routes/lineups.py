"""``POST /v1/lineups``: one style mesh onto every prototype of a set (202 + job)."""

from __future__ import annotations

from fastapi import APIRouter

from jobs.contract import LineupParams
from jobs.store import BUILTIN_SET
from lineup.errors import TopologyMismatchError
from service.api.builtin import ensure_builtin_once
from service.api.common import member_names, resolve_mesh, resolve_set
from service.api.deps import Ctx, Tenant
from service.api.submit import JOB_POST, Submit
from service.api.validation import check_bands, check_same_topology, spectrum_size
from service.core.problems import ApiProblem
from service.models import JobPublic, LineupCreate

router = APIRouter(prefix="/v1", tags=["jobs"])

@router.post("/lineups", summary="Start a line-up: the style on every prototype",
             **JOB_POST)
def create_lineup(body: LineupCreate, tenant: Tenant, ctx: Ctx, submit: Submit) -> JobPublic:
    style = resolve_mesh(ctx.jobs, tenant, body.style)
    if body.prototypes is not None and body.prototype_set is not None:
        raise ApiProblem(
            422, "invalid-request", "give either 'prototypes' (mesh ids) or 'prototype_set', "
            "not both"
        )
    set_name: str | None = None
    if body.prototypes is not None:
        members = member_names([resolve_mesh(ctx.jobs, tenant, m) for m in body.prototypes])
        first = next(iter(members.values()))
        # with fit "auto" a style of another connectivity is fitted first (by the job);
        # the prototypes must always share one connectivity
        reference, what = (style, "style") if body.fit == "never" else (first, "prototype")
        check_same_topology(
            reference, what, {f"prototype {n!r}, mesh": r for n, r in members.items()}
        )
        spectrum_of = first
        member_ids = {n: r.id for n, r in members.items()}
        member_keys = {n: r.key for n, r in members.items()}
    else:
        set_name = body.prototype_set or BUILTIN_SET
        if set_name == BUILTIN_SET:
            ensure_builtin_once(ctx)
        pset = resolve_set(ctx.jobs, tenant, set_name)
        # the set's own keys: it keeps working if a member's catalogue record is deleted
        member_ids, member_keys = dict(pset.members), dict(pset.member_keys)
        spectrum_of = ctx.jobs.get_mesh(next(iter(member_ids.values())), tenant) or style
        if style.topology_id != pset.topology_id and body.fit == "never":
            raise TopologyMismatchError(
                f"style mesh {style.id!r} has topology {style.topology_id} ({style.n_vertices} "
                f"vertices, {style.n_faces} faces) but prototype set {set_name!r} has topology "
                f"{pset.topology_id}; spectral mixing needs meshes with the same connectivity "
                "(same vertex count, vertex order and faces)",
                expected_topology_id=style.topology_id,
                actual_topology_id=pset.topology_id,
            )
    if body.method != "mean":  # the vertex average uses no spectrum
        check_bands(body.weights, spectrum_size(spectrum_of))
    params = LineupParams.from_fields(body, prototype_set=set_name, style_mesh=style.id,
                                      prototype_meshes=member_ids)
    inputs = {"style": style.key, "prototypes": member_keys}
    rec = submit(
        kind="lineup", inputs=inputs, params=params,
        body=body.model_dump(mode="json"),
    )
    return submit.public(rec)
