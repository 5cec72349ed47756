"""Retries of lineup_client: what is retried, how long it waits, and what never is."""

from __future__ import annotations

import asyncio
import email.utils
import random
import socket
import time

import httpx
import pytest

from lineup_client import AsyncLineupClient, LineupAPIError, LineupClient, RetryPolicy
from lineup_client.retry import parse_retry_after

FAST = RetryPolicy(max_retries=3, backoff_base=0.001, backoff_cap=0.01)


def _client(handler, retry: RetryPolicy = FAST) -> LineupClient:
    return LineupClient("http://lineup.test", "k", retry=retry,
                        transport=httpx.MockTransport(handler))


def test_retry_after_parses_seconds_and_http_dates() -> None:
    assert parse_retry_after("7") == 7.0
    now = 1_800_000_000.0
    date = email.utils.formatdate(now + 30, usegmt=True)
    assert parse_retry_after(date, now=now) == pytest.approx(30.0)
    assert parse_retry_after(email.utils.formatdate(now - 5, usegmt=True), now=now) == 0.0
    assert parse_retry_after("soon") is None and parse_retry_after(None) is None


def test_full_jitter_backoff_stays_in_its_envelope() -> None:
    p = RetryPolicy(backoff_base=0.5, backoff_cap=4.0, rng=random.Random(0))
    for attempt in range(8):
        # uniform in [0, min(cap, base * 2**attempt)]
        ceiling = min(4.0, 0.5 * 2**attempt)
        draws = [p.backoff(attempt) for _ in range(200)]
        assert min(draws) >= 0.0 and max(draws) <= ceiling
        assert max(draws) > 0.8 * ceiling  # it does use the envelope


@pytest.mark.parametrize("status", [429, 503])
def test_429_and_503_are_retried_honouring_retry_after(status: int) -> None:
    seen: list[float] = []

    def handler(req: httpx.Request) -> httpx.Response:
        seen.append(time.monotonic())
        if len(seen) < 3:
            return httpx.Response(status, headers={"Retry-After": "1"},
                                  json={"code": "busy", "status": status})
        return httpx.Response(200, json={"id": "j_1", "status": "queued"})

    with _client(handler) as lc:
        assert lc.get_job("j_1")["id"] == "j_1"
    assert len(seen) == 3
    # Retry-After: 1 was honoured both times, not the policy's millisecond backoff
    assert seen[1] - seen[0] >= 0.95 and seen[2] - seen[1] >= 0.95


def test_retries_end_with_the_last_problem() -> None:
    calls = 0

    def handler(req: httpx.Request) -> httpx.Response:
        nonlocal calls
        calls += 1
        return httpx.Response(503, json={"code": "not-ready", "status": 503, "detail": "x"})

    with _client(handler) as lc, pytest.raises(LineupAPIError) as ei:
        lc.get_job("j_1")
    assert calls == 1 + FAST.max_retries and ei.value.status == 503
    assert ei.value.code == "not-ready"


def test_a_long_retry_after_is_not_slept_through() -> None:
    calls = 0

    def handler(req: httpx.Request) -> httpx.Response:
        nonlocal calls
        calls += 1
        return httpx.Response(429, headers={"Retry-After": "3600"}, json={"status": 429})

    with _client(handler) as lc, pytest.raises(LineupAPIError):
        lc.get_job("j_1")
    assert calls == 1


def test_other_errors_are_not_retried() -> None:
    calls = 0

    def handler(req: httpx.Request) -> httpx.Response:
        nonlocal calls
        calls += 1
        return httpx.Response(500, json={"status": 500, "code": "internal"})

    with _client(handler) as lc, pytest.raises(LineupAPIError):
        lc.get_job("j_1")
    assert calls == 1


def test_a_dead_port_is_retried_then_raises_connect_error() -> None:
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    attempts = 0

    class Counting(httpx.HTTPTransport):
        def handle_request(self, request: httpx.Request) -> httpx.Response:
            nonlocal attempts
            attempts += 1
            return super().handle_request(request)

    with LineupClient(f"http://127.0.0.1:{port}", "k", retry=FAST,
                      transport=Counting()) as lc, pytest.raises(httpx.ConnectError):
        lc.get_job("j_1")
    assert attempts == 1 + FAST.max_retries


def test_job_posts_reuse_one_idempotency_key_across_retries() -> None:
    keys: list[str] = []

    def handler(req: httpx.Request) -> httpx.Response:
        keys.append(req.headers["Idempotency-Key"])
        if len(keys) == 1:
            raise httpx.ReadError("connection reset after the request was sent")
        return httpx.Response(202, json={"id": "j_1", "status": "queued"})

    with _client(handler) as lc:
        assert lc.create_lineup("m_style")["id"] == "j_1"
        lc.create_lineup("m_style", idempotency_key="mine")
    assert len(keys) == 3 and keys[0] == keys[1] and keys[2] == "mine"


def test_a_non_idempotent_post_is_not_resent_after_a_send_error() -> None:
    calls = 0

    def handler(req: httpx.Request) -> httpx.Response:
        nonlocal calls
        calls += 1
        raise httpx.ReadError("reset")

    with _client(handler) as lc, pytest.raises(httpx.ReadError):
        lc.create_webhook("https://example.com/hook")
    assert calls == 1  # a second webhook (and secret) could have been created


def test_the_async_client_retries_the_same_way() -> None:
    n = 0

    def handler(req: httpx.Request) -> httpx.Response:
        nonlocal n
        n += 1
        if n == 1:
            raise httpx.ConnectError("refused")
        if n == 2:
            return httpx.Response(503, headers={"Retry-After": "0"}, json={"status": 503})
        return httpx.Response(200, json={"items": [{"id": "m_1"}]})

    async def go() -> list[dict]:
        async with AsyncLineupClient("http://lineup.test", "k", retry=FAST,
                                     transport=httpx.MockTransport(handler)) as lc:
            return await lc.list_meshes()

    assert asyncio.run(go()) == [{"id": "m_1"}] and n == 3
