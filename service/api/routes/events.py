"""``GET /v1/jobs/{id}/events``: a job's progress, stage and end as Server-Sent Events.

Each change of the job record is an entry of the job's Redis stream, written in the
same transaction as the record (:mod:`jobs.events`), so this stream shows exactly the
record's history: a first ``snapshot`` event with the state at connection time (its
``id`` is the stream position it reflects), then one event per change (``status``,
``stage``, ``progress``) as it happens -- ``XREAD BLOCK`` wakes on the write, no
polling -- and the stream closes after the event of a terminal status. A client that
reconnects with ``Last-Event-ID`` gets every change after that id and nothing twice.
A comment line every 15 s keeps proxies from closing an idle connection.

All the open streams of a process share one Redis reader (:mod:`service.api.event_hub`),
and each tenant may hold ``max_streams_per_tenant`` of them (the process
``max_streams``): one more is a 429 problem with ``Retry-After`` before any header of
a stream is sent.
"""

from __future__ import annotations

import asyncio
import json
import logging
import re
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, FastAPI, Header, Request
from fastapi.responses import StreamingResponse
from redis.asyncio import Redis as AsyncRedis
from redis.exceptions import RedisError
from starlette.types import Receive, Scope, Send

from jobs.events import snapshot
from jobs.store import JobRecord
from service.api.common import resolve_job
from service.api.deps import AppContext, Ctx, Tenant
from service.api.event_hub import END, EventHub, StreamSlots, Subscription, new_hub_id
from service.core.problems import ApiProblem, problem_responses

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])
log = logging.getLogger("lineup.api.events")

KEEPALIVE_MS = 15_000
#: Retry-After of a refused stream: streams end when their jobs do
STREAM_RETRY_AFTER_S = 5
_STREAM_ID = re.compile(r"^\d{1,20}-\d{1,20}$")
_TERMINAL = ("succeeded", "failed", "canceled")


def hub(app: FastAPI, ctx: AppContext) -> EventHub:
    """The app's one multiplexed reader (made at the first stream, closed at shutdown)."""
    h = getattr(app.state, "event_hub", None)
    if h is None:
        s = ctx.settings
        # the reader's read timeout must outlast XREAD BLOCK: redis-py's default (5 s)
        # cut every stream whose job was silent for 5 s with a TimeoutError
        h = EventHub(s.redis_url, ctx.jobs.keys.events_wake(new_hub_id()),
                     short_connections=s.events_redis_connections,
                     read_timeout=KEEPALIVE_MS / 1000 + 10)
        app.state.event_hub = h
    return h


def _aredis(app: FastAPI, ctx: AppContext) -> AsyncRedis:
    """The short-read client of the streams (a small blocking pool, see the hub)."""
    return hub(app, ctx).short


def slots(app: FastAPI, ctx: AppContext) -> StreamSlots:
    sl = getattr(app.state, "stream_slots", None)
    if sl is None:
        s = ctx.settings
        sl = StreamSlots(s.max_streams_per_tenant, s.max_streams)
        app.state.stream_slots = sl
    return sl


def _sse(event: str, data: dict[str, Any], event_id: str | None) -> str:
    head = f"id: {event_id}\n" if event_id else ""
    return f"{head}event: {event}\ndata: {json.dumps(data, default=str)}\n\n"


def _s(v: Any) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


class _SlotStream(StreamingResponse):
    """A stream that gives its slot back however it ends (even if never iterated)."""

    def __init__(self, *args: Any, release: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self._release = release

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        except OSError:  # the client's socket went away under a write: it is gone
            pass
        finally:
            self._release()


async def _follow(
    request: Request, h: EventHub, ctx: AppContext, job_id: str, last_id: str | None
) -> AsyncIterator[str]:
    try:
        async for chunk in _events(request, h, ctx, job_id, last_id):
            yield chunk
    except (asyncio.CancelledError, GeneratorExit):
        raise  # the client went away or the server stops: nothing to say about it
    except RedisError as exc:  # Redis went away mid-stream: end it, the client reconnects
        log.warning("event stream of job %s ended: Redis failed (%s: %s)", job_id,
                    type(exc).__name__, exc)


async def _events(
    request: Request, h: EventHub, ctx: AppContext, job_id: str, last_id: str | None
) -> AsyncIterator[str]:
    key, job_key = ctx.jobs.keys.job_events(job_id), ctx.jobs.keys.job(job_id)
    r = h.short
    yield "retry: 1000\n\n"
    if last_id is None:
        # the record and the stream's last id in one transaction: the snapshot is exactly
        # the state after that entry, so following from it misses nothing
        pipe = r.pipeline(transaction=True)
        pipe.get(job_key)
        pipe.xrevrange(key, count=1)
        raw, last = await pipe.execute()
        if raw is None:
            return
        rec = JobRecord.model_validate_json(raw)
        last_id = _s(last[0][0]) if last else "0-0"
        snap = snapshot(rec)
        if rec.status.value == "queued":
            snap["queue_position"] = ctx.jobs.queue_position(rec)
        yield _sse("snapshot", snap, last_id)
        if rec.status.terminal:
            return
    sub: Subscription = await h.subscribe(key, last_id)
    try:
        while True:
            try:
                entry_id, fields = await asyncio.wait_for(sub.queue.get(),
                                                          KEEPALIVE_MS / 1000)
            except TimeoutError:
                if await request.is_disconnected():
                    return
                raw = await r.get(job_key)
                if raw is None:
                    return
                rec = JobRecord.model_validate_json(raw)
                if rec.status.terminal:  # a record older than its stream (or it expired)
                    yield _sse("status", snapshot(rec), "{}-{}".format(*sub.last))
                    return
                yield ": keep-alive\n\n"
                continue
            if entry_id == END or fields is None:
                return
            data = json.loads(fields["data"])
            yield _sse(fields["event"], data, entry_id)
            if data.get("status") in _TERMINAL:
                return
    finally:
        h.unsubscribe(sub)


@router.get(
    "/{job_id}/events",
    summary="Follow a job live: Server-Sent Events of its progress, stage and end",
    response_class=StreamingResponse,
    responses={200: {"description": "text/event-stream: `snapshot`, then `status`, `stage`, "
                     "`progress` events whose data is the job's moving parts (id, status, "
                     "progress, stage, info, estimated_seconds, error); closes after a "
                     "terminal status. `Last-Event-ID` resumes after that event.",
                     "content": {"text/event-stream": {"schema": {"type": "string"}}}},
               **problem_responses(401, 404, 429)},
)
async def job_events(
    job_id: str, request: Request, tenant: Tenant, ctx: Ctx,
    last_event_id: Annotated[str | None, Header(alias="Last-Event-ID")] = None,
) -> StreamingResponse:
    request.state.job_id = job_id
    resolve_job(ctx.jobs, tenant, job_id)
    resume = last_event_id if last_event_id and _STREAM_ID.match(last_event_id) else None
    sl = slots(request.app, ctx)
    refused = sl.try_take(tenant)
    if refused is not None:
        cap = sl.per_tenant if refused == "tenant" else sl.total
        who = "this tenant has" if refused == "tenant" else "this server has"
        raise ApiProblem(
            429, "too-many-streams",
            f"{who} {cap} event streams open already (the most it may); close one, or "
            "follow more jobs with GET /v1/jobs?status=running, or try again later",
            headers={"Retry-After": str(STREAM_RETRY_AFTER_S)},
            limit=cap, scope=refused,
        )
    released = False

    def release() -> None:
        nonlocal released
        if not released:
            released = True
            sl.give_back(tenant)

    try:
        return _SlotStream(
            _follow(request, hub(request.app, ctx), ctx, job_id, resume),
            media_type="text/event-stream",
            headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
            release=release,
        )
    except BaseException:
        release()
        raise
