"""A job's size at submit: the inputs' vertex counts from the catalogue, the time and
memory estimates from them (:mod:`jobs.estimates`, :mod:`jobs.budget`), and the 413
of a job whose memory estimate is over what a worker has.

Catalogue reads and existence checks in the basis cache only, no computation. A
line-up whose style has another connectivity than its prototypes is fitted first
(``fit`` ``auto``): its solves then run on the prototypes' size, and the fit of the
style is a stage of its own in both estimates.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from jobs.budget import MemoryEstimate, gib, memory_estimate
from jobs.estimates import Cached, Estimate, estimate, paper_head_top
from jobs.store import BUILTIN_TENANT, MeshRecord
from lineup.spectral import multilevel
from lineup.spectral.cache import BasisCache
from service.api.deps import AppContext
from service.core.problems import ApiProblem


@dataclass(frozen=True)
class Sizes:
    """What the estimates need of a job's inputs."""

    n: int | None  # vertices the solves run on
    members: int
    fit_n: int | None = None  # vertices of a style fitted first
    content_vertices: int | None = None  # a stylization's largest content
    bases_k: int | None = None  # modes of a prototype set's ready bases


def job_sizes(ctx: AppContext, tenant: str, kind: str, params: dict[str, Any],
              inputs: dict[str, Any]) -> Sizes:
    def vertices(mesh_id: Any) -> int | None:
        rec = ctx.jobs.get_mesh(mesh_id, tenant) if isinstance(mesh_id, str) else None
        return rec.n_vertices if rec is not None else None

    def topology(mesh_id: Any) -> str | None:
        rec = ctx.jobs.get_mesh(mesh_id, tenant) if isinstance(mesh_id, str) else None
        return rec.topology_id if rec is not None else None

    members = len(inputs.get("prototypes") or inputs.get("content") or inputs.get("members")
                  or {}) or 1
    bases_k = None
    if isinstance(params.get("prototype_set"), str):
        pset = ctx.jobs.get_prototype_set(params["prototype_set"], tenant)
        if pset is not None and pset.basis_status == "ready":
            bases_k = pset.basis_k or ctx.settings.prototype_basis_k
    if kind == "prototype-set":
        # the set's record is stored before its job is submitted: its members' sizes
        pset = ctx.jobs.get_prototype_set(params.get("set") or "", tenant, builtin=False)
        counts = [vertices(m) for m in (pset.members.values() if pset else ())]
        return Sizes(max((c for c in counts if c), default=None), len(counts) or 1)
    if kind == "stylization":
        counts = [vertices(m) for m in (params.get("content_meshes") or {}).values()]
        largest = max((c for c in counts if c), default=None)
        return Sizes(largest, members, content_vertices=largest)
    main = params.get("style_mesh") or params.get("content_mesh") or params.get("mesh_id")
    n = vertices(main)
    fit_n = None
    protos = list((params.get("prototype_meshes") or {}).values())
    if kind == "lineup" and protos and params.get("fit", "auto") != "never" \
            and topology(main) not in (None, topology(protos[0])):
        fit_n, n = n, vertices(protos[0]) or n
    if kind == "fit":
        fit_n = n
    return Sizes(n, members, fit_n, bases_k=bases_k)


def stored_bases(ctx: AppContext, tenant: str, kind: str, params: dict[str, Any]
                 ) -> Cached | None:
    """:data:`jobs.estimates.Cached` of a mix or a line-up: whether the basis cache
    holds its meshes' bases, or the family's decimated level (existence checks of the
    exact keys). Only what this
    tenant prepared or the built-in family counts, as for the preview (the cache is
    shared by content: "another tenant computed it" must not show in an estimate)."""
    if kind == "mix":
        roles = {"style": [params.get("style_mesh")],
                 "prototypes": [params.get("content_mesh")]}
    elif kind == "lineup":
        roles = {"style": [params.get("style_mesh")],
                 "prototypes": list((params.get("prototype_meshes") or {}).values())}
    elif kind == "basis":  # its level only
        roles = {"prototypes": [params.get("mesh_id")]}
    elif kind == "prototype-set":  # its level only; the record is stored before the job
        own = ctx.jobs.get_prototype_set(params.get("set") or "", tenant, builtin=False)
        roles = {"prototypes": list(own.members.values()) if own else []}
    else:
        return None
    lap = "combinatorial" if params.get("method") == "spectral-combinatorial" else "cotangent"
    cache = BasisCache(ctx.store)
    pset = (ctx.jobs.get_prototype_set(params["prototype_set"], tenant)
            if isinstance(params.get("prototype_set"), str) else None)
    set_ready = pset is not None and pset.basis_status == "ready"

    def mine(rec: MeshRecord | None) -> bool:
        return rec is not None and (rec.tenant == BUILTIN_TENANT
                                    or ctx.jobs.is_prepared(tenant, rec.key))

    def cached(role: str, k: int) -> bool:
        recs = [ctx.jobs.get_mesh(m, tenant) if isinstance(m, str) else None
                for m in roles.get("prototypes" if role == "level" else role) or []]
        if not recs or recs[0] is None:
            return False
        if role == "level":
            # the family's decimated level is keyed by its connectivity alone and read
            # by every job (and the preview) of that connectivity, whoever stored it:
            # a new member of a prepared family finds it
            def stored(top: int) -> bool:
                return cache.has_arrays(multilevel.level_name(
                    recs[0].topology_id, multilevel.decimated_min_vertices(top)))

            if stored(k):
                return True
            # the face layout read at upload (jobs.uploads: subdivision_vertices) shows
            # a subdivision level of the size this band's head needs: no decimation
            # (level_for_top takes the coarsest detected level of at least
            # COARSE_MIN_MODES_RATIO x top vertices, if it is small enough)
            sub = [c for c in recs[0].report.get("subdivision_vertices") or ()
                   if c >= multilevel.COARSE_MIN_MODES_RATIO * k]
            if sub and sub[-1] <= multilevel.MULTILEVEL_MIN_N:
                return True
            # a ready prototype set prepared its family's level for the paper's bands;
            # where that stored no decimated level, the family is a detected
            # subdivision, whose levels are its own coarser meshes: nothing to build
            # for any band (a 1.56M line-up was charged an 18.7 s build it never ran)
            top = paper_head_top(recs[0].n_vertices)
            if not set_ready or top is None:
                return False  # (a family this small has no level: nothing is charged)
            return not stored(top)
        return all(mine(r) and cache.has(r, k, lap, "voronoi") for r in recs)

    return cached


def estimates(ctx: AppContext, tenant: str, kind: str, params: dict[str, Any],
              inputs: dict[str, Any]) -> tuple[Estimate | None, MemoryEstimate | None]:
    """The time and memory estimates of a job about to be submitted."""
    z = job_sizes(ctx, tenant, kind, params, inputs)
    if kind == "prototype-set" and params.get("k") is None:
        # k None: the server's default, as the job (and jobs.catalog's own sizing) reads it
        params = {**params, "k": ctx.settings.prototype_basis_k}
    seconds = estimate(kind, params, z.n, members=z.members, bases_k=z.bases_k,
                       fit_n=z.fit_n, content_vertices=z.content_vertices,
                       cached=stored_bases(ctx, tenant, kind, params))
    memory = memory_estimate(kind, params, z.n, members=z.members, fit_n=z.fit_n,
                             content_vertices=z.content_vertices)
    return seconds, memory


def check_memory(ctx: AppContext, est: MemoryEstimate | None) -> None:
    """413 ``job-too-large`` when the job's memory estimate is over what one job may
    use on a worker (``LINEUP_WORKER_MEMORY_BYTES`` or its derived default)."""
    if est is None:
        return
    budget = ctx.settings.job_memory_budget
    if est.bytes > budget:
        raise ApiProblem(
            413, "job-too-large",
            f"this job would need about {gib(est.bytes)} of memory ({est.stage}); a "
            f"worker gives one job at most {gib(budget)}: {est.advice}",
            estimated_bytes=est.bytes, limit_bytes=budget, stage=est.stage,
        )
