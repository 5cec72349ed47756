"""The ``mix`` kind: content's low frequencies + style's high frequencies (one pair),
or the mean mesh (:func:`lineup.spectral.mixing.mix`)."""

from __future__ import annotations

from jobs.contract import MixParams, RouteInfo, SpectralResult
from lineup.gltf import plan_mesh_glb
from lineup.mesh import LineupMember
from lineup.spectral.cache import BasisCache
from lineup.spectral.mixing import mix
from worker.context import JobContext
from worker.kinds.common import fit_first, glb_extras, load, mesh_name, route_options, store_members


def run(ctx: JobContext[MixParams]) -> SpectralResult:
    p, inp = ctx.params, ctx.record.inputs
    ctx.progress(0.0, "loading meshes")
    content = load(ctx, inp["content"], mesh_name(ctx, p.content_mesh, "content"))
    style = load(ctx, inp["style"], mesh_name(ctx, p.style_mesh, "style"))
    style, fit_report = fit_first(ctx, style, content, [content])
    cache = BasisCache(ctx.store)
    V, info = mix(content, style, p.weights, method=p.method, cache=cache,
                  progress=ctx.progress.part(0.3 if fit_report else 0.02, 0.9),
                  return_info=True, **route_options(p))
    route = RouteInfo.from_info(info)
    ctx.progress(0.9, "writing glTF", info={"route_info": route.public() if route else {}})
    out = content.with_vertices(V, name=f"{content.name}-{style.name}")
    extras = glb_extras(ctx)
    key = ctx.result_key("lineup.glb")
    planned = plan_mesh_glb(out, extras=extras)
    with ctx.store.open_write(key) as fh:
        planned.write(fh)
    members = [LineupMember("mix", out, content, extras)]
    return SpectralResult(
        glb=key, members=store_members(ctx, members, planned, key),
        basis_cache=ctx.count_basis_cache(cache), route_info=route, fit_report=fit_report,
        weights_clamped=p.weights.clamped(min(content.n_vertices, style.n_vertices)) or None,
    )
