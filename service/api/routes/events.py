"""``GET /v1/jobs/{id}/events``: a job's progress, stage and end as Server-Sent Events.

Each change of the job record is an entry of the job's Redis stream, written in the
same transaction as the record (:mod:`jobs.events`), so this stream shows exactly the
record's history: a first ``snapshot`` event with the state at connection time (its
``id`` is the stream position it reflects), then one event per change (``status``,
``stage``, ``progress``) as it happens -- ``XREAD BLOCK`` wakes on the write, no
polling -- and the stream closes after the event of a terminal status. A client that
reconnects with ``Last-Event-ID`` gets every change after that id and nothing twice.
A comment line every 15 s keeps proxies from closing an idle connection.
"""

from __future__ import annotations

import json
import re
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, FastAPI, Header, Request
from fastapi.responses import StreamingResponse
from redis.asyncio import Redis as AsyncRedis

from jobs.events import snapshot
from jobs.store import JobRecord
from service.api.common import resolve_job
from service.api.deps import AppContext, Ctx, Tenant
from service.core.problems import problem_responses

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

KEEPALIVE_MS = 15_000
_STREAM_ID = re.compile(r"^\d{1,20}-\d{1,20}$")


def _aredis(app: FastAPI, ctx: AppContext) -> AsyncRedis:
    """One asyncio Redis client per app (blocking XREADs must not hold worker threads)."""
    client = getattr(app.state, "events_redis", None)
    if client is None:
        # the read timeout must outlast XREAD BLOCK: redis-py's default (5 s) cut every
        # stream whose job was silent for 5 s (a fit's frame stage) with a TimeoutError
        client = AsyncRedis.from_url(ctx.settings.redis_url, socket_connect_timeout=5,
                                     socket_timeout=KEEPALIVE_MS / 1000 + 10)
        app.state.events_redis = client
    return client


def _sse(event: str, data: dict[str, Any], event_id: str | None) -> str:
    head = f"id: {event_id}\n" if event_id else ""
    return f"{head}event: {event}\ndata: {json.dumps(data, default=str)}\n\n"


def _s(v: Any) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


async def _follow(
    request: Request, r: AsyncRedis, ctx: AppContext, job_id: str, last_id: str | None
) -> AsyncIterator[str]:
    key, job_key = ctx.jobs.keys.job_events(job_id), ctx.jobs.keys.job(job_id)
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
    while True:
        got = await r.xread({key: last_id}, count=100, block=KEEPALIVE_MS)
        if not got:
            if await request.is_disconnected():
                return
            raw = await r.get(job_key)
            if raw is None:
                return
            rec = JobRecord.model_validate_json(raw)
            if rec.status.terminal:  # a record older than its stream (or the stream expired)
                yield _sse("status", snapshot(rec), last_id)
                return
            yield ": keep-alive\n\n"
            continue
        for entry_id, fields in got[0][1]:
            last_id = _s(entry_id)
            f = {_s(k): _s(v) for k, v in fields.items()}
            data = json.loads(f["data"])
            yield _sse(f["event"], data, last_id)
            if data.get("status") in ("succeeded", "failed", "canceled"):
                return


@router.get(
    "/{job_id}/events",
    summary="Follow a job live: Server-Sent Events of its progress, stage and end",
    response_class=StreamingResponse,
    responses={200: {"description": "text/event-stream: `snapshot`, then `status`, `stage`, "
                     "`progress` events whose data is the job's moving parts (id, status, "
                     "progress, stage, info, estimated_seconds, error); closes after a "
                     "terminal status. `Last-Event-ID` resumes after that event.",
                     "content": {"text/event-stream": {"schema": {"type": "string"}}}},
               **problem_responses(401, 404)},
)
async def job_events(
    job_id: str, request: Request, tenant: Tenant, ctx: Ctx,
    last_event_id: Annotated[str | None, Header(alias="Last-Event-ID")] = None,
) -> StreamingResponse:
    request.state.job_id = job_id
    resolve_job(ctx.jobs, tenant, job_id)
    resume = last_event_id if last_event_id and _STREAM_ID.match(last_event_id) else None
    return StreamingResponse(
        _follow(request, _aredis(request.app, ctx), ctx, job_id, resume),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )
