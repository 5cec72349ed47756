"""Event streams are bounded and fair (issue 20, item 3), against the real app on uvicorn.

* a tenant holding its cap of open streams is refused one more with a whole 429
  problem (``Retry-After``) -- never a 200 whose body breaks later;
* another tenant's stream still answers and gets its events meanwhile;
* more open streams than the asyncio client's pool (100) all work: they share one
  multiplexed Redis reader;
* closing streams (client disconnects) and stopping the server leave no traceback.

The jobs are records written straight into the store (no worker): their changes are
what the streams carry.
"""

from __future__ import annotations

import asyncio
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from redis import Redis

from jobs.config import env_for_subprocess
from jobs.store import JobRecord, JobStore
from lineup_server.embedded import free_port
from service.main import create_app
from tests.queue_fixtures import REDIS_URL, make_settings, redis_reachable
from tests.service.helpers import A, B

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
CAP = 110  # above the asyncio pool's 100 connections the streams once held each


class _Server:
    def __init__(self, settings: Any) -> None:
        import uvicorn

        self.app = create_app(settings)
        self.port = free_port()
        self.server = uvicorn.Server(uvicorn.Config(
            self.app, host="127.0.0.1", port=self.port, log_config=None, lifespan="on",
            timeout_graceful_shutdown=2))
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                pytest.fail("uvicorn did not start")
            time.sleep(0.05)
        self.url = f"http://127.0.0.1:{self.port}"

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(15)


@pytest.fixture(scope="module")
def env(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[_Server, JobStore]]:
    if not redis_reachable():
        pytest.skip(f"no Redis at {REDIS_URL}")
    s = make_settings(tmp_path_factory.mktemp("streams"), api=True, register_builtin=False,
                          api_reaper=False, max_streams_per_tenant=CAP)
    store = JobStore(Redis.from_url(REDIS_URL), s.namespace)
    srv = _Server(s)
    yield srv, store
    srv.stop()
    store.purge_namespace()


def _job(store: JobStore, tenant: str) -> str:
    return store.create(JobRecord(tenant=tenant, kind="mix")).id


async def _open(client: httpx.AsyncClient, job_id: str, headers: dict[str, str]
                ) -> tuple[httpx.Response, Any]:
    """Open a stream and read to its snapshot; (response, its line iterator)."""
    req = client.build_request("GET", f"/v1/jobs/{job_id}/events", headers=headers)
    resp = await client.send(req, stream=True)
    lines = resp.aiter_lines()
    if resp.status_code == 200:
        async for line in lines:
            if line.startswith("event: snapshot"):
                break
    return resp, lines


async def _next_event(lines: Any, timeout: float = 10.0) -> str:
    async def one() -> str:
        async for line in lines:
            if line.startswith("event: "):
                return line[len("event: "):]
        return "<closed>"

    return await asyncio.wait_for(one(), timeout)


def _client(srv: _Server) -> httpx.AsyncClient:
    return httpx.AsyncClient(base_url=srv.url, timeout=30,
                             limits=httpx.Limits(max_connections=400))


def test_a_tenant_at_its_cap_leaves_another_tenant_streams(
    env: tuple[_Server, JobStore], caplog: pytest.LogCaptureFixture
) -> None:
    srv, store = env
    logging.getLogger("lineup").addHandler(caplog.handler)  # "lineup" does not propagate
    caplog.set_level(logging.INFO)
    a_jobs = [_job(store, "tenant-a") for _ in range(CAP)]
    b_job = _job(store, "tenant-b")

    async def run() -> None:
        async with _client(srv) as client:
            opened = await asyncio.gather(*(_open(client, j, A) for j in a_jobs))
            assert [r.status_code for r, _ in opened] == [200] * CAP

            # one more of tenant a: a whole 429 problem, before any header of a stream
            extra = _job(store, "tenant-a")
            r = await client.get(f"/v1/jobs/{extra}/events", headers=A)
            assert r.status_code == 429, r.text
            assert r.headers["content-type"].startswith("application/problem+json")
            assert int(r.headers["retry-after"]) > 0
            assert r.json()["code"] == "too-many-streams"
            assert "text/event-stream" not in r.headers["content-type"]

            # tenant b is not touched by a's streams: it answers and gets its events
            rb, lines_b = await _open(client, b_job, B)
            assert rb.status_code == 200
            store.set_progress(b_job, 0.5, "mix")
            assert await _next_event(lines_b) in ("status", "stage", "progress")

            # and every one of a's 110 streams (more than the old 100-connection pool)
            # gets its own job's event
            for j in a_jobs:
                store.set_progress(j, 0.25, "working")
            got = await asyncio.gather(*(_next_event(lines) for _, lines in opened))
            assert all(g in ("stage", "progress") for g in got), got

            # closing 50 streams (client disconnects): no traceback, slots given back
            for resp, _ in opened[:50]:
                await resp.aclose()
            deadline = time.monotonic() + 10
            slots = srv.app.state.stream_slots
            while slots.open("tenant-a") > CAP - 50 and time.monotonic() < deadline:
                await asyncio.sleep(0.1)
            assert slots.open("tenant-a") == CAP - 50
            # the freed slots can be taken again
            rx, lines_x = await _open(client, extra, A)
            assert rx.status_code == 200
            store.mark_canceled(extra)
            assert await _next_event(lines_x) == "status"
            for resp, _ in opened[50:]:
                await resp.aclose()
            await rb.aclose()

    asyncio.run(run())
    time.sleep(0.5)
    bad = [rec for rec in caplog.records
           if rec.exc_info or "Traceback" in rec.getMessage() or rec.levelno >= logging.ERROR]
    assert not bad, [b.getMessage() for b in bad]


def test_server_shutdown_ends_open_streams_quietly(tmp_path: Path) -> None:
    """SIGTERM to ``uvicorn`` with open streams: they end, the server stops, no traceback
    (uvicorn waits for open connections before the app's shutdown: the streams must end
    on the signal itself)."""
    if not redis_reachable():
        pytest.skip(f"no Redis at {REDIS_URL}")
    s = make_settings(tmp_path / "store", api=True, register_builtin=False, api_reaper=False)
    store = JobStore(Redis.from_url(REDIS_URL), s.namespace)
    port = free_port()
    env = env_for_subprocess(s)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    log_path = tmp_path / "api.log"
    with log_path.open("wb") as log_file:
        proc = subprocess.Popen(
            [sys.executable, "-m", "uvicorn", "--factory", "service.main:create_app",
             "--host", "127.0.0.1", "--port", str(port)],
            env=env, stdout=log_file, stderr=subprocess.STDOUT)
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"{url}/healthz", timeout=1).status_code < 500:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline or proc.poll() is not None:
                pytest.fail("the API did not start: " + log_path.read_text()[-2000:])
            time.sleep(0.2)
        jobs = [_job(store, "tenant-a") for _ in range(10)]

        async def run() -> None:
            async with httpx.AsyncClient(base_url=url, timeout=30) as client:
                opened = await asyncio.gather(*(_open(client, j, A) for j in jobs))
                assert all(r.status_code == 200 for r, _ in opened)
                proc.send_signal(signal.SIGTERM)
                # every stream ends (the signal ends them), none hangs
                ends = await asyncio.gather(*(_next_event(lines, 20) for _, lines in opened),
                                            return_exceptions=True)
                assert all(e == "<closed>" for e in ends), ends

        asyncio.run(run())
        # uvicorn re-raises the signal it handled once it has shut down gracefully
        assert proc.wait(20) in (0, -signal.SIGTERM)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        store.purge_namespace()
    out = log_path.read_text()
    assert "Traceback" not in out and "ERROR" not in out, out[-3000:]
