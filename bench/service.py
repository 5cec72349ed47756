"""Service benchmark on loopback: status reads, previews, and a line-up job end to end.

Starts the real stack -- the API under uvicorn (a subprocess, HTTP on 127.0.0.1), one
Celery worker, Redis (the one at ``--redis``, or a private embedded one with
``--embedded``) under a fresh namespace -- then measures, bounded in count and time:

* ``GET /healthz`` (no Redis, no auth): the baseline of the HTTP stack itself;
* ``GET /v1/jobs/{id}`` under ``--concurrency`` clients: throughput, p50/p99;
* ``POST /v1/preview`` for a 6k-vertex built-in car (bases cached by the line-up job):
  client p50/p99 and the server's own time from ``Server-Timing``;
* a line-up job over the built-in family: submit -> succeeded (cold), and the same
  request again (answered from the computation cache);
* ``--webhook-jobs`` small basis jobs, one by one, with a webhook to a loopback
  receiver and an SSE reader on each: job end (``finished_at``) -> the receiver's
  arrival, and each live event's record change (``updated_at``) -> its arrival
  (issue 12's targets: webhook p99 <= 1 s, first progress event <= 200 ms).

Prints a table (with each throughput as a ratio to the healthz baseline of the same
run: timings on a shared 2-core machine are noisy, the ratios less so). Targets of
issue 3: >= 1000 status reads/s, preview p99 < 100 ms. The status reads are driven by a
minimal hand-written HTTP/1.1 client (asyncio sockets), so the CPU goes to the server;
the same load through ``httpx.AsyncClient`` is shown for comparison (there the client
is the bottleneck).

Measured here (2 cores shared with other jobs, load average 5-6): status reads 618 req/s
with one API process and 794-1116 req/s with ``--api-workers 2`` (healthz 1800 / 3400-
4000); preview of a 6082-vertex car: server time p50 1.4-1.7 ms, p99 6-11 ms; client
p99 12-17 ms at 1 client, 40-50 ms at 4.

Measured here (issue 12, 40 jobs): webhook p50 14.5 ms / p99 182 ms; SSE p50 3.5 ms /
p99 47 ms (766 events).

    python bench/service.py [--requests 3000] [--concurrency 16] [--api-workers 1] [--quick]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from datetime import datetime
from pathlib import Path

import httpx
import numpy as np

from lineup_server.embedded import free_port

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

KEY = "bench-key-0123456789"
HEAD = {"Authorization": f"Bearer {KEY}"}


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q)) if xs else float("nan")


async def _load(url: str, n: int, conc: int, seconds: float, method: str = "GET",
                json: dict | None = None, headers: dict | None = None
                ) -> tuple[float, list[float], list[float], int]:
    """``n`` requests by ``conc`` clients (stops after ``seconds``): (req/s, latencies ms,
    server ms from Server-Timing, non-2xx count)."""
    lat: list[float] = []
    srv: list[float] = []
    bad = 0
    left = n
    stop_at = time.perf_counter() + seconds
    limits = httpx.Limits(max_connections=conc, max_keepalive_connections=conc)
    async with httpx.AsyncClient(limits=limits, timeout=30, headers=headers) as client:

        async def worker() -> None:
            nonlocal left, bad
            while left > 0 and time.perf_counter() < stop_at:
                left -= 1
                t0 = time.perf_counter()
                r = await client.request(method, url, json=json)
                lat.append((time.perf_counter() - t0) * 1000)
                if r.status_code >= 300:
                    bad += 1
                m = re.search(r"total;dur=([0-9.]+)", r.headers.get("server-timing", ""))
                if m:
                    srv.append(float(m.group(1)))

        t0 = time.perf_counter()
        await asyncio.gather(*(worker() for _ in range(conc)))
        wall = time.perf_counter() - t0
    return len(lat) / wall, lat, srv, bad


async def _load_raw(port: int, path: str, n: int, conc: int, seconds: float,
                    headers: dict | None = None) -> tuple[float, list[float], int]:
    """GETs over ``conc`` keep-alive sockets with hand-written HTTP/1.1 (a light client, so
    the CPU goes to the server): (req/s, latencies ms, non-2xx count)."""
    head = f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n" + "".join(
        f"{k}: {v}\r\n" for k, v in (headers or {}).items()) + "\r\n"
    req = head.encode()
    lat: list[float] = []
    bad = 0
    left = n
    stop_at = time.perf_counter() + seconds

    async def conn() -> None:
        nonlocal left, bad
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        try:
            while left > 0 and time.perf_counter() < stop_at:
                left -= 1
                t0 = time.perf_counter()
                writer.write(req)
                status_line = await reader.readline()
                length = 0
                while True:
                    line = await reader.readline()
                    if line in (b"\r\n", b""):
                        break
                    if line.lower().startswith(b"content-length:"):
                        length = int(line.split(b":", 1)[1])
                await reader.readexactly(length)
                lat.append((time.perf_counter() - t0) * 1000)
                if not status_line.startswith(b"HTTP/1.1 2"):
                    bad += 1
        finally:
            writer.close()

    t0 = time.perf_counter()
    await asyncio.gather(*(conn() for _ in range(conc)))
    return len(lat) / (time.perf_counter() - t0), lat, bad


def _wait(url: str, proc: subprocess.Popen, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit(f"API exited early ({proc.returncode})")
        try:
            httpx.get(url, timeout=1)
            return
        except httpx.HTTPError:
            time.sleep(0.2)
    raise SystemExit("API did not come up")


def _wait_job(base: str, job_id: str, timeout: float = 300) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        j = httpx.get(f"{base}/v1/jobs/{job_id}", headers=HEAD).json()
        if j["status"] in ("succeeded", "failed", "canceled"):
            return j
        time.sleep(0.05)
    raise SystemExit(f"job {job_id} did not finish")


def _follow_events(base: str, job_id: str, out: list[float]) -> None:
    """Read a job's SSE stream; for each live event of the running job, ms from the
    change (the record's updated_at, written when the worker entered the stage or
    reported) to its arrival here."""
    with httpx.stream("GET", f"{base}/v1/jobs/{job_id}/events", headers=HEAD,
                      timeout=120) as r:
        event = ""
        for line in r.iter_lines():
            if line.startswith("event: "):
                event = line[7:]
            elif line.startswith("data: ") and event in ("stage", "status", "progress"):
                data = json.loads(line[6:])
                if data["status"] == "running":
                    started = datetime.fromisoformat(data["updated_at"]).timestamp()
                    out.append(1000 * (time.time() - started))


def _notifications(base: str, mesh_id: str, n: int
                   ) -> tuple[list[float], list[float], list[float]]:
    """Webhook delivery latency after each job's end, and SSE latency after each stage
    start, over ``n`` small basis jobs (distinct k: no cache hits) run one by one."""
    from tests.jobs.receiver import Receiver  # the tests' loopback receiver (repo root)

    receiver = Receiver()
    try:
        r = httpx.post(f"{base}/v1/webhooks", headers=HEAD,
                       json={"url": receiver.url + "/bench"})
        assert r.status_code == 201, r.text
        event_ms: list[float] = []
        ratios: list[float] = []  # actual run time / the 202 answer's estimated_seconds
        ends: dict[str, float] = {}
        for i in range(n):
            job = httpx.post(f"{base}/v1/meshes/{mesh_id}/basis", headers=HEAD,
                             json={"k": 30 + i}).json()
            reader = threading.Thread(target=_follow_events, args=(base, job["id"], event_ms))
            reader.start()
            done = _wait_job(base, job["id"])
            reader.join(60)
            ends[job["id"]] = datetime.fromisoformat(done["finished_at"]).timestamp()
            if job.get("estimated_seconds"):
                ran = ends[job["id"]] - datetime.fromisoformat(done["started_at"]).timestamp()
                ratios.append(ran / job["estimated_seconds"])
        got = receiver.wait_for("/bench", n, timeout=60)
        hook_ms = []
        for g in got:
            jid = json.loads(g.body)["data"]["id"]
            hook_ms.append(1000 * (g.at - ends[jid]))
        return hook_ms, event_ms, ratios
    finally:
        receiver.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--redis", default="redis://127.0.0.1:6379/0")
    ap.add_argument("--embedded", action="store_true", help="private redis-server instead")
    ap.add_argument("--requests", type=int, default=3000, help="status reads (max)")
    ap.add_argument("--previews", type=int, default=300, help="previews (max)")
    ap.add_argument("--concurrency", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=10.0, help="time cap per phase")
    ap.add_argument("--api-workers", type=int, default=1, help="uvicorn worker processes")
    ap.add_argument("--plain", action="store_true",
                    help="uvicorn with the pure-Python stack (asyncio loop, h11) for comparison")
    ap.add_argument("--content-modes", type=int, default=20,
                    help="content band [0, K), style band [K, top)")
    ap.add_argument("--webhook-jobs", type=int, default=40,
                    help="jobs whose webhook delivery and live events are timed")
    ap.add_argument("--quick", action="store_true", help="small counts: a smoke run")
    args = ap.parse_args(argv)
    if args.quick:
        args.requests, args.previews, args.seconds = 500, 50, 3.0
        args.webhook_jobs = min(args.webhook_jobs, 12)

    from jobs.config import Settings, env_for_subprocess
    from jobs.store import JobStore
    from lineup.cars import style_cars
    from lineup.meshio import export_mesh
    from lineup_server.embedded import EmbeddedRedis, start_worker, stop_worker, wait_for_workers

    tmp = Path(tempfile.mkdtemp(prefix="lineup-bench-"))
    embedded = EmbeddedRedis(tmp / "redis") if args.embedded else None
    redis_url = embedded.start() if embedded else args.redis
    s = Settings(_env_file=None, redis_url=redis_url, cache_dir=tmp / "store",  # type: ignore[call-arg]
                 namespace=f"lineup-bench-{uuid.uuid4().hex[:8]}", api_keys=f"{KEY}=bench",
                 register_builtin=True, log_level="WARNING", prototype_basis_k=args.content_modes,
                 webhook_allowed_networks="127.0.0.0/8")
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    env = env_for_subprocess(s)
    api = subprocess.Popen(  # noqa: S603
        [sys.executable, "-m", "uvicorn", "--factory", "service.main:create_app", "--host",
         "127.0.0.1", "--port", str(port), "--workers", str(args.api_workers),
         "--log-level", "warning", "--no-access-log",
         *(["--loop", "asyncio", "--http", "h11"] if args.plain else [])],
        env=env, cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    worker = start_worker(s, log_path=tmp / "worker.log", concurrency=1)
    rows: list[tuple[str, str, str, str, str]] = []
    try:
        wait_for_workers(s, [worker])
        _wait(f"{base}/healthz", api)
        # ------------------------------------------------ line-up job end to end
        car = next(iter(style_cars().values()))
        up = httpx.post(f"{base}/v1/meshes", headers=HEAD,
                        files={"file": ("style.obj", export_mesh(car, "obj"))}).json()
        k = args.content_modes
        body = {"style": up["id"], "weights": {"content_band": [0, k], "style_band": [k, None]}}
        t0 = time.perf_counter()
        job = httpx.post(f"{base}/v1/lineups", json=body, headers=HEAD).json()
        done = _wait_job(base, job["id"])
        cold = time.perf_counter() - t0
        assert done["status"] == "succeeded", done
        t0 = time.perf_counter()
        again = httpx.post(f"{base}/v1/lineups", json=body, headers=HEAD).json()
        warm = time.perf_counter() - t0
        assert again["cache_hit"], again
        # ------------------------------------------------ baseline and status reads
        n, c, sec = args.requests, args.concurrency, args.seconds
        rps0, lat0, _ = asyncio.run(_load_raw(port, "/healthz", n, c, sec))
        rps1, lat1, bad1 = asyncio.run(_load_raw(port, f"/v1/jobs/{job['id']}", n, c, sec,
                                                 headers=HEAD))
        rps2, lat2, _, _ = asyncio.run(_load(f"{base}/v1/jobs/{job['id']}", n, c, sec,
                                             headers=HEAD))
        rows.append(("GET /healthz (baseline)", f"{rps0:.0f}", f"{_pct(lat0, 50):.1f}",
                     f"{_pct(lat0, 99):.1f}", "1.00"))
        rows.append((f"GET /v1/jobs/{{id}} (c={c})", f"{rps1:.0f}", f"{_pct(lat1, 50):.1f}",
                     f"{_pct(lat1, 99):.1f}", f"{rps1 / rps0:.2f}"))
        rows.append((f"GET /v1/jobs/{{id}} (c={c}, httpx client)", f"{rps2:.0f}",
                     f"{_pct(lat2, 50):.1f}", f"{_pct(lat2, 99):.1f}", f"{rps2 / rps0:.2f}"))
        # ------------------------------------------------ preview of a 6k-vertex car
        sets = httpx.get(f"{base}/v1/prototype-sets/builtin", headers=HEAD).json()
        sedan = next(m["mesh_id"] for m in sets["members"] if m["name"] == "sedan")
        pbody = {"content": sedan, "style": up["id"], "weights": body["weights"],
                 "displacement": True}
        first = httpx.post(f"{base}/v1/preview", json=pbody, headers=HEAD)
        assert first.status_code == 200, first.text
        # each API process decodes the bases once (its own LRU): warm them all up
        asyncio.run(_load(f"{base}/v1/preview", 4 * args.api_workers, 2 * args.api_workers,
                          sec, "POST", pbody, HEAD))
        n_v = first.json()["n_vertices"]
        for conc in (1, 4):
            rps, lat, srv, bad = asyncio.run(_load(f"{base}/v1/preview", args.previews, conc,
                                                   sec, "POST", pbody, HEAD))
            rows.append((f"POST /v1/preview n={n_v} (c={conc})", f"{rps:.0f}",
                         f"{_pct(lat, 50):.1f}", f"{_pct(lat, 99):.1f}", f"{rps / rps0:.2f}"))
            rows.append((f"  server time (Server-Timing, c={conc})", "",
                         f"{statistics.median(srv):.1f}", f"{_pct(srv, 99):.1f}", ""))
        # ------------------------------------------------ webhooks and live events
        hook_ms, event_ms, ratios = _notifications(base, up["id"], args.webhook_jobs)
        rows.append((f"webhook: job end -> receiver (n={len(hook_ms)})", "",
                     f"{_pct(hook_ms, 50):.1f}", f"{_pct(hook_ms, 99):.1f}", ""))
        rows.append((f"SSE: job change -> client (n={len(event_ms)})", "",
                     f"{_pct(event_ms, 50):.1f}", f"{_pct(event_ms, 99):.1f}", ""))
        print()
        print(f"| {'operation':<44} | {'req/s':>7} | {'p50 ms':>7} | {'p99 ms':>7} | "
              f"{'x baseline':>10} |")
        print(f"|{'-' * 46}|{'-' * 9}|{'-' * 9}|{'-' * 9}|{'-' * 12}|")
        for r in rows:
            print(f"| {r[0]:<44} | {r[1]:>7} | {r[2]:>7} | {r[3]:>7} | {r[4]:>10} |")
        print()
        print(f"line-up job (5 cars, {n_v} vertices, bands [0,{k})+[{k},top)): "
              f"{cold:.2f} s submit -> succeeded (no cached result; prototype bases from the "
              f"set's start-up job); "
              f"identical request again: {warm * 1000:.1f} ms (cache hit)")
        print(f"non-2xx status reads: {bad1}; cpu count: {os.cpu_count()}")
        if ratios:
            print(f"basis jobs (k = 30..{29 + len(ratios)}, n = {n_v}): actual / estimated "
                  f"run time median {statistics.median(ratios):.2f} "
                  f"(min {min(ratios):.2f}, max {max(ratios):.2f})")
    finally:
        api.terminate()
        api.wait(10)
        stop_worker(worker)
        JobStore(__import__("redis").Redis.from_url(redis_url), s.namespace).purge_namespace()
        if embedded:
            embedded.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
