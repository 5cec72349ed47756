"""The FastAPI application: :func:`create_app`.

``uvicorn --factory service.main:create_app`` (or ``lineup api``) serves it. All
state lives outside the process -- job records and the catalogue in Redis
(:mod:`jobs.store`), files in the artifact store -- so any number of API
processes can run side by side, and a restarted API sees the whole job history.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from fastapi.concurrency import run_in_threadpool
from fastapi.openapi.utils import get_openapi
from redis import Redis
from starlette.types import Scope

import lineup
from jobs import runtime
from jobs.config import Settings, get_settings
from jobs.logging import configure_logging
from jobs.reaper import start_reaper
from jobs.store import JobStore
from lineup.store import ArtifactStore
from lineup.threads import apply_thread_policy
from service.api.builtin import ensure_builtin_once
from service.api.common import register_artifacts
from service.api.deps import AppContext
from service.api.event_hub import end_streams_on_signals
from service.api.preview_cache import PreviewCache
from service.api.routes import (
    events,
    health,
    jobs,
    lineups,
    meshes,
    mixes,
    preview,
    prototype_sets,
    stylizations,
    webhooks,
)
from service.core.middleware import (
    MULTIPART_OVERHEAD,
    BodyLimitMiddleware,
    ErrorBoundaryMiddleware,
    RequestContextMiddleware,
)
from service.core.problems import PROBLEM_MEDIA_TYPE, Problem, install_problem_handlers
from service.core.security import Authenticator, KeyRing
from service.core.tokens import TokenVerifier
from service.docs_mount import mount_docs
from service.studio_mount import mount_studio

log = logging.getLogger("lineup.api")

DESCRIPTION = """\
Design line-ups by mesh style transfer.

Upload a style car (`POST /v1/meshes`), start a line-up over the built-in prototype
family (`POST /v1/lineups`), follow the job (`GET /v1/jobs/{id}`) and download the
glTF line-up (`GET /v1/jobs/{id}/result.glb`). `POST /v1/preview` re-mixes in real
time from cached eigenbases.

**Authentication**: `Authorization: Bearer <API key>`; every key belongs to one
tenant, and a tenant never sees another tenant's meshes or jobs (they are 404).
OAuth2 / OIDC access tokens (JWTs) of the issuers the operator configured go in the same
header: a claim names the tenant, and the scopes `lineup:read` (GET) and
`lineup:write` (POST, DELETE) say what the token may do.

**Errors** are RFC 9457 `application/problem+json` documents with a stable `code`.

**Idempotency**: send `Idempotency-Key: <unique string>` on a job POST to make a retry
safe: the same key with the same body returns the same job, with another body 422.
"""

def create_app(
    settings: Settings | None = None,
    *,
    redis: Redis | None = None,
    store: ArtifactStore | None = None,
) -> FastAPI:
    """Build the app for ``settings`` (default: the ``LINEUP_*`` environment).

    Args:
        settings: configuration; tests pass one with a unique ``namespace``.
        redis: a Redis client (default: one pooled client for ``settings.redis_url``).
        store: the artifact store (default: ``settings.store_location``).
    """
    s = settings or get_settings()
    configure_logging(s.log_level, s.json_log_lines)
    # the thread policy (lineup.threads) of this process: previews mix in its threads,
    # one request's BLAS at a time per core budget; reported in /readyz
    apply_thread_policy(1, override=s.threads)
    r = redis if redis is not None else runtime.redis_client(s.redis_url)
    st = store if store is not None else runtime.artifact_store(s.store_location)
    keyring = KeyRing(s.api_key_map())
    tokens = TokenVerifier(s.oauth_issuer_list)  # a JWKS file is read (and checked) here
    if not len(keyring) and not len(tokens):
        log.warning("no API keys (LINEUP_API_KEYS / LINEUP_API_KEYS_FILE) and no token "
                    "issuers (LINEUP_OAUTH_ISSUERS) configured: every /v1 request will be "
                    "refused")
    ctx = AppContext(
        settings=s,
        keyring=keyring,
        auth=Authenticator(keyring, tokens),
        redis=r,
        jobs=JobStore(r, s.namespace, ttl_seconds=s.result_ttl_seconds),
        store=st,
        preview=PreviewCache(st, bases=s.preview_cache_bases),
    )

    register_artifacts(ctx.jobs, st)  # the look-ups' witnesses after a data loss

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        try:
            await run_in_threadpool(ensure_builtin_once, ctx)
        except Exception:  # Redis may come up later; the first request retries
            log.exception("registering the built-in prototype set failed at start-up")
        # the API runs a reaper too (one of all reapers acts at a time): it outlives the
        # workers it watches, so a killed worker never takes the active reaper with it
        reaper = start_reaper(s, ctx.jobs, "api") if s.api_reaper else None
        # a stop signal ends the open event streams first (uvicorn waits for them)
        restore_signals = end_streams_on_signals(lambda: getattr(app.state, "event_hub", None))
        yield
        restore_signals()
        if reaper is not None:
            reaper.stop()
        event_hub = getattr(app.state, "event_hub", None)  # the SSE routes' reader
        if event_hub is not None:
            await event_hub.aclose()  # ends the open streams quietly

    app = FastAPI(
        title="Lineup",
        version=lineup.__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        docs_url=None,  # served by mount_docs below, from local files
        redoc_url=None,
        openapi_tags=[
            {"name": "meshes", "description": "Upload and download meshes."},
            {"name": "prototype sets", "description": "Families of prototypes."},
            {"name": "jobs", "description": "Line-ups, mixes, bases, stylizations."},
            {"name": "webhooks", "description": "Signed notifications of job events."},
            {"name": "preview", "description": "Real-time re-mix."},
            {"name": "operations", "description": "Health, readiness, metrics."},
        ],
    )
    app.state.ctx = ctx
    install_problem_handlers(app)


    for module in (meshes, prototype_sets, lineups, mixes, stylizations, jobs, events,
                   webhooks, preview, health):
        app.include_router(module.router)
    mount_docs(app)  # /docs and /redoc from local Swagger UI / ReDoc bundles (no CDN)

    mount_studio(app)  # Lineup Studio (issue 5) at /studio/, three.js from node_modules

    def limit_for(scope: Scope) -> int:
        if scope.get("method") == "POST" and scope.get("path", "").rstrip("/") == "/v1/meshes":
            return s.max_upload_bytes + MULTIPART_OVERHEAD
        return s.max_json_bytes

    # added first = innermost: any error ends as a problem right outside the routes
    app.add_middleware(ErrorBoundaryMiddleware)
    # added last = outermost: the request id is set before the body cap can answer
    app.add_middleware(BodyLimitMiddleware, limit_for=limit_for)
    app.add_middleware(RequestContextMiddleware)
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app


def _openapi(app: FastAPI) -> dict[str, Any]:
    """The OpenAPI document, with every error documented as problem+json."""
    if app.openapi_schema:
        return app.openapi_schema
    doc = get_openapi(
        title=app.title,
        version=app.version,
        description=app.description,
        routes=app.routes,
        tags=app.openapi_tags,
    )
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    problem_schema = Problem.model_json_schema(ref_template="#/components/schemas/{model}")
    for name, sub in problem_schema.pop("$defs", {}).items():
        schemas[name] = sub
    schemas["Problem"] = problem_schema
    problem_content = {PROBLEM_MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/Problem"}}}
    for path_item in doc.get("paths", {}).values():
        for op in path_item.values():
            if not isinstance(op, dict) or "responses" not in op:
                continue
            resp = op["responses"]
            # FastAPI's default 422 (HTTPValidationError) is not what we send
            if "422" in resp:
                resp["422"] = {
                    "description": "Validation error: the request's content cannot be used.",
                    "content": problem_content,
                }
            for code, r in resp.items():
                if code.startswith(("4", "5")) and "content" in r:
                    # FastAPI adds application/json next to ours when a model is given
                    r["content"] = {PROBLEM_MEDIA_TYPE: problem_content[PROBLEM_MEDIA_TYPE]}
    for name in ("HTTPValidationError", "ValidationError"):
        schemas.pop(name, None)
    app.openapi_schema = doc
    return doc
