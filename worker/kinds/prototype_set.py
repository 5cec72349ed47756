"""The ``prototype-set`` kind: bases for every member of a prototype set, computed
once and cached for every later line-up and preview over the set.

The set's record follows the job: ``running`` when it starts, ``ready`` (with the
basis size) or ``failed`` when it ends (:func:`after`, run by the runner before the
job's own end is written).
"""

from __future__ import annotations

import logging
from typing import Any

from pydantic import ValidationError

from jobs.contract import BasisSummary, PrototypeSetParams, PrototypeSetResult
from jobs.store import JobRecord, JobStore, PrototypeSetRecord
from lineup.mapped_meshes import put_mapped_mesh
from lineup.spectral import multilevel
from lineup.spectral.cache import BasisCache
from lineup.spectral.lineup import calibrate_fast_route
from lineup.spectral.weights import MixWeights
from worker.context import JobContext
from worker.kinds.basis import get_or_compute
from worker.kinds.common import load

log = logging.getLogger("lineup.worker")


def set_status(jobs: JobStore, rec: JobRecord, status: str, k: int | None = None) -> None:
    """The set's basis status (and size), unless another job took the set over."""
    params = PrototypeSetParams.model_validate(rec.params)
    if not params.set:
        return

    def fn(pset: PrototypeSetRecord) -> None:
        if pset.basis_job_id in (None, rec.id):
            pset.basis_status = status
            pset.basis_job_id = rec.id
            if k is not None:
                pset.basis_k = k

    jobs.update_prototype_set(params.set, params.owner or rec.tenant, fn)


def run(ctx: JobContext[PrototypeSetParams]) -> PrototypeSetResult:
    p = ctx.params
    set_status(ctx.jobs, ctx.record, "running")
    k = p.k or ctx.settings.prototype_basis_k
    cache = BasisCache(ctx.store)
    members = list(ctx.record.inputs["members"].items())
    bases: dict[str, BasisSummary] = {}
    reference = None  # the first member, on the level the family is mixed on
    for i, (name, key) in enumerate(members):
        mesh = load(ctx, key, name)
        # a large member's mapped copy beside its blob: every later process maps it
        # instead of decoding it (lineup.mapped_meshes)
        put_mapped_mesh(cache, mesh, key)
        # a large family is mixed on its coarse level (lineup.spectral.multilevel: a
        # detected subdivision, else a decimated level stored in the cache, so that the
        # line-up and preview processes restrict to the same one): they read its bases
        level = multilevel.level_for(mesh, MixWeights(), mesh.n_vertices, cache)
        if level is not None:
            mesh = level.restrict(mesh, name)
        # a default k larger than a small mesh's spectrum is clamped, not an error
        kk = min(k, max(1, mesh.n_vertices - 1)) if not p.k else k
        part = ctx.progress.part(0.9 * i / len(members), 0.9 * (i + 1) / len(members),
                                 prefix=f"{name}: ")
        bases[name] = BasisSummary.of(get_or_compute(cache, mesh, kk, p, part))
        reference = mesh if reference is None else reference
    if reference is not None:
        # what prepare_prototypes does for a library caller: the fast route's start
        # degree for this family, from a prototype standing in for a style (without it
        # the first line-up's style set it, however hard that style was)
        ctx.progress(0.9, "calibrating the fast route")
        calibrate_fast_route(reference, MixWeights(), cache, laplacian=p.laplacian,
                             mass=p.mass)
    return PrototypeSetResult(bases=bases, basis_cache=ctx.count_basis_cache(cache))


def after(rec: JobRecord, jobs: JobStore, status: str, result: dict[str, Any] | None) -> None:
    """The set's record once the job ended: its status, and the smallest basis size."""
    k = None
    if result is not None:
        bases = PrototypeSetResult.model_validate(result).bases
        k = min(b.k for b in bases.values()) if bases else None
    try:
        set_status(jobs, rec, status, k)
    except ValidationError:  # a broken record (the job failed on it): it names no set
        log.warning("prototype-set job with invalid params: no set to update")
