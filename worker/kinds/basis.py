"""The ``basis`` kind: one mesh's eigenbasis, computed (or found) and cached in the
artifact store (:class:`lineup.spectral.cache.BasisCache`)."""

from __future__ import annotations

from typing import Any

from jobs.contract import BasisOptions, BasisParams, BasisResult, BasisSummary
from lineup.mesh import Mesh
from lineup.spectral import multilevel
from lineup.spectral.cache import BasisCache
from worker.context import JobContext, Reporter
from worker.kinds.common import load


def get_or_compute(cache: BasisCache, mesh: Mesh, k: int, options: BasisOptions,
                   progress: Reporter) -> Any:
    """The basis of ``mesh`` with the options' operator and eigensolver (the one place
    that spells the library's keyword arguments)."""
    return cache.get_or_compute(mesh, k, laplacian=options.laplacian, mass=options.mass,
                                eigensolver=options.eigensolver, progress=progress)


def run(ctx: JobContext[BasisParams]) -> BasisResult:
    p = ctx.params
    mesh = load(ctx, ctx.record.inputs["mesh"])
    cache = BasisCache(ctx.store)
    level = None
    if p.level == "auto":
        # the level a band-limited mix of bands ending at k runs on: what a preview of
        # a large family asks for (its 409 names this job), never a fine-level solve
        level = multilevel.level_for_top(mesh, p.band_top or p.k, cache)
        if level is not None:
            mesh = level.restrict(mesh, mesh.name)
    basis = get_or_compute(cache, mesh, p.k, p, ctx.progress.part(0.0, 0.95))
    # a level is reported as a line-up's route reports it
    summary = BasisSummary.of(basis, level.summary() if level is not None else None)
    return BasisResult(basis=summary, basis_cache=ctx.count_basis_cache(cache))
