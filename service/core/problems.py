"""RFC 9457 problem details: every 4xx/5xx of the API is ``application/problem+json``.

A problem is a JSON object with ``type`` (a URI reference naming the kind of
problem), ``title`` (short, fixed per type), ``status``, ``detail`` (what went wrong
*this time*, in a sentence a user can act on) and our extension ``code`` (a stable
machine-readable slug; the library's :attr:`lineup.errors.LineupInputError.code` when
the problem came from one). ``type`` is the relative reference ``/problems/<code>``
(RFC 9457 section 3.1.1 allows relative references).

Where problems come from, and how they are mapped:

* :class:`ApiProblem` raised by our own routes (404 unknown mesh, 409 bases not cached...);
* :class:`lineup.errors.LineupInputError` from the library -> its ``status`` (422, or
  413 for too-large meshes) and ``code``;
* FastAPI's request validation errors -> 422 ``validation-error`` (400 ``invalid-json``
  when the body is not JSON at all), with the list of offending fields in ``errors``;
* Starlette's HTTP errors (404 no such route, 405, 413 body too large) -> same status;
* anything else -> 500 ``internal-error`` without internals (the log has the traceback).
"""

from __future__ import annotations

import logging
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from kombu.exceptions import OperationalError
from pydantic import BaseModel, ConfigDict, Field
from redis.exceptions import RedisError
from starlette.exceptions import HTTPException as StarletteHTTPException

from jobs.problems import problem_type
from lineup.errors import _JSON_MESSAGES, LineupInputError, describe_unreadable_text

PROBLEM_MEDIA_TYPE = "application/problem+json"
log = logging.getLogger("lineup.api")

# code used when a bare HTTP status is raised without one
_STATUS_CODES: dict[int, str] = {
    400: "bad-request",
    401: "unauthorized",
    403: "forbidden",
    404: "not-found",
    405: "method-not-allowed",
    406: "not-acceptable",
    409: "conflict",
    413: "content-too-large",
    415: "unsupported-media-type",
    422: "validation-error",
    429: "too-many-requests",
    500: "internal-error",
    503: "unavailable",
}


class ValidationIssue(BaseModel):
    """One field that failed validation."""

    loc: list[str | int] = Field(description="Where: e.g. ['body', 'weights', 'style_band'].")
    msg: str = Field(description="What is wrong with it.")
    type: str = Field(description="Pydantic's error type, e.g. 'missing', 'extra_forbidden'.")


class Problem(BaseModel):
    """RFC 9457 problem details (``application/problem+json``)."""

    model_config = ConfigDict(
        extra="allow",
        json_schema_extra={
            "examples": [
                {
                    "type": "/problems/topology-mismatch",
                    "title": "Unprocessable Content",
                    "status": 422,
                    "detail": "style mesh 'a1b2' has topology t0123456789abcdef0123 but "
                    "prototype 'sedan' has t89abcdef0123456789ab; spectral mixing needs "
                    "meshes with the same connectivity",
                    "code": "topology-mismatch",
                }
            ]
        },
    )

    type: str = Field(description="URI reference naming the kind of problem: /problems/<code>.")
    title: str = Field(description="Short summary of the problem type (the HTTP reason).")
    status: int = Field(ge=400, le=599, description="The HTTP status code.")
    detail: str = Field(description="Explanation of this occurrence, for a human.")
    code: str = Field(description="Stable machine-readable code, e.g. 'invalid-mesh'.")
    instance: str | None = Field(None, description="The request path that failed.")
    errors: list[ValidationIssue] | None = Field(
        None, description="For validation errors: every offending field."
    )


class ApiProblem(Exception):  # noqa: N818 - it *is* the problem document
    """Raise from a route to answer with a problem document."""

    def __init__(
        self,
        status: int,
        code: str,
        detail: str,
        *,
        headers: dict[str, str] | None = None,
        **extra: Any,
    ) -> None:
        super().__init__(detail)
        self.status = status
        self.code = code
        self.detail = detail
        self.headers = headers
        self.extra = extra


def problem_body(
    status: int, code: str, detail: str, *, instance: str | None = None, **extra: Any
) -> dict[str, Any]:
    """The JSON object of a problem (without the response around it)."""
    try:
        title = HTTPStatus(status).phrase
    except ValueError:
        title = "Error"
    body: dict[str, Any] = {
        "type": problem_type(code),
        "title": title,
        "status": status,
        "detail": detail,
        "code": code,
    }
    if instance:
        body["instance"] = instance
    for k, v in extra.items():
        if k not in body and v is not None:
            body[k] = v
    return body


def problem_response(
    status: int,
    code: str,
    detail: str,
    *,
    instance: str | None = None,
    headers: dict[str, str] | None = None,
    **extra: Any,
) -> JSONResponse:
    """A ``JSONResponse`` with the problem media type."""
    return JSONResponse(
        problem_body(status, code, detail, instance=instance, **extra),
        status_code=status,
        media_type=PROBLEM_MEDIA_TYPE,
        headers=headers,
    )


def from_input_error(exc: LineupInputError) -> dict[str, Any]:
    """Problem fields (status, code, detail, extras) of a library input error."""
    extra = {k: v for k, v in exc.extra.items() if _jsonable(v)}
    return {"status": int(getattr(exc, "status", 422)), "code": exc.code, "detail": exc.detail,
            **extra}


def _jsonable(v: Any) -> bool:
    return isinstance(v, str | int | float | bool | list | dict) or v is None


def _loc_str(loc: tuple[Any, ...] | list[Any]) -> str:
    return ".".join(str(p) for p in loc)


#: what FastAPI says when a body is no JSON it can decode (the cause is Python's error)
_BODY_PARSE_ERROR = "There was an error parsing the body"


def unreadable_body(request: Request, cause: BaseException | None) -> tuple[str, str]:
    """``(code, detail)`` of a body FastAPI could not decode, in the user's terms."""
    ctype = request.headers.get("content-type", "").split(";", 1)[0].strip().lower()
    if ctype.startswith("multipart/") or ctype == "application/x-www-form-urlencoded":
        return "invalid-form", ("the form could not be read: send multipart/form-data with "
                                "the file in the field 'file'")
    reason = describe_unreadable_text(cause, "the request body") if cause is not None \
        else "the request body cannot be read as JSON"
    return "invalid-json", reason


#: A body field whose every validation error has its own problem code (the code a
#: client already branches on: a stylization's settings are ``invalid-overrides``).
FIELD_CODES: dict[str, str] = {"overrides": "invalid-overrides"}


def _validation_code(issues: list[dict[str, Any]]) -> str:
    """``validation-error``, or the field's own code when every issue is inside it."""
    fields = {tuple(i["loc"][:2]) for i in issues}
    if len(fields) == 1:
        where, *name = next(iter(fields))
        if where == "body" and name and name[0] in FIELD_CODES:
            return FIELD_CODES[name[0]]
    return "validation-error"


def _validation_problem(exc: RequestValidationError, path: str) -> JSONResponse:
    raw = exc.errors()
    if any(e.get("type") == "json_invalid" for e in raw):
        e = next(e for e in raw if e.get("type") == "json_invalid")
        reason = str((e.get("ctx") or {}).get("error", ""))
        pos = e.get("loc", ("body", "?"))[-1]
        meaning = _JSON_MESSAGES.get(reason, "it is malformed")
        return problem_response(
            400, "invalid-json",
            f"the request body is not valid JSON: at character {pos}, {meaning}",
            instance=path,
        )
    issues = [
        {
            "loc": [p if isinstance(p, str | int) else str(p) for p in e.get("loc", ())],
            "msg": str(e.get("msg", "")).removeprefix("Value error, "),
            "type": str(e.get("type", "")),
        }
        for e in raw[:50]
    ]
    parts = [f"{_loc_str(i['loc'])}: {i['msg']}" for i in issues[:3]]
    more = f" (and {len(issues) - 3} more)" if len(issues) > 3 else ""
    return problem_response(
        422,
        _validation_code(issues),
        "the request is invalid: " + "; ".join(parts) + more,
        instance=path,
        errors=issues,
    )


#: Seconds a client should wait before retrying while Redis is unreachable.
RETRY_AFTER_SECONDS = 2


def is_dependency_down(exc: BaseException) -> bool:
    """Redis unreachable: its client's errors, and the broker's (kombu) when sending."""
    return isinstance(exc, RedisError | OperationalError)


def dependency_down_response(exc: BaseException, instance: str | None) -> JSONResponse:
    """503 + ``Retry-After`` for an unreachable Redis (records, queue): the request was
    fine and may be repeated as it is."""
    log.warning("redis unreachable: %s", type(exc).__name__, extra={"path": instance})
    return problem_response(
        503, "redis-unavailable",
        "the service's job database (Redis) is unreachable at the moment; nothing was "
        f"changed, retry in {RETRY_AFTER_SECONDS} s",
        instance=instance, headers={"Retry-After": str(RETRY_AFTER_SECONDS)},
    )


def internal_error_response(instance: str | None) -> JSONResponse:
    return problem_response(
        500, "internal-error",
        "an internal error occurred; it has been logged (this is not a problem with "
        "your request)",
        instance=instance,
    )


def install_problem_handlers(app: FastAPI) -> None:
    """Route every error the app can produce through :func:`problem_response`."""

    @app.exception_handler(RedisError)
    @app.exception_handler(OperationalError)
    async def _dependency_down(request: Request, exc: Exception) -> JSONResponse:
        return dependency_down_response(exc, request.url.path)

    @app.exception_handler(ApiProblem)
    async def _api_problem(request: Request, exc: ApiProblem) -> JSONResponse:
        return problem_response(
            exc.status, exc.code, exc.detail, instance=request.url.path, headers=exc.headers,
            **exc.extra,
        )

    @app.exception_handler(LineupInputError)
    async def _input_error(request: Request, exc: LineupInputError) -> JSONResponse:
        fields = from_input_error(exc)
        return problem_response(
            fields.pop("status"), fields.pop("code"), fields.pop("detail"),
            instance=request.url.path, **fields,
        )

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        return _validation_problem(exc, request.url.path)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        status = exc.status_code
        code = _STATUS_CODES.get(status, "http-error")
        detail = exc.detail if isinstance(exc.detail, str) else HTTPStatus(status).phrase
        if status == 400 and detail == _BODY_PARSE_ERROR:  # FastAPI's own words
            code, detail = unreadable_body(request, exc.__cause__)
        elif status == 404 and detail == "Not Found":
            detail = f"there is no resource at {request.url.path}"
        elif status == 405:
            allow = (exc.headers or {}).get("Allow", "")
            detail = f"{request.method} is not allowed on {request.url.path}" + (
                f"; allowed: {allow}" if allow else ""
            )
        return problem_response(
            status, code, detail, instance=request.url.path, headers=dict(exc.headers or {})
        )

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception) -> JSONResponse:
        # normally unreached: ErrorBoundaryMiddleware answers first, without the re-raise
        # after this handler that makes uvicorn close the keep-alive connection
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return internal_error_response(request.url.path)


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses=`` entries documenting problem+json answers."""
    out: dict[int | str, dict[str, Any]] = {}
    for status in statuses:
        out[status] = {
            "description": _DESCRIPTIONS.get(status, HTTPStatus(status).phrase),
            "content": {
                PROBLEM_MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/Problem"}}
            },
        }
    return out


_DESCRIPTIONS = {
    400: "Malformed request (e.g. the body is not JSON).",
    401: "Missing or unknown API key.",
    404: "No such resource for this tenant.",
    409: "The request conflicts with the current state (see the problem's hint).",
    410: ("Gone: the data behind this resource left the artifact store, or its record was "
          "lost with Redis' data (the code says which: e.g. job-lost, mesh-lost)."),
    429: "Too many requests, streams or stored meshes for this tenant (see the code).",
    413: "The request body, file or mesh is larger than the configured limits.",
    415: "Wrong Content-Type for this operation.",
    422: "The request is well-formed but its content cannot be used.",
    503: "A dependency (Redis, the artifact store) is unreachable.",
}
