"""What a job *does*: load inputs from the store, call the library, store the results.

:func:`run_job` is the whole life of one delivery of a job; the Celery tasks in
:mod:`worker.tasks` only call it. It

1. refuses to run a job that is unknown, already finished or canceled (a
   redelivered duplicate or a job canceled while queued);
2. counts the start (``attempts``) and fails the job as a *poison job* once it has
   been started more than ``max_attempts`` times -- each extra start means an earlier
   one killed its worker, and Celery would redeliver it for ever;
3. runs the kind's handler with a :class:`Reporter` that writes progress into the
   record and raises :class:`JobCanceled` at the next progress report after a cancel
   request (so the library's own loops are the stage boundaries);
4. ends the record: succeeded with result keys; failed with an ``input`` problem for
   :class:`~lineup.errors.LineupInputError` (the user's data: 4xx-like) or an
   ``internal`` one for anything else. It never lets an exception out, so bad data
   never kills a worker.

Results are written as ``results/<job id>/lineup.glb`` (the whole result) and
``results/<job id>/members/<name>.glb`` (each member).
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from celery.exceptions import SoftTimeLimitExceeded
from pydantic import ValidationError

import lineup
from jobs import metrics
from jobs.catalog import register_mesh
from jobs.config import Settings, get_settings
from jobs.logging import job_id_var
from jobs.problems import input_problem, problem
from jobs.records import (
    JobRecord,
    JobStatus,
    JobStore,
    PrototypeSetRecord,
)
from jobs.runtime import get_job_store, get_store
from lineup.errors import LineupInputError
from lineup.fit import FitParams
from lineup.fit.cache import FitCache
from lineup.gltf import lineup_to_glb, mesh_to_glb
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
        min_interval: float = 0.2, prefix: str = "",
    ) -> None:
        self.jobs, self.job_id = jobs, job_id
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
            self.min_interval, prefix or self.prefix,
        )

    def check_cancel(self) -> None:
        if self.jobs.is_cancel_requested(self.job_id):
            raise JobCanceled(self.job_id)

    def __call__(
        self, fraction: float, stage: str = "", info: dict[str, Any] | None = None
    ) -> None:
        now = time.monotonic()
        stage = f"{self.prefix}{stage}" if self.prefix else stage
        if stage == self._last_stage and now - self._last_t < self.min_interval:
            return
        self._last_t, self._last_stage = now, stage
        self.check_cancel()
        f = min(1.0, max(0.0, float(fraction)))
        self.jobs.set_progress(self.job_id, self.lo + f * (self.hi - self.lo), stage, info)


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
        ctx.store.put_bytes(key, mesh_to_glb(named, extras=m.extras or None))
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
    ctx.store.put_bytes(key, mesh_to_glb(fitted, extras={**_glb_extras(ctx), "fit": report}))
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
    glb = lineup_to_glb(
        members,
        extras=_glb_extras(ctx),
        displacement_colors=bool(p.get("displacement_colors", False)),
    )
    key = ctx.result_key("lineup.glb")
    ctx.store.put_bytes(key, glb)
    member_keys = _store_members(ctx, members)
    out = {
        "glb": key,
        "members": member_keys,
        "basis_cache": ctx.count_basis_cache(cache),
        "route": route,
    }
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
    ctx.store.put_bytes(key, mesh_to_glb(out, extras=extras))
    members = _store_members(ctx, [LineupMember("mix", out, content, extras)])
    res = {"glb": key, "members": members, "basis_cache": ctx.count_basis_cache(cache),
           "route": _route_summary(info)}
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
    basis = _get_or_compute(cache, mesh, k, lap, mass, ctx.progress.part(0.0, 0.95))
    out = _basis_summary(basis)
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
        # a large family that is a midpoint subdivision is mixed on its coarse level
        # (lineup.spectral.multilevel): its line-ups and previews read that level's bases
        level = multilevel.level_for(mesh, MixWeights(), mesh.n_vertices)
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
        ctx.store.put_bytes(key, mesh_to_glb(members[0].mesh, extras=_glb_extras(ctx)))
    else:
        ctx.store.put_bytes(key, lineup_to_glb(members, extras=_glb_extras(ctx)))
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
    ``fail`` ("input" | "internal"), ``ignore_soft_limit`` (run into the hard limit).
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
    steps = max(1, int(seconds / 0.1))
    for i in range(steps):
        ctx.progress(i / steps, "sleeping", {"step": i, "pid": os.getpid()})
        try:
            time.sleep(seconds / steps)
        except Exception as exc:  # only the test of the hard time limit swallows the soft one

            if not (p.get("ignore_soft_limit") and isinstance(exc, SoftTimeLimitExceeded)):
                raise
    ctx.progress.check_cancel()
    return {"slept": seconds, "pid": os.getpid(), "json": ctx.put_json("sleep.json", p)}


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


def run_job(job_id: str, settings: Settings | None = None) -> dict[str, Any]:
    """Run one delivery of a job to its end; never raises. Returns a small summary."""
    s = settings or get_settings()
    jobs, store = get_job_store(s), get_store(s)
    token = job_id_var.set(job_id)
    try:
        return _run(job_id, s, jobs, store)
    finally:
        job_id_var.reset(token)


def _run(job_id: str, s: Settings, jobs: JobStore, store: ArtifactStore) -> dict[str, Any]:
    rec = jobs.get(job_id)
    if rec is None:
        log.warning("job record not found; dropping the task")
        return {"status": "missing"}
    if rec.status.terminal:
        log.info("job already %s; not running it again", rec.status.value)
        return {"status": rec.status.value}
    if jobs.is_cancel_requested(job_id):
        jobs.mark_canceled(job_id)
        return {"status": "canceled"}
    rec = jobs.mark_running(job_id, worker=f"{socket.gethostname()}:{os.getpid()}")
    if rec is None or rec.status is not JobStatus.running:
        return {"status": rec.status.value if rec else "missing"}
    if rec.attempts > 1:
        jobs.incr_counter(metrics.REDELIVERIES, rec.kind)
        log.warning("job redelivered (attempt %d of %d)", rec.attempts, s.max_attempts)
    if rec.attempts > s.max_attempts:
        # every earlier start ended with its worker dead (else it would be terminal)
        err = problem(
            "poison-job", "Job crashed its worker", 500,
            f"the job was started {rec.attempts - 1} times and each time its worker process "
            f"died; it is not retried again (max_attempts={s.max_attempts})",
            "internal", attempts=rec.attempts - 1,
        )
        _after(rec, jobs, "failed")
        jobs.mark_failed(job_id, err)
        log.error("poison job failed after %d attempts", rec.attempts - 1)
        return {"status": "failed"}

    handler = HANDLERS.get(rec.kind)
    ctx = JobContext(rec, jobs, store, s, Reporter(jobs, job_id))
    t0 = time.perf_counter()
    try:
        if handler is None:
            raise LineupInputError(f"unknown job kind {rec.kind!r}", code="unknown-kind")
        ctx.progress(0.0, "starting")
        result = handler(ctx)
    except JobCanceled:
        _after(rec, jobs, "canceled")
        jobs.mark_canceled(job_id)
        log.info("job canceled")
        return {"status": "canceled"}
    except ValidationError as exc:  # parameters that the library's models refuse
        msg = "; ".join(
            f"{'.'.join(map(str, e['loc'])) or 'params'}: {e['msg']}" for e in exc.errors()
        )
        _after(rec, jobs, "failed")
        jobs.mark_failed(job_id, problem(
            "invalid-parameters", "Invalid input", 422, f"invalid job parameters: {msg}", "input"
        ))
        return {"status": "failed"}
    except LineupInputError as exc:
        _after(rec, jobs, "failed")
        jobs.mark_failed(job_id, input_problem(exc))
        log.info("job failed on its input: %s", exc.detail, extra={"code": exc.code})
        return {"status": "failed"}
    except Exception as exc:  # noqa: BLE001 - any fault ends the job, never the worker

        if isinstance(exc, SoftTimeLimitExceeded):
            err = problem(
                "time-limit", "Job ran too long", 500,
                f"the job was stopped after its time limit of {s.task_soft_time_limit} s",
                "internal",
            )
        else:
            err = problem(
                "internal-error", "Internal error", 500,
                f"the job failed because of an internal error ({type(exc).__name__}); "
                f"the server log has the details under job id {job_id}",
                "internal", exception=type(exc).__name__,
            )
        log.exception("job failed with an internal error")
        _after(rec, jobs, "failed")
        jobs.mark_failed(job_id, err)
        return {"status": "failed"}
    # the set's basis status first: whoever sees the job finished sees the set ready
    _after(rec, jobs, "ready", result)
    jobs.mark_succeeded(job_id, result)
    log.info("job succeeded in %.2f s", time.perf_counter() - t0)
    return {"status": "succeeded"}


def _after(rec: JobRecord, jobs: JobStore, status: str, result: dict[str, Any] | None = None
           ) -> None:
    """Side effects of a finished job on other records (prototype-set basis status)."""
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
