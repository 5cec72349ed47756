"""The ``lineup`` kind: one style car -> the whole prototype family wearing it
(spectral-lineups paper; :func:`lineup.spectral.lineup.style_lineup`)."""

from __future__ import annotations

import logging
import time

from jobs.contract import LineupParams, RouteInfo, SpectralResult
from lineup.gltf import plan_lineup_glb
from lineup.spectral.cache import BasisCache
from lineup.spectral.lineup import style_lineup
from lineup.surface import wear_materials
from worker.context import JobContext
from worker.kinds.common import fit_first, glb_extras, load, mesh_name, route_options, store_members

log = logging.getLogger("lineup.worker")


def run(ctx: JobContext[LineupParams]) -> SpectralResult:
    p, inp = ctx.params, ctx.record.inputs
    t = [time.perf_counter()]  # the stages' ends, for the log line (issue 22)
    ctx.progress(0.0, "loading meshes")
    style = load(ctx, inp["style"], mesh_name(ctx, p.style_mesh, "style"))
    protos = {name: load(ctx, key, name) for name, key in inp["prototypes"].items()}
    style, fit_report = fit_first(ctx, style, next(iter(protos.values())), list(protos.values()))
    t.append(time.perf_counter())
    cache = BasisCache(ctx.store)
    members = style_lineup(
        style, protos, p.weights, method=p.method, cache=cache,
        progress=ctx.progress.part(0.3 if fit_report else 0.02, 0.9), **route_options(p),
    )
    members = wear_materials(members, style, p.materials)
    t.append(time.perf_counter())
    route = RouteInfo.from_info(members[0].extras if members else None)
    # the route (fast / exact) and its error estimate, in the job's info while it runs on
    ctx.progress(0.9, "writing glTF", info={"route_info": route.public() if route else {}})
    key = ctx.result_key("lineup.glb")
    # streamed member by member: the line-up's binary chunk never exists as one bytes
    planned = plan_lineup_glb(members, extras=glb_extras(ctx),
                              displacement_colors=p.displacement_colors)
    t.append(time.perf_counter())  # the plan: the members' normals, hashes, JSON
    with ctx.store.open_write(key) as fh:
        planned.write(fh)
    t.append(time.perf_counter())
    stored = store_members(ctx, members, planned, key)
    t.append(time.perf_counter())
    log.info("line-up stages: read + fit %.2f s, line-up %.2f s, line-up GLB %.2f s "
             "(plan %.2f s, write %.2f s), member GLBs %.2f s",
             t[1] - t[0], t[2] - t[1], t[4] - t[2], t[3] - t[2], t[4] - t[3], t[5] - t[4])
    return SpectralResult(
        glb=key, members=stored,
        basis_cache=ctx.count_basis_cache(cache), route_info=route, fit_report=fit_report,
        # bands past the top of the spectrum were used up to it: say so (docs/api.md)
        weights_clamped=p.weights.clamped(style.n_vertices) or None,
    )
