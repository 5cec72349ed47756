"""ASGI middleware: request-body caps (413 before the body is read) and request logs.

Body caps
---------
Uploads (``POST /v1/meshes``) may be up to ``max_upload_bytes`` (+ a little multipart
overhead); every other body (JSON) up to ``max_json_bytes``. A declared
``Content-Length`` above the cap is refused at once, before a byte of the body is
read; a chunked body is counted while it streams and refused as soon as it passes the
cap, so an oversized request never sits in memory or on disk.

When the cap trips while the app is reading, :class:`BodyTooLarge` (an HTTP 413) is
raised inside ``receive``; FastAPI re-raises HTTP exceptions from body parsing, so it
reaches the problem handlers. Should anything in between turn it into another answer,
this middleware still replaces that answer by the 413 problem.
"""

from __future__ import annotations

import logging
import time
import uuid
from collections.abc import Callable

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from jobs.logging import request_id_var, tenant_var
from service.core.problems import (
    dependency_down_response,
    internal_error_response,
    is_dependency_down,
    problem_response,
)

log = logging.getLogger("lineup.api.access")

#: Room for multipart boundaries and part headers on top of the file itself.
MULTIPART_OVERHEAD = 64 * 1024


class BodyTooLarge(HTTPException):
    """The request body passed its cap."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"the request body is larger than the limit of {limit} bytes")
        self.limit = limit


class BodyLimitMiddleware:
    """Caps request bodies; ``limit_for(scope)`` gives the cap of one request."""

    def __init__(self, app: ASGIApp, limit_for: Callable[[Scope], int]) -> None:
        self.app = app
        self.limit_for = limit_for

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.limit_for(scope)
        declared = _content_length(scope)
        if declared is not None and declared > limit:
            await self._reject(scope, receive, send, limit)
            return

        seen = 0
        tripped = False
        started = False

        async def limited_receive() -> Message:
            nonlocal seen, tripped
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    tripped = True
                    raise BodyTooLarge(limit)
            return message

        async def guarded_send(message: Message) -> None:
            nonlocal started
            if tripped:
                return  # drop whatever the app answers: the 413 below replaces it
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, guarded_send)
        except BodyTooLarge:
            if started:
                raise
            tripped = True
        if tripped and not started:
            await self._reject(scope, receive, send, limit)

    async def _reject(self, scope: Scope, receive: Receive, send: Send, limit: int) -> None:
        response = problem_response(
            413,
            "content-too-large",
            f"the request body is larger than the limit of {limit} bytes for "
            f"{scope.get('method', '')} {scope.get('path', '')}",
            instance=scope.get("path"),
            limit=limit,
            # the rest of the body is not read: tell the client not to reuse the socket
            headers={"Connection": "close"},
        )
        await response(scope, receive, send)


def _content_length(scope: Scope) -> int | None:
    for name, value in scope.get("headers", ()):
        if name == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None
    return None


class RequestContextMiddleware:
    """Gives each request an id (``X-Request-ID``), sets log context, logs one line."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        rid = None
        for name, value in scope.get("headers", ()):
            if name == b"x-request-id":
                rid = value.decode("latin-1")[:64]
        rid = rid or uuid.uuid4().hex[:16]
        token = request_id_var.set(rid)
        ttoken = tenant_var.set(None)
        t0 = time.perf_counter()
        status = 500

        async def send_with_id(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
                message.setdefault("headers", [])
                message["headers"] = [*message["headers"], (b"x-request-id", rid.encode())]
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        finally:
            path = scope.get("path", "")
            if path not in ("/healthz", "/metrics"):
                state = scope.get("state") or {}
                log.info(
                    "%s %s %d",
                    scope.get("method"),
                    path,
                    status,
                    extra={
                        "method": scope.get("method"),
                        "path": path,
                        "status": status,
                        "duration_ms": round((time.perf_counter() - t0) * 1000, 2),
                        **{k: state[k] for k in ("tenant", "job_id") if state.get(k)},
                    },
                )
            tenant_var.reset(ttoken)
            request_id_var.reset(token)


class ErrorBoundaryMiddleware:
    """Answers an exception no handler took with a problem, *inside* the app.

    Starlette's catch-all handler answers 500 and then re-raises; uvicorn then logs a
    plain-text traceback and closes the keep-alive connection, so the client's next
    request on it fails. Here the exception ends with the response: 503 +
    ``Retry-After`` for an unreachable Redis, else the 500 problem, logged as one JSON
    line. (Added first, so it sits innermost, right outside the routes.)
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def watched_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, watched_send)
        except Exception as exc:  # noqa: BLE001 - the boundary: every error ends here
            path = scope.get("path", "")
            if is_dependency_down(exc):
                response = dependency_down_response(exc, path)
            else:
                log.exception("unhandled error on %s %s", scope.get("method"), path)
                response = internal_error_response(path)
            if not started:
                await response(scope, receive, send)
