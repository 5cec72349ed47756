"""Annotated dependencies of the routes: tenant, settings, stores, the app context.

The app keeps one :class:`AppContext` in ``app.state.ctx`` (built by
:func:`service.main.create_app`); the routes only ever reach it through these
dependencies, so a test can build an app with its own settings, Redis namespace and
artifact store.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from redis import Redis

from jobs.config import Settings
from jobs.store import JobStore
from lineup.store import ArtifactStore
from service.core.problems import ApiProblem
from service.core.security import Authenticator, KeyRing, Principal


@dataclass
class AppContext:
    """Everything a request handler needs, built once per app."""

    settings: Settings
    keyring: KeyRing
    redis: Redis
    jobs: JobStore
    store: ArtifactStore
    #: in-process caches (decoded bases and meshes for /v1/preview)
    preview: Any = None
    state: dict[str, Any] = field(default_factory=dict)
    #: API keys + bearer tokens (default: the keyring alone, no token issuers)
    auth: Authenticator | None = None

    def __post_init__(self) -> None:
        if self.auth is None:
            self.auth = Authenticator(self.keyring)


async def get_ctx(request: Request) -> AppContext:
    return request.app.state.ctx


Ctx = Annotated[AppContext, Depends(get_ctx)]

# documents the scheme in OpenAPI; auto_error=False so we answer 401 as problem+json
_bearer = HTTPBearer(
    auto_error=False,
    scheme_name="ApiKey",
    description="API key or OAuth2 access token (a JWT of a configured issuer): "
    "`Authorization: Bearer <key or token>`; each key belongs to one tenant, a token names "
    "its tenant in a claim and needs the scope `lineup:read` (GET) or `lineup:write`.",
)


async def get_tenant(
    request: Request,
    ctx: Ctx,
    _creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> str:
    """The tenant of the request's API key or token (401 problem when missing or
    refused, 403 when a token lacks the method's scope).

    The small dependencies are ``async``: FastAPI runs a sync one in the thread pool,
    and those hops were most of the cost of a status read.
    """
    assert ctx.auth is not None
    who: Principal = await ctx.auth.authenticate(
        request.headers.get("authorization"), request.method
    )
    request.state.tenant = who.tenant
    request.state.principal = who
    return who.tenant


Tenant = Annotated[str, Depends(get_tenant)]


async def require_json(request: Request) -> None:
    """415 unless the body is declared as JSON (before FastAPI tries to parse it)."""
    ctype = request.headers.get("content-type", "")
    main = ctype.split(";", 1)[0].strip().lower()
    is_json = main == "application/json" or (
        main.startswith("application/") and main.endswith("+json")
    )
    if not is_json:
        raise ApiProblem(
            415,
            "unsupported-media-type",
            f"send the body as application/json (got {ctype or 'no Content-Type'})",
        )


JsonBody = Depends(require_json)
