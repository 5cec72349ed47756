"""``/v1/prototype-sets``: the built-in car family and the tenant's own families.

A set's eigenbases are computed once by a ``prototype-set`` job and reused by every
line-up and preview over it (they are cached by content in the artifact store). The
``basis_status`` shown is read from that job's record, so it is always current.
"""

from __future__ import annotations

from fastapi import APIRouter

from jobs.contract import PrototypeSetParams
from jobs.recovery import delete_witness, write_witness
from jobs.store import BUILTIN_SET, PrototypeSetRecord
from lineup.errors import LineupInputError
from service.api.builtin import ensure_builtin_once
from service.api.common import (
    DataLossHeader,
    job_public,
    member_names,
    resolve_mesh,
    resolve_set,
    set_public,
)
from service.api.deps import AppContext, Ctx, JsonBody, Tenant
from service.api.submit import ACCEPTED, Submit
from service.api.validation import check_same_topology
from service.core.problems import ApiProblem, problem_responses
from service.models import (
    PrototypeSetCreate,
    PrototypeSetCreated,
    PrototypeSetList,
    PrototypeSetPublic,
)

router = APIRouter(prefix="/v1/prototype-sets", tags=["prototype sets"])

_JOB_TO_BASIS = {
    "queued": "queued",
    "running": "running",
    "succeeded": "ready",
    "failed": "failed",
    "canceled": "failed",
}


def _current(ctx: AppContext, rec: PrototypeSetRecord) -> PrototypeSetPublic:
    pub = set_public(rec)
    if rec.basis_job_id:
        job = ctx.jobs.get(rec.basis_job_id)
        if job is not None:
            pub.basis_status = _JOB_TO_BASIS[job.status.value]
    # never point a tenant at another tenant's (the built-in tenant's) job record
    if pub.builtin:
        pub.basis_job_id = None
    return pub


@router.get(
    "",
    response_model=PrototypeSetList,
    summary="List prototype sets (the built-in one first)",
    responses=problem_responses(401),
    dependencies=[DataLossHeader],
)
def list_sets(tenant: Tenant, ctx: Ctx) -> PrototypeSetList:
    ensure_builtin_once(ctx)
    recs = ctx.jobs.list_prototype_sets(tenant)
    recs.sort(key=lambda r: (r.name != BUILTIN_SET, r.name))
    items = [_current(ctx, r) for r in recs]
    return PrototypeSetList(items=items, count=len(items))


@router.get(
    "/{name}",
    response_model=PrototypeSetPublic,
    summary="Get a prototype set",
    responses=problem_responses(401, 404, 410),
)
def get_set(name: str, tenant: Tenant, ctx: Ctx) -> PrototypeSetPublic:
    if name == BUILTIN_SET:
        ensure_builtin_once(ctx)
    return _current(ctx, resolve_set(ctx.jobs, tenant, name))


@router.post(
    "",
    status_code=202,
    response_model=PrototypeSetCreated,
    summary="Create a prototype set from uploaded meshes; queues its basis job",
    dependencies=[JsonBody],
    responses={202: ACCEPTED, **problem_responses(400, 401, 404, 409, 413, 415, 422, 429, 503)},
)
def create_set(
    body: PrototypeSetCreate,
    tenant: Tenant,
    ctx: Ctx,
    submit: Submit,
) -> PrototypeSetCreated:
    if body.name == BUILTIN_SET:
        raise ApiProblem(409, "prototype-set-exists", f"{BUILTIN_SET!r} is the built-in set's name")
    recs = [resolve_mesh(ctx.jobs, tenant, m) for m in body.members]
    if len({r.id for r in recs}) != len(recs):
        raise LineupInputError("a prototype set must not list the same mesh twice",
                               code="duplicate-member")
    members = member_names(recs)
    first = recs[0]
    check_same_topology(first, "first", {f"member {n!r}, mesh": r for n, r in members.items()})
    member_ids = {n: r.id for n, r in members.items()}
    existing = ctx.jobs.get_prototype_set(body.name, tenant, builtin=False)
    if existing is not None and existing.members != member_ids:
        raise ApiProblem(
            409, "prototype-set-exists",
            f"a prototype set named {body.name!r} with other members exists; pick another name",
        )
    rec = existing or PrototypeSetRecord(
        name=body.name,
        tenant=tenant,
        members=member_ids,
        member_keys={n: r.key for n, r in members.items()},
        topology_id=first.topology_id,
        basis_status="queued",
    )
    # the record first: the basis job's worker updates it as it runs
    ctx.jobs.put_prototype_set(rec)
    if existing is None:  # what a later Redis data loss answers 410 for
        write_witness(ctx.store, ctx.jobs.ns, tenant, "prototype-sets", body.name)
    try:
        job = submit(
            kind="prototype-set",
            inputs={"members": dict(rec.member_keys)},
            # the same parameters as jobs.catalog.create_prototype_set (k: the server default)
            params=PrototypeSetParams(set=body.name, owner=tenant, k=None),
            body=body.model_dump(mode="json"),
        )
    except Exception:
        # refused (413 job-too-large, 429 quota-exceeded) or not queued (503): a new set
        # must not stay behind, "queued" with no job that will ever compute its bases
        if existing is None:
            ctx.jobs.delete_prototype_set(body.name, tenant)
            delete_witness(ctx.store, ctx.jobs.ns, tenant, "prototype-sets", body.name)
        raise

    def attach(p: PrototypeSetRecord) -> None:
        p.basis_job_id = job.id
        if job.status.value == "succeeded" and p.basis_status != "ready":
            p.basis_status = "ready"

    rec = ctx.jobs.update_prototype_set(body.name, tenant, attach) or rec
    return PrototypeSetCreated(prototype_set=_current(ctx, rec), job=job_public(job))
