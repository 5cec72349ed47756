"""What a job *does*: load inputs from the store, call the library, store the results.

:func:`run_job` is the whole life of one delivery of a job; the Celery tasks in
:mod:`worker.tasks` only call it. It

1. claims the job (:func:`jobs.leases.claim`): a job that is unknown, finished,
   canceled, or running elsewhere under a live lease is not run (a duplicate
   delivery); the claim counts the start (``attempts``) and takes the lease;
2. fails the job as a *poison job* once it has been started more than
   ``max_attempts`` times -- each extra start means an earlier one killed its worker;
3. runs the kind's handler beside a :class:`~jobs.leases.JobWatch` (lease renewal,
   cancel and soft time limit enforced even inside native code) with a
   :class:`Reporter` that writes progress into the record and raises
   :class:`JobCanceled` at the next progress report after a cancel request;
4. ends the record, fenced by its attempt (a re-queued runner cannot overwrite its
   successor): succeeded with result keys; failed with an ``input`` problem for
   :class:`~lineup.errors.LineupInputError` (the user's data: 4xx-like) or an
   ``internal`` one for anything else; the write waits out a Redis outage. It never
   lets an exception out, so bad data never kills a worker.

Results are written as ``results/<job id>/lineup.glb`` (the whole result) and
``results/<job id>/members/<name>.glb`` (each member): fixed keys per job, each file
written atomically (temporary file + rename), so a job run twice replaces its result
and never leaves a half-written or a second copy.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from celery.exceptions import SoftTimeLimitExceeded
from pydantic import ValidationError
from redis.exceptions import RedisError

import lineup
from jobs import metrics
from jobs.catalog import register_mesh
from jobs.config import Settings, get_settings
from jobs.leases import JobWatch, claim
from jobs.logging import job_id_var
from jobs.problems import input_problem, problem, time_limit_problem
from jobs.runtime import get_job_store, get_store
from jobs.store import (
    JobRecord,
    JobStore,
    PrototypeSetRecord,
)
from lineup.errors import LineupInputError
from lineup.fit import FitParams
from lineup.fit.cache import FitCache
from lineup.gltf import write_lineup_glb, write_mesh_glb
from lineup.mesh import LineupMember, Mesh
from lineup.naming import file_safe_name, unique_names
from lineup.spectral import multilevel
from lineup.spectral.cache import BasisCache
from lineup.spectral.lineup import style_lineup
from lineup.spectral.mixing import mix_by_method
from lineup.spectral.weights import MixWeights
from lineup.store import ArtifactStore, get_mesh

log = logging.getLogger("lineup.worker")


class JobCanceled(Exception):  # noqa: N818 - a signal, not an error
    """Raised inside a job when its cancel was requested."""


# --------------------------------------------------------------------------- progress


class Reporter:
    """Progress callback handed to the library: ``reporter(fraction, stage, info=None)``.

    Writes at most one progress update per ``min_interval`` seconds (stage changes
    always go through), maps ``fraction`` into ``[lo, hi]`` of the whole job for
    multi-step jobs (:meth:`part`), and raises :class:`JobCanceled` when the job's
    cancel flag is set.
    """

    def __init__(
        self, jobs: JobStore, job_id: str, lo: float = 0.0, hi: float = 1.0,
        min_interval: float = 0.2, prefix: str = "", stop: threading.Event | None = None,
    ) -> None:
        self.jobs, self.job_id = jobs, job_id
        #: set by the job's watch when its lease was lost: stop at the next report
        self.stop = stop
        self.lo, self.hi = lo, hi
        self.min_interval = min_interval
        self.prefix = prefix
        self._last_t = 0.0
        self._last_stage: str | None = None
        self._last_cancel_check = 0.0

    def part(self, lo: float, hi: float, prefix: str = "") -> Reporter:
        """A reporter for the sub-range ``[lo, hi]`` of this one (fractions of it)."""
        span = self.hi - self.lo
        return Reporter(
            self.jobs, self.job_id, self.lo + lo * span, self.lo + hi * span,
            self.min_interval, prefix or self.prefix, self.stop,
        )

    def check_cancel(self) -> None:
        lost = self.stop is not None and self.stop.is_set()
        if lost or self.jobs.is_cancel_requested(self.job_id):
            raise JobCanceled(self.job_id)

    def __call__(
        self, fraction: float, stage: str = "", info: dict[str, Any] | None = None
    ) -> None:
        now = time.monotonic()
        stage = f"{self.prefix}{stage}" if self.prefix else stage
        if stage == self._last_stage and now - self._last_t < self.min_interval:
            return
        self._last_t, self._last_stage = now, stage
        f = min(1.0, max(0.0, float(fraction)))
        try:
            self.check_cancel()
            self.jobs.set_progress(self.job_id, self.lo + f * (self.hi - self.lo), stage, info)
        except RedisError:  # progress is best effort: a Redis blip must not fail the job
            log.debug("progress not recorded: Redis unreachable")


@dataclass
class JobContext:
    """What a handler gets."""

    record: JobRecord
    jobs: JobStore
    store: ArtifactStore
    settings: Settings
    progress: Reporter

    @property
    def job_id(self) -> str:
        return self.record.id

    def result_key(self, name: str) -> str:
        return f"results/{self.job_id}/{name}"

    def put_json(self, name: str, obj: Any) -> str:
        key = self.result_key(name)
        self.store.put_bytes(key, json.dumps(obj, default=_json_default).encode())
        return key

    def count_basis_cache(self, cache: Any) -> dict[str, int]:
        hits, misses = int(getattr(cache, "hits", 0)), int(getattr(cache, "misses", 0))
        if hits:
            self.jobs.incr_counter(metrics.BASIS_CACHE, "hit", hits)
        if misses:
            self.jobs.incr_counter(metrics.BASIS_CACHE, "miss", misses)
        return {"hits": hits, "misses": misses}


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if hasattr(o, "model_dump"):
        return o.model_dump(mode="json")
    return str(o)


def _load(ctx: JobContext, key: str, name: str | None = None) -> Any:
    try:
        mesh = get_mesh(ctx.store, key)
    except KeyError:
        raise LineupInputError(
            f"input mesh {key!r} is no longer in the store", code="mesh-missing"
        ) from None
    if name is not None:
        mesh = Mesh(mesh.vertices, mesh.faces, name)
    return mesh


def _mesh_name(ctx: JobContext, mesh_id: Any, default: str) -> str:
    """The catalogue name of an input mesh (``params`` carry the ids), else ``default``."""
    if isinstance(mesh_id, str):
        rec = ctx.jobs.get_mesh(mesh_id, ctx.record.tenant)
        if rec is not None and rec.name:
            return rec.name
    return default


def _store_members(ctx: JobContext, members: list[Any]) -> dict[str, str]:
    names = dict(zip([m.name for m in members],
                     unique_names([m.name for m in members], file_safe_name), strict=True))
    out: dict[str, str] = {}
    for m in members:
        key = ctx.result_key(f"members/{names[m.name]}.glb")
        # the node inside a member's own GLB carries the member's name, as in the line-up
        named = m.mesh.with_vertices(m.mesh.vertices, name=m.name)
        # streamed into the store (tmp file + rename locally): no bytes of the GLB
        with ctx.store.open_write(key) as fh:
            write_mesh_glb(fh, named, extras=m.extras or None)
        out[m.name] = key
    return out


def _glb_extras(ctx: JobContext) -> dict[str, Any]:
    return {
        "job_id": ctx.job_id,
        "kind": ctx.record.kind,
        "params": ctx.record.params,
        "lineup_version": lineup.__version__,
    }


# --------------------------------------------------------------------------- handlers


def _fit_first(
    ctx: JobContext, style: Mesh, template: Mesh, prior: list[Mesh]
) -> tuple[Mesh, dict[str, Any] | None]:
    """A line-up's / mix's first stage: a style of another connectivity gets the
    template's fitted onto it (``params["fit"] == "auto"``, the default); with ``never``
    it goes on unchanged and the mixer refuses it (``topology-mismatch``)."""
    if style.topology_id == template.topology_id or ctx.record.params.get("fit") == "never":
        return style, None
    cache = FitCache(ctx.store)
    fitted, report = cache.get_or_fit(style, template, prior,
                                      progress=ctx.progress.part(0.0, 0.3, "fit: "))
    return fitted.with_vertices(fitted.vertices, name=style.name), \
        {**report, "cache": "hit" if cache.hits else "miss"}


def handle_fit(ctx: JobContext) -> dict[str, Any]:
    """Fit a prototype set's connectivity onto a mesh: the result is a new catalogue
    mesh (``fitted_from``, the report) that mixes with the set (lineup.fit)."""
    p, inp = ctx.record.params, ctx.record.inputs
    ctx.progress(0.0, "loading meshes")
    source_name = _mesh_name(ctx, p.get("mesh_id"), "mesh")
    mesh = _load(ctx, inp["mesh"], source_name)
    template = _load(ctx, inp["template"], p.get("template") or "template")
    prior = [_load(ctx, key, name) for name, key in inp["prototypes"].items()]
    params = FitParams.model_validate({k: v for k, v in p.items() if k in FitParams.model_fields})
    cache = FitCache(ctx.store)
    fitted, report = cache.get_or_fit(mesh, template, prior, params,
                                      progress=ctx.progress.part(0.02, 0.9))
    ctx.progress(0.9, "storing the fitted mesh")
    fitted = fitted.with_vertices(fitted.vertices, name=f"{source_name}-fitted")
    rec = register_mesh(ctx.jobs, ctx.store, ctx.record.tenant, fitted, fitted.name,
                        fitted_from=p.get("mesh_id"), fit_report=report)
    key = ctx.result_key("lineup.glb")
    with ctx.store.open_write(key) as fh:
        write_mesh_glb(fh, fitted, extras={**_glb_extras(ctx), "fit": report})
    members = _store_members(ctx, [LineupMember(fitted.name, fitted, None, {"fit": report})])
    return {"glb": key, "members": members, "mesh_id": rec.id, "report": report,
            "fit_cache": "hit" if cache.hits else "miss"}


def handle_lineup(ctx: JobContext) -> dict[str, Any]:
    """One style car -> the whole prototype family wearing it (spectral-lineups paper)."""
    p, inp = ctx.record.params, ctx.record.inputs
    ctx.progress(0.0, "loading meshes")
    style = _load(ctx, inp["style"], _mesh_name(ctx, p.get("style_mesh"), "style"))
    protos = {name: _load(ctx, key, name) for name, key in inp["prototypes"].items()}
    weights = MixWeights.model_validate(p.get("weights") or {})
    style, fit_report = _fit_first(ctx, style, next(iter(protos.values())), list(protos.values()))
    cache = BasisCache(ctx.store)
    kwargs: dict[str, Any] = {"method": p.get("method", "spectral"), "cache": cache}
    if p.get("solver"):
        kwargs["solver"] = p["solver"]
    members = style_lineup(
        style, protos, weights, progress=ctx.progress.part(0.3 if fit_report else 0.02, 0.9),
        **kwargs,
    )
    route = _route_summary(members[0].extras if members else {})
    # the route (fast / exact) and its error estimate, in the job's info while it runs on
    ctx.progress(0.9, "writing glTF", info={"route": route})
    key = ctx.result_key("lineup.glb")
    # streamed member by member: the line-up's binary chunk never exists as one bytes
    with ctx.store.open_write(key) as fh:
        write_lineup_glb(
            fh,
            members,
            extras=_glb_extras(ctx),
            displacement_colors=bool(p.get("displacement_colors", False)),
        )
    member_keys = _store_members(ctx, members)
    out = {
        "glb": key,
        "members": member_keys,
        "basis_cache": ctx.count_basis_cache(cache),
        "route": route,
    }
    # bands past the top of the spectrum were used up to it: say so (docs/api.md)
    clamped = weights.clamped(style.n_vertices)
    if clamped:
        out["weights_clamped"] = clamped
    return {**out, "fit_report": fit_report} if fit_report else out


#: The route fields a job's result repeats from the library's info (solver="auto").
ROUTE_FIELDS = ("route", "error_estimate", "tolerance", "degree", "filter", "cut_exact",
                "exact_unavailable", "fast_rejected", "level")


def _route_summary(info: dict[str, Any]) -> dict[str, Any]:
    """Which route ran (exact / fast / mean) and the fast route's error estimate."""
    return {k: info[k] for k in ROUTE_FIELDS if k in info}


def handle_mix(ctx: JobContext) -> dict[str, Any]:
    """Content's low frequencies + style's high frequencies (one pair), or the mean."""
    p, inp = ctx.record.params, ctx.record.inputs
    ctx.progress(0.0, "loading meshes")
    content = _load(ctx, inp["content"], _mesh_name(ctx, p.get("content_mesh"), "content"))
    style = _load(ctx, inp["style"], _mesh_name(ctx, p.get("style_mesh"), "style"))
    weights = MixWeights.model_validate(p.get("weights") or {})
    style, fit_report = _fit_first(ctx, style, content, [content])
    cache = BasisCache(ctx.store)
    kwargs: dict[str, Any] = {"solver": p["solver"]} if p.get("solver") else {}
    got = mix_by_method(content, style, weights, method=p.get("method") or "spectral",
                        cache=cache, progress=ctx.progress.part(0.3 if fit_report else 0.02, 0.9),
                        return_info=True, **kwargs)
    # ``mean`` uses no spectrum and returns the vertices only
    V, info = got if isinstance(got, tuple) else (got, {"route": "mean"})
    ctx.progress(0.9, "writing glTF", info={"route": _route_summary(info)})
    out = content.with_vertices(V, name=f"{content.name}-{style.name}")
    extras = _glb_extras(ctx)
    key = ctx.result_key("lineup.glb")
    with ctx.store.open_write(key) as fh:
        write_mesh_glb(fh, out, extras=extras)
    members = _store_members(ctx, [LineupMember("mix", out, content, extras)])
    res = {"glb": key, "members": members, "basis_cache": ctx.count_basis_cache(cache),
           "route": _route_summary(info)}
    clamped = weights.clamped(min(content.n_vertices, style.n_vertices))
    if clamped:
        res["weights_clamped"] = clamped
    return {**res, "fit_report": fit_report} if fit_report else res


def _basis_params(p: dict[str, Any], default_k: int) -> tuple[int, str, str]:
    return int(p.get("k") or default_k), p.get("laplacian", "cotangent"), p.get("mass", "voronoi")


def _basis_summary(basis: Any) -> dict[str, Any]:
    ev = [float(x) for x in basis.eigenvalues[:10]]
    return {
        "key": basis.key,
        "k": int(basis.k),
        "n": int(basis.n),
        "laplacian": basis.laplacian,
        "mass": basis.mass_kind,
        "solver": getattr(basis, "solver", ""),
        "seconds": float(getattr(basis, "seconds", 0.0)),
        "eigenvalues_head": ev,
    }


def _get_or_compute(cache: Any, mesh: Any, k: int, lap: str, mass: str, progress: Reporter) -> Any:
    return cache.get_or_compute(mesh, k, laplacian=lap, mass=mass, progress=progress)


def handle_basis(ctx: JobContext) -> dict[str, Any]:
    """Compute (or find) one mesh's eigenbasis and cache it in the store."""
    p = ctx.record.params
    k, lap, mass = _basis_params(p, ctx.settings.prototype_basis_k)
    mesh = _load(ctx, ctx.record.inputs["mesh"])
    cache = BasisCache(ctx.store)
    level = None
    if p.get("level", "auto") == "auto":
        # the level a band-limited mix of bands ending at k runs on: what a preview of
        # a large family asks for (its 409 names this job), never a fine-level solve
        level = multilevel.level_for_top(mesh, int(p.get("band_top") or k), cache)
        if level is not None:
            mesh = level.restrict(mesh, mesh.name)
    basis = _get_or_compute(cache, mesh, k, lap, mass, ctx.progress.part(0.0, 0.95))
    out = _basis_summary(basis)
    if level is not None:
        out["level"] = level.summary()  # as a line-up's route reports it
    return {"basis": out, "basis_cache": ctx.count_basis_cache(cache)}


def handle_prototype_set(ctx: JobContext) -> dict[str, Any]:
    """Bases for every member of a prototype set, computed once and cached for reuse."""
    p, inp = ctx.record.params, ctx.record.inputs
    owner, set_name = p.get("owner") or ctx.record.tenant, p.get("set")
    _set_pset(ctx, owner, set_name, "running")
    k, lap, mass = _basis_params(p, ctx.settings.prototype_basis_k)
    cache = BasisCache(ctx.store)
    members = list(inp["members"].items())
    bases: dict[str, Any] = {}
    for i, (name, key) in enumerate(members):
        mesh = _load(ctx, key, name)
        # a large family is mixed on its coarse level (lineup.spectral.multilevel: a
        # detected subdivision, else a decimated level stored in the cache, so that the
        # line-up and preview processes restrict to the same one): they read its bases
        level = multilevel.level_for(mesh, MixWeights(), mesh.n_vertices, cache)
        if level is not None:
            mesh = level.restrict(mesh, name)
        # a default k larger than a small mesh's spectrum is clamped, not an error
        kk = min(k, max(1, mesh.n_vertices - 1)) if not p.get("k") else k
        part = ctx.progress.part(i / len(members), (i + 1) / len(members), prefix=f"{name}: ")
        basis = _get_or_compute(cache, mesh, kk, lap, mass, part)
        bases[name] = _basis_summary(basis)
    return {"bases": bases, "basis_cache": ctx.count_basis_cache(cache)}


def _set_pset(ctx: JobContext, owner: str, name: str | None, status: str, k: int | None = None
              ) -> None:
    if not name:
        return

    def fn(rec: PrototypeSetRecord) -> None:
        if rec.basis_job_id in (None, ctx.job_id):
            rec.basis_status = status
            rec.basis_job_id = ctx.job_id
            if k is not None:
                rec.basis_k = k

    ctx.jobs.update_prototype_set(name, owner, fn)


def _loss_png(losses: list[dict[str, Any]], title: str) -> bytes | None:
    """The loss curve as PNG bytes (lineup.neural.plots, via a temporary file)."""
    if not losses:
        return None

    from lineup.neural.plots import plot_losses  # lazy: matplotlib, only in stylization jobs

    with tempfile.TemporaryDirectory() as d:
        path = plot_losses(losses, Path(d) / "losses.png", title=title)
        return path.read_bytes()


def handle_stylization(ctx: JobContext) -> dict[str, Any]:
    """Stylization of one or several content meshes, each on its own vertices.

    ``method`` ``neural`` (default): MeshNet Gram-matrix style; the style's Gram
    matrices are cached in the artifact store (per style mesh, layer and weights
    version), so every later job with that style skips them. ``cubic``: cubic
    stylization (Liu & Jacobson 2019), the cube style, no network.
    """
    p, inp = ctx.record.params, ctx.record.inputs
    method = p.get("method", "neural")
    if method == "cubic":
        from lineup.cubic import CubicParams, cubic_stylize  # lazy: only in cubic jobs

        cparams = CubicParams.model_validate(
            {k: v for k, v in p.items() if k in CubicParams.model_fields})

        def run(content: Mesh, part: Any) -> tuple[Mesh, Mesh, list, dict]:
            res = cubic_stylize(content, cparams, progress=part)
            return res.mesh, content, res.energies, res.metrics

        plot_label = f"cubic, lambda {cparams.cubeness:g}"
    else:
        # lazy: torch (~3 s), only in neural stylization jobs
        from lineup.neural.stylize import GramCache, StylizeParams, stylize

        style: Any = (_load(ctx, inp["style"], "style") if inp.get("style")
                      else p.get("style", "cube"))
        params = StylizeParams.model_validate(
            {k: v for k, v in p.items() if k in StylizeParams.model_fields}
        )
        gram_cache = GramCache(ctx.store)

        def run(content: Mesh, part: Any) -> tuple[Mesh, Mesh, list, dict]:
            res = stylize(content, style, params, progress=part, cache=gram_cache)
            return res.mesh, res.content_mesh or content, res.losses, res.metrics

        plot_label = f"{params.preset}, {params.layer}"
    contents = list(inp["content"].items())
    members: list[Any] = []
    all_losses: dict[str, Any] = {}
    all_metrics: dict[str, Any] = {}
    for i, (name, key) in enumerate(contents):
        content = _load(ctx, key, name)
        part = ctx.progress.part(
            0.9 * i / len(contents), 0.9 * (i + 1) / len(contents),
            prefix=f"{name}: " if len(contents) > 1 else "",
        )
        mesh, source, curve, metrics = run(content, part)
        members.append(LineupMember(
            name=name,
            mesh=Mesh(mesh.vertices, mesh.faces, name),
            source_mesh=source,
            extras={"method": method, "metrics": metrics},
        ))
        all_losses[name] = curve
        all_metrics[name] = metrics
    ctx.progress(0.92, "writing glTF")
    key = ctx.result_key("lineup.glb")
    if len(members) == 1:
        with ctx.store.open_write(key) as fh:
            write_mesh_glb(fh, members[0].mesh, extras=_glb_extras(ctx))
    else:
        with ctx.store.open_write(key) as fh:
            write_lineup_glb(fh, members, extras=_glb_extras(ctx))
    result: dict[str, Any] = {
        "glb": key,
        "members": _store_members(ctx, members),
        "metrics": all_metrics,
        "losses": ctx.put_json("losses.json", all_losses),
    }
    # one plot (of the first member: a line-up's members share style and settings)
    first, losses = next(iter(all_losses.items()))
    png = _loss_png(losses, f"{first} ({plot_label})")
    if png is not None:
        result["losses_png"] = ctx.result_key("losses.png")
        ctx.store.put_bytes(result["losses_png"], png)
    return result


def handle_sleep(ctx: JobContext) -> dict[str, Any]:
    """Test-only job (``enable_test_tasks``): sleeps in steps, can crash or fail on demand.

    params: ``seconds`` (total), ``crash`` (SIGKILL its own process: a poison job),
    ``fail`` ("input" | "internal"), ``ignore_soft_limit`` (swallow the soft-limit signal),
    ``block`` (one uninterruptible sleep without progress reports), ``hold_gil``
    (an exponent: ``7 ** hold_gil`` holds the GIL for seconds, so no thread of the
    process runs).
    """
    if not ctx.settings.enable_test_tasks:
        raise LineupInputError("unknown job kind 'sleep'", code="unknown-kind")
    p = ctx.record.params
    if p.get("crash"):
        os.kill(os.getpid(), signal.SIGKILL)
    if p.get("fail") == "input":
        raise LineupInputError("the test asked for an input error", code="test-input-error")
    if p.get("fail") == "internal":
        raise RuntimeError("the test asked for an internal error")
    seconds = float(p.get("seconds", 1.0))
    if p.get("hold_gil"):  # a long C call that never releases the GIL (7**n in CPython)
        ctx.progress(0.0, "holding the GIL", {"pid": os.getpid()})
        _ = 7 ** int(p["hold_gil"])
    if p.get("block"):  # one long call that never reports (like a dense LAPACK solve)
        ctx.progress(0.0, "blocking", {"pid": os.getpid()})
        time.sleep(seconds)
    steps = 0 if p.get("block") else max(1, int(seconds / 0.1))
    for i in range(steps):
        ctx.progress(i / steps, "sleeping", {"step": i, "pid": os.getpid()})
        try:
            time.sleep(seconds / steps)
        except Exception as exc:  # only the test of the hard time limit swallows the soft one

            if not (p.get("ignore_soft_limit") and isinstance(exc, SoftTimeLimitExceeded)):
                raise
    ctx.progress.check_cancel()
    out = {"slept": seconds, "pid": os.getpid(), "json": ctx.put_json("sleep.json", p)}
    # every completed run of a test job: the chaos test counts duplicates with it
    ctx.jobs.r.rpush(ctx.jobs.system_key("test:completions"), ctx.job_id)
    return out


HANDLERS: dict[str, Callable[[JobContext], dict[str, Any]]] = {
    "lineup": handle_lineup,
    "mix": handle_mix,
    "basis": handle_basis,
    "prototype-set": handle_prototype_set,
    "stylization": handle_stylization,
    "fit": handle_fit,
    "sleep": handle_sleep,
}


# --------------------------------------------------------------------------- driver


def run_job(
    job_id: str, settings: Settings | None = None, *, killable: bool = False
) -> dict[str, Any]:
    """Run one delivery of a job to its end; never raises. Returns a small summary.

    ``killable``: the job runs in a Celery pool child, which its
    :class:`~jobs.leases.JobWatch` may SIGKILL to enforce a cancel or the soft time
    limit inside native code (a dense LAPACK solve never reaches a progress report).
    """
    s = settings or get_settings()
    jobs, store = get_job_store(s), get_store(s)
    token = job_id_var.set(job_id)
    try:
        return _run(job_id, s, jobs, store, killable)
    finally:
        job_id_var.reset(token)


def _run(
    job_id: str, s: Settings, jobs: JobStore, store: ArtifactStore, killable: bool
) -> dict[str, Any]:
    got = claim(jobs, job_id, f"{socket.gethostname()}:{os.getpid()}", s.lease_seconds)
    if got.outcome == "missing":
        log.warning("job record not found; dropping the task")
        return {"status": "missing"}
    if got.outcome == "held":
        log.info("job is running elsewhere (its lease is held); duplicate delivery dropped")
        return {"status": "duplicate"}
    if got.outcome == "canceled":
        jobs.mark_canceled(job_id)
        return {"status": "canceled"}
    rec = got.record
    assert rec is not None
    if got.outcome == "finished":
        log.info("job already %s; not running it again", rec.status.value)
        return {"status": rec.status.value}
    with JobWatch(jobs, job_id, got.attempt, got.lease, s, killable=killable) as watch:
        status, payload = _execute(rec, got.attempt, s, jobs, store, watch)
        _finish(jobs, rec, got.attempt, status, payload)
    return {"status": status}


def _execute(
    rec: JobRecord, attempt: int, s: Settings, jobs: JobStore, store: ArtifactStore,
    watch: JobWatch,
) -> tuple[str, Any]:
    """Run the handler: ``(status, result | problem | None)``; never raises."""
    if attempt > 1:
        jobs.incr_counter(metrics.REDELIVERIES, rec.kind)
        log.warning("job redelivered (attempt %d of %d)", attempt, s.max_attempts)
    if attempt > s.max_attempts:
        # every earlier start ended with its worker dead (else it would be terminal)
        log.error("poison job failed after %d attempts", attempt - 1)
        return "failed", problem(
            "poison-job", "Job crashed its worker", 500,
            f"the job was started {attempt - 1} times and each time its worker process "
            f"died; it is not retried again (max_attempts={s.max_attempts})",
            "internal", attempts=attempt - 1,
        )
    handler = HANDLERS.get(rec.kind)
    ctx = JobContext(rec, jobs, store, s, Reporter(jobs, rec.id, stop=watch.lost))
    t0 = time.perf_counter()
    try:
        if handler is None:
            raise LineupInputError(f"unknown job kind {rec.kind!r}", code="unknown-kind")
        ctx.progress(0.0, "starting")
        result = handler(ctx)
    except JobCanceled:
        log.info("job canceled")
        return "canceled", None
    except ValidationError as exc:  # parameters that the library's models refuse
        msg = "; ".join(
            f"{'.'.join(map(str, e['loc'])) or 'params'}: {e['msg']}" for e in exc.errors()
        )
        return "failed", problem(
            "invalid-parameters", "Invalid input", 422, f"invalid job parameters: {msg}", "input"
        )
    except LineupInputError as exc:
        log.info("job failed on its input: %s", exc.detail, extra={"code": exc.code})
        return "failed", input_problem(exc)
    except RedisError:
        # the job's own reads of records (catalogue names, prototype sets) failed: not
        # the job's fault. Nothing is written; the lease lapses and the reaper re-queues
        # it (one attempt counted) once Redis is back.
        log.warning("job interrupted: Redis unreachable; it will be re-queued")
        return "retry", None
    except Exception as exc:  # noqa: BLE001 - any fault ends the job, never the worker
        if isinstance(exc, SoftTimeLimitExceeded):
            return "failed", time_limit_problem(s.task_soft_time_limit)
        log.exception("job failed with an internal error")
        return "failed", problem(
            "internal-error", "Internal error", 500,
            f"the job failed because of an internal error ({type(exc).__name__}); "
            f"the server log has the details under job id {rec.id}",
            "internal", exception=type(exc).__name__,
        )
    log.info("job succeeded in %.2f s", time.perf_counter() - t0)
    return "succeeded", result


#: How long a finished job's last write waits for Redis to come back.
FINISH_RETRY_SECONDS = 120.0


def _finish(jobs: JobStore, rec: JobRecord, attempt: int, status: str, payload: Any) -> None:
    """Write the outcome, fenced by ``attempt``, retrying through a Redis outage: the
    result files are in the store already, and losing this write would run the job
    again."""
    if status == "retry":
        return
    deadline = time.monotonic() + FINISH_RETRY_SECONDS
    while True:
        try:
            # the set's basis status first: whoever sees the job finished sees the set ready
            _after(rec, jobs, "ready" if status == "succeeded" else status,
                   payload if status == "succeeded" else None)
            if status == "succeeded":
                jobs.mark_succeeded(rec.id, payload, attempt=attempt)
            elif status == "failed":
                jobs.mark_failed(rec.id, payload, attempt=attempt)
            else:
                jobs.mark_canceled(rec.id, attempt=attempt)
            return
        except RedisError:
            if time.monotonic() > deadline:
                log.error("could not record the job's end: Redis unreachable")
                return
            time.sleep(0.5)


def _mesh_keys(inputs: dict[str, Any]) -> list[str]:
    """The artifact-store keys of a job's input meshes (values or {name: key} maps)."""
    out: list[str] = []
    for v in inputs.values():
        if isinstance(v, str):
            out.append(v)
        elif isinstance(v, dict):
            out += [x for x in v.values() if isinstance(x, str)]
    return out


def _after(rec: JobRecord, jobs: JobStore, status: str, result: dict[str, Any] | None = None
           ) -> None:
    """Side effects of a finished job on other records: the tenant's prepared bases
    (for /v1/preview), the prototype-set basis status."""
    if status == "ready" and rec.kind in ("basis", "lineup", "mix", "prototype-set"):
        jobs.mark_prepared(rec.tenant, _mesh_keys(rec.inputs))
    if rec.kind != "prototype-set":
        return
    owner, name = rec.params.get("owner") or rec.tenant, rec.params.get("set")
    if not name:
        return
    k = None
    if result and result.get("bases"):
        k = min(int(b["k"]) for b in result["bases"].values())

    def fn(p: PrototypeSetRecord) -> None:
        if p.basis_job_id in (None, rec.id):
            p.basis_status = status
            p.basis_job_id = rec.id
            if k is not None:
                p.basis_k = k

    jobs.update_prototype_set(name, owner, fn)
