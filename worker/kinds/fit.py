"""The ``fit`` kind: a prototype set's connectivity fitted onto a mesh; the result is
a new catalogue mesh (``fitted_from``, the report) that mixes with the set
(:mod:`lineup.fit`)."""

from __future__ import annotations

from jobs.catalog import register_mesh
from jobs.contract import FitJobParams, FitJobResult
from lineup.fit.cache import FitCache
from lineup.gltf import plan_mesh_glb
from lineup.mesh import LineupMember
from worker.context import JobContext
from worker.kinds.common import glb_extras, load, mesh_name, store_members


def run(ctx: JobContext[FitJobParams]) -> FitJobResult:
    p, inp = ctx.params, ctx.record.inputs
    ctx.progress(0.0, "loading meshes")
    source_name = mesh_name(ctx, p.mesh_id, "mesh")
    mesh = load(ctx, inp["mesh"], source_name)
    template = load(ctx, inp["template"], p.template or "template")
    prior = [load(ctx, key, name) for name, key in inp["prototypes"].items()]
    cache = FitCache(ctx.store)
    fitted, report = cache.get_or_fit(mesh, template, prior, p.fit_params(),
                                      progress=ctx.progress.part(0.02, 0.9))
    ctx.progress(0.9, "storing the fitted mesh")
    fitted = fitted.with_vertices(fitted.vertices, name=f"{source_name}-fitted")
    rec = register_mesh(ctx.jobs, ctx.store, ctx.record.tenant, fitted, fitted.name,
                        fitted_from=p.mesh_id, fit_report=report)
    key = ctx.result_key("lineup.glb")
    planned = plan_mesh_glb(fitted, extras={**glb_extras(ctx), "fit": report})
    with ctx.store.open_write(key) as fh:
        planned.write(fh)
    members = store_members(ctx, [LineupMember(fitted.name, fitted, None, {"fit": report})],
                            planned, key)
    return FitJobResult(glb=key, members=members, mesh_id=rec.id, report=report,
                        fit_cache="hit" if cache.hits else "miss")
