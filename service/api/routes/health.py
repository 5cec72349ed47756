"""Operations: ``/healthz`` (alive), ``/readyz`` (Redis + store reachable), ``/metrics``.

``/healthz`` and ``/readyz`` need no key (probes have none) and show no tenant data.
``/metrics`` takes its own bearer token, ``LINEUP_METRICS_TOKEN`` (not an API key: a
tenant's key never sees other tenants' numbers): with it configured, a scrape without
the token is a 401 and one with it also gets the per-tenant families
(``lineup_tenant_*{tenant}``); with none configured, anyone gets the totals only.
"""

from __future__ import annotations

import hmac
from datetime import UTC, datetime
from functools import partial

from fastapi import APIRouter, Request, Response
from fastapi.concurrency import run_in_threadpool

from jobs.epoch import current_epoch
from jobs.metrics import render_metrics
from lineup.threads import describe, plan_threads
from service.api.builtin import ensure_builtin_once
from service.api.deps import Ctx
from service.core.problems import problem_response, problem_responses
from service.models import Health, Readiness

router = APIRouter(tags=["operations"])


@router.get("/healthz", response_model=Health, summary="Liveness: the process answers")
async def healthz() -> Health:
    return Health()


@router.get(
    "/readyz",
    response_model=Readiness,
    summary="Readiness: Redis and the artifact store are reachable",
    description="Also reports the Redis data epoch: `redis_data_lost_at` is set once the "
    "service noticed that Redis came back without its data (jobs created before then "
    "answer 410 job-lost; the built-in set is registered again by itself).",
    responses=problem_responses(503),
)
async def readyz(ctx: Ctx) -> Response | Readiness:
    redis_ok = await run_in_threadpool(ctx.jobs.ping)
    store_ok = await run_in_threadpool(ctx.store.ping)
    checks = {"redis": redis_ok, "store": store_ok}
    if not all(checks.values()):
        down = ", ".join(k for k, v in checks.items() if not v)
        return problem_response(
            503, "not-ready", f"not ready: {down} unreachable", instance="/readyz", checks=checks
        )
    epoch, lost_now = await run_in_threadpool(current_epoch, ctx.jobs, ctx.store)
    if lost_now:  # this request noticed the loss first: the built-in set comes back now
        ctx.state["builtin_ready"] = False
        await run_in_threadpool(ensure_builtin_once, ctx)
    lost_at = (datetime.fromtimestamp(epoch.lost_at, UTC).isoformat()
               if epoch.lost_at is not None else None)
    s = ctx.settings
    worker = plan_threads(s.worker_concurrency, override=s.threads).as_dict()
    worker.pop("applied")
    return Readiness(status="ready", checks=checks, epoch=epoch.id, redis_data_lost_at=lost_at,
                     threads={"api": describe(), "worker": worker})


@router.get(
    "/metrics",
    summary="Prometheus metrics (jobs by state, durations, cache hits)",
    response_class=Response,
    responses={200: {"description": "Prometheus text exposition format.",
                     "content": {"text/plain": {"schema": {"type": "string"}}}},
               **problem_responses(401, 503)},
)
async def metrics(ctx: Ctx, request: Request) -> Response:
    token = ctx.settings.metrics_token
    if token:
        scheme, _, given = (request.headers.get("authorization") or "").partition(" ")
        if scheme.lower() != "bearer" or not hmac.compare_digest(given.strip().encode(),
                                                                 token.encode()):
            return problem_response(
                401, "metrics-token-required", "send the metrics token: "
                "Authorization: Bearer <LINEUP_METRICS_TOKEN> (an API key is not one)",
                instance="/metrics", headers={"WWW-Authenticate": 'Bearer realm="metrics"'},
            )
    try:
        body, ctype = await run_in_threadpool(
            partial(render_metrics, ctx.jobs, per_tenant=bool(token)))
    except Exception as exc:  # Redis down: say so instead of a 500
        return problem_response(
            503, "metrics-unavailable", f"metrics are unavailable: {type(exc).__name__}",
            instance="/metrics",
        )
    return Response(body, media_type=ctype)
