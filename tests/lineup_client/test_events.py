"""The event-stream parser and wait(): live events, resumption, polling fallback."""

from __future__ import annotations

import asyncio
import json
from collections.abc import Iterator

import httpx
import pytest

from lineup_client import AsyncLineupClient, JobFailedError, LineupClient, RetryPolicy
from lineup_client.sse import EventStreamParser

FAST = RetryPolicy(max_retries=2, backoff_base=0.001, backoff_cap=0.01)


def _parse(text: str) -> list[tuple[str, str, str]]:
    p, out = EventStreamParser(), []
    for line in text.split("\n"):
        ev = p.feed(line)
        if ev is not None:
            out.append((ev.event, ev.data, ev.id))
    return out


def test_parser_follows_the_whatwg_examples() -> None:
    # HTML Living Standard, "Server-sent events", §9.2.6 examples
    assert _parse("data: YHOO\ndata: +2\ndata: 10\n\n") == [("message", "YHOO\n+2\n10", "")]
    assert _parse(": test stream\n\ndata: first event\nid: 1\n\ndata:second event\nid\n\n"
                  "data:  third event\n\n") == [
        ("message", "first event", "1"), ("message", "second event", ""),
        ("message", " third event", "")]
    # "the first block fires events with data set to the empty string ... the middle
    # block fires an event with data set to a single newline"; the last never ends
    assert _parse("data\n\ndata\ndata\n\ndata:") == [("message", "", ""),
                                                     ("message", "\n", "")]
    assert _parse("event: progress\ndata: {}\nretry: 2500\n\n")[0][0] == "progress"


def _sse(events: list[tuple[str, dict]]) -> bytes:
    return "".join(f"id: {i}\nevent: {name}\ndata: {json.dumps(d)}\n\n: keep-alive\n\n"
                   for i, (name, d) in events).encode()


class _Dropping(httpx.SyncByteStream):
    """Sends ``data`` and then fails as a reset connection would."""

    def __init__(self, data: bytes) -> None:
        self.data = data

    def __iter__(self) -> Iterator[bytes]:
        yield self.data
        raise httpx.ReadError("connection reset")


def _job(status: str, progress: float, stage: str = "") -> dict:
    return {"id": "j_1", "status": status, "progress": progress, "stage": stage}


def test_wait_follows_the_stream_and_resumes_with_last_event_id() -> None:
    requests: list[httpx.Request] = []

    def handler(req: httpx.Request) -> httpx.Response:
        requests.append(req)
        if req.url.path.endswith("/events"):
            hdr = {"content-type": "text/event-stream"}
            if "last-event-id" not in req.headers:
                first = _sse([("1-0", ("progress", _job("running", 0.1, "basis"))),
                              ("2-0", ("progress", _job("running", 0.4, "basis")))])
                return httpx.Response(200, headers=hdr, stream=_Dropping(first))
            assert req.headers["last-event-id"] == "2-0"
            return httpx.Response(200, headers=hdr, content=_sse(
                [("3-0", ("progress", _job("running", 0.9, "glb"))),
                 ("4-0", ("status", _job("succeeded", 1.0)))]))
        return httpx.Response(200, json={**_job("succeeded", 1.0), "result": {"members": {}}})

    seen: list[float] = []
    with LineupClient("http://lineup.test", "k", retry=FAST,
                      transport=httpx.MockTransport(handler)) as lc:
        done = lc.wait("j_1", timeout=10, progress=lambda j: seen.append(j["progress"]))
    assert done["status"] == "succeeded" and "result" in done
    assert seen == [0.1, 0.4, 0.9, 1.0, 1.0]  # four events, then the full job once
    assert [r.url.path for r in requests].count("/v1/jobs/j_1") == 1  # no polling


def test_wait_polls_when_there_is_no_stream() -> None:
    polls = 0

    def handler(req: httpx.Request) -> httpx.Response:
        nonlocal polls
        if req.url.path.endswith("/events"):
            return httpx.Response(404, json={"status": 404, "code": "not-found"})
        polls += 1
        status = "running" if polls < 3 else "failed"
        body = _job(status, 0.5)
        if status == "failed":
            body["error"] = {"status": 422, "code": "invalid-band", "kind": "input"}
        return httpx.Response(200, json=body)

    with LineupClient("http://lineup.test", "k", retry=FAST,
                      transport=httpx.MockTransport(handler)) as lc, \
            pytest.raises(JobFailedError) as ei:
        lc.wait("j_1", poll_interval=0.01, timeout=10)
    assert polls == 3 and ei.value.kind == "input" and ei.value.code == "invalid-band"


def test_wait_times_out() -> None:
    def handler(req: httpx.Request) -> httpx.Response:
        if req.url.path.endswith("/events"):
            return httpx.Response(200, headers={"content-type": "text/event-stream"},
                                  content=_sse([("1-0", ("progress", _job("running", 0.1)))]))
        return httpx.Response(200, json=_job("running", 0.1))

    with LineupClient("http://lineup.test", "k", retry=FAST,
                      transport=httpx.MockTransport(handler)) as lc, pytest.raises(TimeoutError):
        lc.wait("j_1", timeout=0.3, poll_interval=0.01)


def test_async_events_and_wait() -> None:
    def handler(req: httpx.Request) -> httpx.Response:
        if req.url.path.endswith("/events"):
            return httpx.Response(200, headers={"content-type": "text/event-stream"},
                                  content=_sse([("1-0", ("progress", _job("running", 0.5))),
                                                ("2-0", ("status", _job("canceled", 0.5)))]))
        return httpx.Response(200, json=_job("canceled", 0.5))

    async def go() -> tuple[list[str], dict]:
        async with AsyncLineupClient("http://lineup.test", "k", retry=FAST,
                                     transport=httpx.MockTransport(handler)) as lc:
            statuses = [snap["status"] async for snap in lc.events("j_1")]
            return statuses, await lc.wait("j_1", timeout=5)

    statuses, done = asyncio.run(go())
    assert statuses == ["running", "canceled"] and done["status"] == "canceled"
