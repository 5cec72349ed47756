"""The ``stylization`` kind: one or several content meshes, each stylized on its own
vertices.

``method`` ``neural`` (default): MeshNet Gram-matrix style; the style's Gram
matrices are cached in the artifact store (per style mesh, layer and weights
version), so every later job with that style skips them. ``cubic``: cubic
stylization (Liu & Jacobson 2019), the cube style, no network. Either way the
result is a GLB (one mesh, or a line-up of the members), the curves (losses or
energies) as JSON and the first member's as a plot.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from jobs.contract import StylizationParams, StylizationResult
from lineup.cubic import CubicParams
from lineup.gltf import plan_lineup_glb, plan_mesh_glb
from lineup.mesh import LineupMember, Mesh
from worker.context import JobContext, Reporter
from worker.kinds.common import glb_extras, load, store_members

#: ``(content, progress) -> (result mesh, its source mesh, curve, metrics)``
Stylizer = Callable[[Mesh, Reporter], tuple[Mesh, Mesh, list[dict[str, Any]], dict[str, Any]]]


def _cubic(settings: CubicParams) -> tuple[Stylizer, str]:
    from lineup.cubic import cubic_stylize  # lazy: only in cubic jobs

    def run(content: Mesh, part: Reporter) -> tuple[Mesh, Mesh, list, dict]:
        res = cubic_stylize(content, settings, progress=part)
        return res.mesh, content, res.energies, res.metrics

    return run, f"cubic, lambda {settings.cubeness:g}"


def _neural(ctx: JobContext[StylizationParams]) -> tuple[Stylizer, str]:
    # lazy: torch (~3 s), only in neural stylization jobs
    from lineup.neural.stylize import GramCache, stylize

    settings = ctx.params.settings()
    inp = ctx.record.inputs
    style: Any = load(ctx, inp["style"], "style") if inp.get("style") else ctx.params.style
    gram_cache = GramCache(ctx.store)

    def run(content: Mesh, part: Reporter) -> tuple[Mesh, Mesh, list, dict]:
        res = stylize(content, style, settings, progress=part, cache=gram_cache)
        return res.mesh, res.content_mesh or content, res.losses, res.metrics

    return run, f"{settings.preset}, {settings.layer}"


def _loss_png(losses: list[dict[str, Any]], title: str) -> bytes | None:
    """The loss curve as PNG bytes (lineup.neural.plots, via a temporary file)."""
    if not losses:
        return None

    from lineup.neural.plots import plot_losses  # lazy: matplotlib, only in stylization jobs

    with tempfile.TemporaryDirectory() as d:
        path = plot_losses(losses, Path(d) / "losses.png", title=title)
        return path.read_bytes()


def run(ctx: JobContext[StylizationParams]) -> StylizationResult:
    method, settings = ctx.params.method, ctx.params.settings()
    stylizer, plot_label = (_cubic(settings) if isinstance(settings, CubicParams)
                            else _neural(ctx))
    contents = list(ctx.record.inputs["content"].items())
    members: list[LineupMember] = []
    curves: dict[str, list[dict[str, Any]]] = {}
    metrics: dict[str, dict[str, Any]] = {}
    for i, (name, key) in enumerate(contents):
        part = ctx.progress.part(
            0.9 * i / len(contents), 0.9 * (i + 1) / len(contents),
            prefix=f"{name}: " if len(contents) > 1 else "",
        )
        mesh, source, curves[name], metrics[name] = stylizer(load(ctx, key, name), part)
        # with_vertices: on the user's own mesh the result keeps what it wears (UVs,
        # materials; lineup.surface)
        members.append(LineupMember(name=name, mesh=mesh.with_vertices(mesh.vertices, name),
                                    source_mesh=source,
                                    extras={"method": method, "metrics": metrics[name]}))
    ctx.progress(0.92, "writing glTF")
    key = ctx.result_key("lineup.glb")
    planned = (plan_mesh_glb(members[0].mesh, extras=glb_extras(ctx)) if len(members) == 1
               else plan_lineup_glb(members, extras=glb_extras(ctx)))
    with ctx.store.open_write(key) as fh:
        planned.write(fh)
    result = StylizationResult(glb=key, members=store_members(ctx, members, planned, key),
                               metrics=metrics,
                               losses=ctx.put_json("losses.json", curves))
    # one plot (of the first member: a line-up's members share style and settings)
    first, curve = next(iter(curves.items()))
    png = _loss_png(curve, f"{first} ({plot_label})")
    if png is not None:
        result.losses_png = ctx.result_key("losses.png")
        ctx.store.put_bytes(result.losses_png, png)
    return result
