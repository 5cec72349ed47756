"""Reliability under faults, with the production defaults (issue 9's table).

    python bench/reliability.py            # 50 jobs, 5 worker SIGKILLs, 1 Redis kill -9
    python bench/reliability.py --quick    # 12 jobs, 2 SIGKILLs, 1 Redis kill -9 (~1 min)
    python bench/reliability.py --json out.json
    python bench/reliability.py --webhooks-only [--webhooks-before ../main]

What runs: a private ``redis-server`` on a free port with the production persistence
(``--appendonly yes --appendfsync everysec``, as docker-compose.yml), ``--workers``
real ``celery worker`` processes (prefork, concurrency 1) and the API (``uvicorn``)
on the same Redis -- all with :class:`jobs.config.Settings` defaults (lease, reaper,
visibility timeout, time limits, max_attempts); only the namespace, the store
directory and ``enable_test_tasks`` are set. The jobs are the test-only ``sleep``
kind (``--job-seconds`` each, reporting progress), so that the harness knows when a
job is mid-run and the machine's two cores are not the bottleneck.

Faults, while the jobs run:

* ``--kills`` times: SIGKILL of a whole worker (main process and pool child, its
  process group) while it runs a job; a replacement worker is started at once (as a
  supervisor / ``restart: unless-stopped`` would);
* once: ``kill -9`` of Redis while jobs run, restarted 1 s later on the same port and
  data directory (AOF replayed);
* all the time: an HTTP client polls ``GET /v1/jobs/{id}`` and ``GET /v1/jobs`` on one
  keep-alive connection and counts every status and every dropped connection.

Measured: succeeded / failed / stuck (not finished ``--deadline`` s after the last
fault), redelivery time of each killed job (kill -> the job running again, attempt
+1), duplicate completions (a job whose handler completed more than once: counted by
the sleep handler in ``{ns}:test:completions``) and result files per job, HTTP 5xx
other than 503, dropped connections, and the API's peak RSS.

Then the webhook cases (:mod:`bench.reliability_webhooks`): another tenant's delivery
latency and a retry's lateness while one tenant's 17 receivers hang, beside the same
without them (the baseline), in the same run. And the fairness case
(:mod:`bench.reliability_fairness`, ``--fairness-only``): tenant b's first job while
tenant a's ``--flood`` jobs wait, under FIFO (the baseline) and fair scheduling, in
the same run.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import httpx  # noqa: E402
import psutil  # noqa: E402
from redis import Redis  # noqa: E402

from jobs.config import Settings, env_for_subprocess  # noqa: E402
from jobs.dispatch import submit  # noqa: E402
from jobs.store import TERMINAL, JobRecord, JobStatus, JobStore  # noqa: E402
from lineup_server.embedded import (  # noqa: E402
    EmbeddedRedis,
    free_port,
    start_worker,
    stop_worker,
    wait_for_workers,
)

sys.path.insert(0, str(ROOT / "bench"))
from reliability_fairness import print_fairness_table, run_fairness  # noqa: E402
from reliability_webhooks import print_webhook_table, run_webhooks  # noqa: E402

API_KEY = "bench-reliability-key-0123"
TENANT = "bench"


@dataclass
class Stack:
    """Redis + workers + API of one run, all on production defaults."""

    tmp: Path
    settings: Settings
    redis: EmbeddedRedis
    workers: list[subprocess.Popen[bytes]] = field(default_factory=list)
    api: subprocess.Popen[bytes] | None = None
    api_url: str = ""

    @property
    def jobs(self) -> JobStore:
        r = Redis.from_url(self.settings.redis_url, socket_connect_timeout=2, socket_timeout=5)
        return JobStore(r, self.settings.namespace, self.settings.result_ttl_seconds)

    def add_worker(self, wait: bool = True) -> subprocess.Popen[bytes]:
        log = self.tmp / f"worker-{len(self.workers)}.log"
        p = start_worker(self.settings, log_path=log, concurrency=1)
        self.workers.append(p)
        if wait:
            wait_for_workers(self.settings, [p], timeout=120)
        return p

    def start_api(self) -> None:
        port = free_port()
        env = env_for_subprocess(self.settings)
        env["LINEUP_API_KEYS"] = f"{API_KEY}={TENANT}"
        self.api = subprocess.Popen(  # noqa: S603
            [sys.executable, "-m", "uvicorn", "service.main:create_app", "--factory",
             "--host", "127.0.0.1", "--port", str(port), "--log-level", "warning"],
            env=env, cwd=ROOT, stdout=open(self.tmp / "api.log", "ab"),  # noqa: SIM115
            stderr=subprocess.STDOUT, start_new_session=True,
        )
        self.api_url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(self.api_url + "/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.2)
        raise RuntimeError("the API did not start")

    def kill_redis(self) -> None:
        self.redis.kill()

    def stop(self) -> None:
        for w in self.workers:
            stop_worker(w, timeout=5)
        if self.api is not None:
            with contextlib.suppress(ProcessLookupError, subprocess.TimeoutExpired):
                os.killpg(self.api.pid, signal.SIGTERM)
                self.api.wait(10)
        self.redis.stop()


def start_stack(tmp: Path, n_workers: int) -> Stack:
    redis = EmbeddedRedis(tmp / "redis-data", port=free_port())
    redis.start()
    # production defaults: only where things live and the test-only job kind
    settings = Settings(
        redis_url=redis.url, namespace=f"rel-{uuid.uuid4().hex[:8]}", cache_dir=tmp / "store",
        enable_test_tasks=True, register_builtin=False, json_logs=True,
    )
    stack = Stack(tmp, settings, redis)
    for _ in range(n_workers):
        stack.add_worker(wait=False)
    wait_for_workers(settings, stack.workers, timeout=180)
    stack.start_api()
    return stack


class HttpProbe(threading.Thread):
    """Polls the API on one keep-alive connection; counts statuses and dropped
    connections (a transport error on an established keep-alive connection)."""

    def __init__(self, url: str, job_ids: list[str]) -> None:
        super().__init__(daemon=True)
        self.url, self.job_ids = url, job_ids
        self.statuses: dict[int, int] = {}
        self.dropped = 0
        self.requests = 0
        self.bad: list[str] = []
        self._halt = threading.Event()

    def run(self) -> None:
        headers = {"Authorization": f"Bearer {API_KEY}"}
        client = httpx.Client(base_url=self.url, headers=headers, timeout=10)
        i = 0
        while not self._halt.is_set():
            path = f"/v1/jobs/{self.job_ids[i % len(self.job_ids)]}" if i % 3 else "/v1/jobs"
            i += 1
            try:
                r = client.get(path)
                self.statuses[r.status_code] = self.statuses.get(r.status_code, 0) + 1
                if r.status_code >= 500 and r.status_code != 503:
                    self.bad.append(f"{r.status_code} {path}: {r.text[:200]}")
                elif r.status_code == 503 and "retry-after" not in r.headers:
                    self.bad.append(f"503 without Retry-After on {path}")
            except httpx.TransportError as exc:
                self.dropped += 1
                self.bad.append(f"{type(exc).__name__} on {path}")
            self.requests += 1
            time.sleep(0.02)
        client.close()

    def stop(self) -> None:
        self._halt.set()
        self.join(10)


class RssSampler(threading.Thread):
    def __init__(self, pid: int) -> None:
        super().__init__(daemon=True)
        self.proc = psutil.Process(pid)
        self.base = self.proc.memory_info().rss
        self.peak = self.base
        self._halt = threading.Event()

    def run(self) -> None:
        while not self._halt.wait(0.01):
            try:
                self.peak = max(self.peak, self.proc.memory_info().rss)
            except psutil.Error:
                return

    def stop(self) -> int:
        self._halt.set()
        self.join(5)
        return self.peak - self.base


def _running_attempt(jobs: JobStore, job_id: str) -> tuple[str, int]:
    rec = jobs.get(job_id)
    return (rec.status.value, rec.attempts) if rec else ("missing", 0)


def _pick_victim(stack: Stack, jobs: JobStore, ids: list[str]
                 ) -> tuple[subprocess.Popen[bytes], str, int] | None:
    """A live worker running a job mid-way (stage ``sleeping``), and that job."""
    by_pgid = {w.pid: w for w in stack.workers if w.poll() is None}
    for job_id in ids:
        rec = jobs.get(job_id)
        if rec is None or rec.status is not JobStatus.running or rec.stage != "sleeping":
            continue
        pid = int(rec.info.get("pid", 0))
        try:
            pgid = os.getpgid(pid)
        except (ProcessLookupError, OSError):
            continue
        if pgid in by_pgid and rec.progress > 0.1:
            return by_pgid[pgid], job_id, rec.attempts
    return None


def wait_redelivered(jobs: JobStore, job_id: str, attempt: int, t_kill: float,
                     timeout: float = 120) -> float | None:
    """Seconds from the kill until the job runs again (attempt + 1) or ends."""
    while time.monotonic() - t_kill < timeout:
        try:
            rec = jobs.get(job_id)
        except Exception:  # noqa: BLE001 - Redis restarting
            time.sleep(0.05)
            continue
        if rec is not None and rec.attempts > attempt and (
                rec.status is JobStatus.running or rec.status.terminal):
            return time.monotonic() - t_kill
        if rec is not None and rec.status.terminal and rec.attempts == attempt:
            return -1.0  # it had finished just before the kill: not a killed job
        time.sleep(0.05)
    return None


def run(n_jobs: int, kills: int, redis_kills: int, n_workers: int, job_seconds: float,
        deadline: float) -> dict[str, Any]:
    tmp = Path(tempfile.mkdtemp(prefix="lineup-reliability-"))
    t_start = time.monotonic()
    stack = start_stack(tmp, n_workers)
    jobs = stack.jobs
    ids: list[str] = []
    out: dict[str, Any] = {"jobs": n_jobs, "workers": n_workers, "job_seconds": job_seconds}
    try:
        for i in range(n_jobs):
            rec = JobRecord(tenant=TENANT, kind="sleep",
                            params={"seconds": job_seconds, "tag": f"bench-{i}"})
            ids.append(submit(jobs, rec, stack.settings).id)
        probe = HttpProbe(stack.api_url, ids)
        probe.start()
        api_rss = RssSampler(stack.api.pid)  # type: ignore[union-attr]
        api_rss.start()
        measured: list[float | None] = []
        watchers: list[threading.Thread] = []
        redis_done = 0

        def measure(job_id: str, attempt: int, t_kill: float) -> None:
            took = wait_redelivered(jobs, job_id, attempt, t_kill)
            measured.append(took)
            print(f"  SIGKILL of a worker running {job_id} (attempt {attempt}): "
                  f"{'not redelivered' if took is None else f'{took:.1f} s'}", flush=True)

        kill_times: list[float] = []
        # spread the faults over the expected run time
        expected = n_jobs * job_seconds / n_workers
        plan = ["worker"] * kills
        for j in range(redis_kills):
            plan.insert((j + 1) * len(plan) // (redis_kills + 1), "redis")
        gap = max(2.0, 0.7 * expected / max(1, len(plan) + 1))
        for what in plan:
            time.sleep(gap)
            if what == "redis":
                stack.kill_redis()
                time.sleep(1.0)
                stack.redis.start()
                redis_done += 1
                print("  kill -9 of Redis, restarted after 1 s", flush=True)
                continue
            victim = None
            t0 = time.monotonic()
            while victim is None and time.monotonic() - t0 < 60:
                victim = _pick_victim(stack, jobs, ids)
                time.sleep(0.05)
            if victim is None:
                continue
            proc, job_id, attempt = victim
            os.killpg(proc.pid, signal.SIGKILL)
            t_kill = time.monotonic()
            proc.wait(10)
            stack.add_worker(wait=False)  # the supervisor's restart
            kill_times.append(t_kill)
            # measured beside the run: the next fault does not wait for this one
            th = threading.Thread(target=measure, args=(job_id, attempt, t_kill), daemon=True)
            th.start()
            watchers.append(th)
        for th in watchers:
            th.join(150)
        redeliveries = [t for t in measured if t is not None and t >= 0]
        undelivered = sum(1 for t in measured if t is None)
        # everything ends, or is stuck
        t_end = time.monotonic() + deadline
        while time.monotonic() < t_end:
            try:
                if all((r := jobs.get(i)) is not None and r.status in TERMINAL for i in ids):
                    break
            except Exception:  # noqa: BLE001
                pass
            time.sleep(0.5)
        probe.stop()
        out["api_rss_growth_mb"] = api_rss.stop() / 2**20
        recs = [jobs.get(i) for i in ids]
        status = [r.status.value if r else "missing" for r in recs]
        completions = [jobs.r.lrange(jobs.system_key("test:completions"), 0, -1)]
        done_ids = [c.decode() for c in completions[0]]
        dup = sum(1 for i in set(done_ids) if done_ids.count(i) > 1)
        store_root = Path(stack.settings.store_location)
        files = {i: len(list((store_root / "results" / i).rglob("*.json")))
                 for i in ids if (store_root / "results" / i).exists()}
        out.update({
            "worker_kills": len(kill_times), "redis_kills": redis_done,
            "succeeded": status.count("succeeded"), "failed": status.count("failed"),
            "stuck": sum(s not in ("succeeded", "failed", "canceled") for s in status),
            "missing": status.count("missing"),
            # what a stuck job was doing when the deadline passed (for the diagnosis)
            "stuck_jobs": [{"id": r.id, "status": r.status.value, "attempts": r.attempts,
                            "stage": r.stage, "worker": r.worker,
                            "updated_at": str(r.updated_at)}
                           for r in recs if r and r.status not in TERMINAL],
            "redelivery_s": sorted(round(x, 2) for x in redeliveries),
            "not_redelivered": undelivered,
            "duplicate_completions": dup,
            "jobs_with_more_than_one_result_file": sum(1 for n in files.values() if n > 1),
            "http_requests": probe.requests, "http_statuses": probe.statuses,
            "http_5xx_not_503": sum(n for s, n in probe.statuses.items()
                                    if s >= 500 and s != 503),
            "http_dropped_connections": probe.dropped, "http_problems": probe.bad[:10],
            "errors": sorted({str((r.error or {}).get("code")) for r in recs
                              if r and r.status is JobStatus.failed}),
            "wall_s": round(time.monotonic() - t_start, 1),
        })
        out["uploads"] = hostile_uploads(stack)
        return out
    finally:
        stack.stop()


def _glb(doc: dict[str, Any], binary: bytes) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    binary += b"\0" * (-len(binary) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    body += struct.pack("<II", len(binary), 0x004E4942) + binary
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body


def _instancing_bomb(n_nodes: int = 2000) -> bytes:
    """One built-in car mesh, ``n_nodes`` nodes instancing it (issue 9: 325 KB)."""
    from lineup.cars import car

    m = car("gt")
    pos, ind = m.vertices.astype("<f4").tobytes(), m.faces.astype("<u4").tobytes()
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": len(pos) + len(ind)}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(pos)},
                        {"buffer": 0, "byteOffset": len(pos), "byteLength": len(ind)}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": m.n_vertices,
                       "type": "VEC3"},
                      {"bufferView": 1, "componentType": 5125, "count": 3 * m.n_faces,
                       "type": "SCALAR"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "nodes": [{"mesh": 0, "translation": [3.0 * i, 0, 0]} for i in range(n_nodes)],
        "scenes": [{"nodes": list(range(n_nodes))}],
    }
    return _glb(doc, pos + ind)


def _big_obj(target_bytes: int) -> bytes:
    """A grid OBJ under the vertex cap, padded with normals, texture coordinates and
    comments up to ``target_bytes`` (what an exporter writes)."""
    import numpy as np

    side = 300  # 90 000 vertices, 178 802 triangles
    ij = np.stack(np.meshgrid(np.arange(side), np.arange(side), indexing="ij"), -1)
    V = np.c_[ij.reshape(-1, 2) + 0.123456789012345, np.zeros(side * side)]
    k = (np.arange(side - 1)[:, None] * side + np.arange(side - 1)[None, :]).ravel() + 1
    tri = np.r_[np.c_[k, k + side, k + side + 1], np.c_[k, k + side + 1, k + 1]]
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}\nvn 0.57735026918962573 0.57735026918962573 "
             f"0.57735026918962573\nvt 0.12345678901234567 0.98765432109876543\n"
             for x, y, z in V]
    lines += [f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}\n" for a, b, c in tri]
    data = "".join(lines).encode()
    pad = max(0, target_bytes - len(data))
    return data + (b"# padding " + b"x" * 88 + b"\n") * (pad // 99)


def hostile_uploads(stack: Stack) -> list[dict[str, Any]]:
    """Issue 9's hostile uploads against the running API: status, and the API's peak
    RSS growth against the bound 4 x size + 200 MB."""
    deep = b'{"asset": {"version": "2.0"}, "extras": ' + b"[" * 100_000 + b"]" * 100_000 + b"}"
    no_views = json.dumps({"asset": {"version": "2.0"}, "accessors": [
        {"componentType": 5126, "count": 3, "type": "VEC3"}], "meshes": [
        {"primitives": [{"attributes": {"POSITION": 0}}]}], "nodes": [{"mesh": 0}],
        "scenes": [{"nodes": [0]}]}).encode()
    cases = [("2000-node instancing GLB", "bomb.glb", _instancing_bomb()),
             # issue 20: under the vertex cap (1.82 M), parsed in the capped child by its
             # estimated memory; a stylization of it is refused (413 job-too-large)
             ("300-node instancing GLB", "instanced.glb", _instancing_bomb(300)),
             ("deeply nested .gltf JSON", "deep.gltf", deep),
             ("accessors without buffer views", "noview.gltf", no_views),
             ("OBJ 49 MB (under the caps)", "big.obj", _big_obj(49 * 2**20))]
    out = []
    headers = {"Authorization": f"Bearer {API_KEY}"}
    with httpx.Client(base_url=stack.api_url, headers=headers, timeout=300) as client:
        for name, filename, data in cases:
            rss = RssSampler(stack.api.pid)  # type: ignore[union-attr]
            rss.start()
            try:
                r = client.post("/v1/meshes", files={"file": (filename, data)})
                status, code = r.status_code, r.json().get("code", "")
                if status in (200, 201) and r.json().get("n_vertices", 0) > 10**6:
                    job = client.post("/v1/stylizations", json={
                        "content": r.json()["id"], "style": "cube"})
                    code = f"{code} stylization {job.status_code} {job.json().get('code', '')}"
            except httpx.TransportError as exc:
                status, code = 0, type(exc).__name__
            growth = rss.stop()
            bound = 4 * len(data) + 200 * 2**20
            out.append({"case": name, "bytes": len(data), "status": status, "code": code,
                        "rss_growth_mb": round(growth / 2**20, 1),
                        "bound_mb": round(bound / 2**20, 1), "within": growth <= bound})
            print(f"  upload {name}: {status} {code}, API RSS +{growth / 2**20:.0f} MB "
                  f"(bound {bound / 2**20:.0f} MB)", flush=True)
    return out


def pct(xs: list[float], q: float) -> float:
    if not xs:
        return float("nan")
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def print_table(r: dict[str, Any]) -> None:
    red = r["redelivery_s"]
    rows = [
        ("jobs", r["jobs"], "50"),
        ("worker SIGKILLs / Redis kill -9", f"{r['worker_kills']} / {r['redis_kills']}",
         "5 / 1"),
        ("succeeded", f"{r['succeeded']}/{r['jobs']}", "50/50"),
        ("failed", r["failed"], "0"),
        ("stuck (not finished)", r["stuck"], "0"),
        ("redelivery p50 / p99 (s)",
         f"{pct(red, 0.5):.1f} / {pct(red, 0.99):.1f}" if red else "-", "p99 <= 10"),
        ("killed jobs never redelivered", r["not_redelivered"], "0"),
        ("duplicate completions", r["duplicate_completions"], "0"),
        ("HTTP requests / 5xx other than 503", f"{r['http_requests']} / "
         f"{r['http_5xx_not_503']}", "- / 0"),
        ("dropped keep-alive connections", r["http_dropped_connections"], "0"),
        ("API peak RSS growth (MB)", f"{r['api_rss_growth_mb']:.0f}", ""),
        ("wall time (s)", r["wall_s"], ""),
    ]
    w = max(len(a) for a, _, _ in rows)
    print(f"{'measure':<{w}}  {'measured':>14}  target")
    for a, b, c in rows:
        print(f"{a:<{w}}  {b!s:>14}  {c}")
    for u in r.get("uploads", []):
        print(f"upload {u['case']:<34} {u['bytes'] / 2**20:6.1f} MB -> {u['status']} "
              f"{u['code']:<22} API RSS +{u['rss_growth_mb']:.0f} MB (bound "
              f"{u['bound_mb']:.0f} MB)")
    if r["http_problems"]:
        print("HTTP problems:", *r["http_problems"], sep="\n  ")
    if r["errors"]:
        print("failure codes:", r["errors"])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="12 jobs, 2 worker kills")
    p.add_argument("--jobs", type=int, default=50)
    p.add_argument("--kills", type=int, default=5)
    p.add_argument("--redis-kills", type=int, default=1)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--job-seconds", type=float, default=3.0)
    p.add_argument("--deadline", type=float, default=180.0,
                   help="seconds after the last fault before unfinished jobs count as stuck")
    p.add_argument("--json", type=Path, default=None, help="also write the results here")
    p.add_argument("--webhooks-only", action="store_true", help="only the webhook cases")
    p.add_argument("--wh-jobs", type=int, default=5, help="tenant b's jobs per webhook phase")
    p.add_argument("--fairness-only", action="store_true", help="only the fairness case")
    p.add_argument("--chaos-only", action="store_true",
                   help="only the kills and the hostile uploads (no webhook or fairness case: "
                        "tests/worker/test_chaos.py; those have tests of their own)")
    p.add_argument("--flood", type=int, default=200, help="tenant a's backlog (fairness)")
    p.add_argument("--flood-seconds", type=float, default=0.2,
                   help="each job's sleep in the fairness case")
    p.add_argument("--webhooks-before", type=Path, default=None, metavar="TREE",
                   help="also run the webhook cases with a worker from this checkout")
    a = p.parse_args(argv)
    if a.quick:
        a.jobs, a.kills = 12, 2
    r: dict[str, Any] = {}
    if not (a.webhooks_only or a.fairness_only):
        r = run(a.jobs, a.kills, a.redis_kills, a.workers, a.job_seconds, a.deadline)
        print_table(r)
    if not (a.fairness_only or a.chaos_only):
        tmp = Path(tempfile.mkdtemp(prefix="lineup-reliability-wh-"))
        r["webhooks"] = run_webhooks(tmp, a.wh_jobs, a.webhooks_before)
        print_webhook_table(r["webhooks"])
    if not (a.webhooks_only or a.chaos_only):
        tmp = Path(tempfile.mkdtemp(prefix="lineup-reliability-fair-"))
        r["fairness"] = run_fairness(tmp, 50 if a.quick else a.flood, a.flood_seconds)
        print_fairness_table(r["fairness"])
    if a.json:
        a.json.write_text(json.dumps(r, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
