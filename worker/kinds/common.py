"""What several job kinds share: input meshes, member GLBs, the fit-first stage, the
route options of the library."""

from __future__ import annotations

from typing import Any

import lineup
from jobs.contract import SpectralOptions
from lineup.errors import LineupInputError
from lineup.fit.cache import FitCache
from lineup.glb_parts import PART_SUFFIX, member_part
from lineup.gltf import write_mesh_glb
from lineup.mesh import LineupMember, Mesh
from lineup.mesh_cache import MeshCache
from lineup.naming import file_safe_name, unique_names
from worker.context import JobContext

#: This process's decoded meshes between jobs (created with the first job's settings).
_MESHES: list[MeshCache] = []


def _mesh_cache(ctx: JobContext[Any]) -> MeshCache:
    if not _MESHES:
        _MESHES.append(MeshCache(ctx.settings.worker_mesh_cache_bytes, mapped=True))
    return _MESHES[0]


def load(ctx: JobContext[Any], key: str, name: str | None = None) -> Mesh:
    """An input mesh from the store (an input error when it is gone), renamed; a mesh
    read by an earlier job of this process comes decoded (:mod:`lineup.mesh_cache`)."""
    try:
        mesh = _mesh_cache(ctx).get(ctx.store, key)
    except KeyError:
        raise LineupInputError(
            f"input mesh {key!r} is no longer in the store", code="mesh-missing"
        ) from None
    # always a new Mesh (what it wears comes along, the arrays are shared): the kept
    # one's metadata dict is never the job's to change
    return mesh.with_vertices(mesh.vertices, name)


def mesh_name(ctx: JobContext[Any], mesh_id: str | None, default: str) -> str:
    """The catalogue name of an input mesh (the params carry the ids), else ``default``."""
    if isinstance(mesh_id, str):
        rec = ctx.jobs.get_mesh(mesh_id, ctx.record.tenant)
        if rec is not None and rec.name:
            return rec.name
    return default


def store_members(ctx: JobContext[Any], members: list[LineupMember],
                  lineup: Any = None, lineup_key: str | None = None) -> dict[str, str]:
    """Each member as its own GLB (``results/<job>/members/<name>.glb``): name -> key.

    With the job's GLB just stored (``lineup``: its plan, :func:`lineup.gltf.
    plan_lineup_glb` or :func:`~lineup.gltf.plan_mesh_glb`, at ``lineup_key``) a member
    whose bytes are all in it is stored as a part (``<name>.glb.part.json``, a few KB:
    :mod:`lineup.glb_parts`) that the download assembles from that file -- the same
    bytes as its own GLB, without casting and writing them again (~0.45 s and 215 MB
    for five 1.56M-vertex members).
    """
    names = dict(zip([m.name for m in members],
                     unique_names([m.name for m in members], file_safe_name), strict=True))
    out: dict[str, str] = {}
    for m in members:
        # the node inside a member's own GLB carries the member's name, as in the line-up
        named = m.mesh.with_vertices(m.mesh.vertices, name=m.name)
        part = (member_part(lineup, named, m.extras or None, lineup_key)
                if lineup is not None and lineup_key is not None else None)
        if part is not None:
            key = ctx.result_key(f"members/{names[m.name]}{PART_SUFFIX}")
            ctx.store.put_bytes(key, part.to_json())
        else:
            key = ctx.result_key(f"members/{names[m.name]}.glb")
            # streamed into the store (tmp file + rename locally): no bytes of the GLB
            with ctx.store.open_write(key) as fh:
                write_mesh_glb(fh, named, extras=m.extras or None)
        out[m.name] = key
    return out


def glb_extras(ctx: JobContext[Any]) -> dict[str, Any]:
    """What every result GLB says about the job that wrote it."""
    return {
        "job_id": ctx.job_id,
        "kind": ctx.record.kind,
        "params": ctx.record.params,
        "lineup_version": lineup.__version__,
    }


def fit_first(
    ctx: JobContext[Any], style: Mesh, template: Mesh, prior: list[Mesh]
) -> tuple[Mesh, dict[str, Any] | None]:
    """A line-up's / mix's first stage: a style of another connectivity gets the
    template's fitted onto it (``fit`` ``auto``, the default); with ``never`` it goes
    on unchanged and the mixer refuses it (``topology-mismatch``)."""
    params: SpectralOptions = ctx.params
    if style.topology_id == template.topology_id or params.fit == "never":
        return style, None
    cache = FitCache(ctx.store)
    fitted, report = cache.get_or_fit(style, template, prior,
                                      progress=ctx.progress.part(0.0, 0.3, "fit: "))
    return fitted.with_vertices(fitted.vertices, name=style.name), \
        {**report, "cache": "hit" if cache.hits else "miss"}


def route_options(params: SpectralOptions) -> dict[str, Any]:
    """The library's keyword arguments of a line-up's or mix's route (the one place
    that spells them)."""
    return {"route": params.route, "route_tolerance": params.route_tolerance}
