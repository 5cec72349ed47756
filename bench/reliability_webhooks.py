"""Webhook cases of bench/reliability.py: one tenant's hanging receivers vs another's.

Against a private Redis and one real ``celery worker`` (its webhook dispatcher with the
production defaults: ``webhook_threads``, ``webhook_threads_per_tenant``, the 5 s
timeout, the retry schedule starting at 5 s); only ``webhook_allowed_networks`` is set
(127.0.0.0/8, for the receivers on loopback). Per variant, two phases:

* ``quiet`` (the baseline): tenant b runs ``--wh-jobs`` jobs; each notifies a receiver
  that answers 204 at once (its delivery latency: the job's end -> the 2xx) and one
  that answers 500 to a message's first attempt (its retry's lateness: when the second
  attempt started against the first attempt's end + the schedule's 5 s);
* ``hanging``: the same, while tenant a's 17 receivers hang (each attempt runs into the
  timeout; tenant a's job notifies all 17 first).

``--webhooks-before PATH`` runs the same cases with a worker started from another
checkout (say, the code before this change) in the same run, on the same machine.
"""

from __future__ import annotations

import subprocess
import threading
import time
import uuid
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

from redis import Redis

from jobs.config import Settings, env_for_subprocess
from jobs.dispatch import submit
from jobs.store import JobRecord, JobStore
from jobs.webhooks import DeliveryRecord, WebhookRecord, WebhookStore
from lineup_server.embedded import (
    EmbeddedRedis,
    free_port,
    stop_worker,
    wait_for_workers,
    worker_command,
)

N_HANGING = 17
EVENTS = ["job.succeeded", "job.failed"]


class BenchReceiver:
    """``/ok`` 204; ``/flaky`` 500 to a message's first attempt; ``/hang/*`` hangs."""

    def __init__(self, hang_s: float = 30.0) -> None:
        seen: set[str] = set()
        lock = threading.Lock()
        self.hanging = 0

        rcv = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 - http.server's name
                self.rfile.read(int(self.headers.get("Content-Length") or 0))
                status = 204
                if self.path.startswith("/hang"):
                    with lock:
                        rcv.hanging += 1
                    time.sleep(hang_s)
                elif self.path == "/flaky":
                    with lock:
                        first = self.headers["webhook-id"] not in seen
                        seen.add(self.headers["webhook-id"])
                    status = 500 if first else 204
                try:
                    self.send_response(status)
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                except OSError:
                    pass

            def log_message(self, *args: object) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        threading.Thread(target=self.server.serve_forever, daemon=True).start()
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def _start_worker(settings: Settings, log: Path, tree: Path | None) -> subprocess.Popen[bytes]:
    env = env_for_subprocess(settings)
    if tree is not None:  # another checkout: its code first (python -m puts cwd first)
        env["PYTHONPATH"] = str(tree)
    name = f"whbench-{uuid.uuid4().hex[:6]}@bench"
    proc = subprocess.Popen(  # noqa: S603 - fixed command
        worker_command(settings, concurrency=1, name=name),
        env=env, cwd=tree or Path(__file__).resolve().parent.parent,
        stdin=subprocess.DEVNULL, stdout=open(log, "ab"),  # noqa: SIM115
        stderr=subprocess.STDOUT, start_new_session=True)
    proc.lineup_name = name  # type: ignore[attr-defined]  # what wait_for_workers reads
    return proc


def _settle(whs: WebhookStore, hook_ids: list[str], n: int, timeout: float
            ) -> list[DeliveryRecord]:
    deadline = time.monotonic() + timeout
    while True:
        recs = [d for h in hook_ids for d in whs.deliveries(h)]
        if (len(recs) >= n and all(d.status != "pending" for d in recs)) or (
                time.monotonic() > deadline):
            return recs
        time.sleep(0.2)


def _phase(jobs: JobStore, whs: WebhookStore, s: Settings, rcv: BenchReceiver, n_jobs: int,
           hanging: bool, timeout: float) -> dict[str, Any]:
    tenant_b = f"bench-b-{uuid.uuid4().hex[:4]}"
    ok = whs.create(WebhookRecord(tenant=tenant_b, url=rcv.url + "/ok", events=EVENTS))
    flaky = whs.create(WebhookRecord(tenant=tenant_b, url=rcv.url + "/flaky", events=EVENTS))
    if hanging:
        tenant_a = f"bench-a-{uuid.uuid4().hex[:4]}"
        for i in range(N_HANGING):
            whs.create(WebhookRecord(tenant=tenant_a, url=f"{rcv.url}/hang/{i}",
                                     events=EVENTS))
        submit(jobs, JobRecord(tenant=tenant_a, kind="sleep", params={"seconds": 0.05}), s)
        deadline = time.monotonic() + 30  # until tenant a's receivers hang
        while rcv.hanging < min(N_HANGING, s.webhook_threads_per_tenant, s.webhook_threads) \
                and time.monotonic() < deadline:
            time.sleep(0.05)
    for i in range(n_jobs):
        submit(jobs, JobRecord(tenant=tenant_b, kind="sleep",
                               params={"seconds": 0.05, "n": i}), s)
        time.sleep(0.3)
    recs = _settle(whs, [ok.id, flaky.id], 2 * n_jobs, timeout)
    lat = sorted(d.latency_s for d in recs if d.webhook_id == ok.id and d.latency_s is not None)
    late = []
    for d in recs:
        if d.webhook_id == flaky.id and len(d.log) >= 2:
            started = d.log[1].at.timestamp() - d.log[1].duration_ms / 1000
            late.append(started - (d.log[0].at.timestamp() + s.webhook_schedule[0]))
    return {"latency_s": lat, "retry_late_s": sorted(late),
            "delivered": sum(d.status == "delivered" for d in recs), "expected": 2 * n_jobs}


def run_webhooks(tmp: Path, n_jobs: int = 5, before: Path | None = None,
                 timeout: float = 120.0) -> list[dict[str, Any]]:
    redis = EmbeddedRedis(tmp / "wh-redis", port=free_port())
    redis.start()
    variants: list[tuple[str, Path | None]] = [("this tree", None)]
    if before is not None:
        variants.insert(0, ("before", before))
    out = []
    try:
        for label, tree in variants:
            s = Settings(redis_url=redis.url, namespace=f"whrel-{uuid.uuid4().hex[:8]}",
                         cache_dir=tmp / "wh-store", enable_test_tasks=True,
                         register_builtin=False, webhook_allowed_networks="127.0.0.0/8")
            worker = _start_worker(s, tmp / f"wh-worker-{len(out)}.log", tree)
            rcv = BenchReceiver()
            jobs = JobStore(Redis.from_url(s.redis_url), s.namespace, s.result_ttl_seconds)
            whs = WebhookStore(jobs.r, s.namespace, s.result_ttl_seconds)
            try:
                wait_for_workers(s, [worker], timeout=180)
                for hanging in (False, True):
                    r = _phase(jobs, whs, s, rcv, n_jobs, hanging, timeout)
                    r.update(variant=label, phase="hanging" if hanging else "quiet")
                    out.append(r)
                    print(f"  webhooks {label}, {r['phase']}: latency "
                          f"{_fmt(r['latency_s'])}, retry late {_fmt(r['retry_late_s'])}, "
                          f"{r['delivered']}/{r['expected']} delivered", flush=True)
            finally:
                stop_worker(worker, timeout=5)
                rcv.close()
                jobs.purge_namespace()
    finally:
        redis.stop()
    return out


def _fmt(xs: list[float]) -> str:
    if not xs:
        return "-"
    return f"p50 {xs[len(xs) // 2]:.2f} / max {xs[-1]:.2f} s"


def print_webhook_table(rows: list[dict[str, Any]], settings: Settings | None = None) -> None:
    s = settings or Settings()
    print(f"webhooks: tenant b's deliveries while tenant a's {N_HANGING} receivers hang "
          f"(threads {s.webhook_threads}, per tenant {s.webhook_threads_per_tenant}, "
          f"timeout {s.webhook_timeout:g} s, first retry {s.webhook_schedule[0]:g} s)")
    print("  (variant 'before': a worker from --webhooks-before, with that code's defaults)")
    head = ("variant", "tenant a", "b latency p50", "b latency max", "retry late p50",
            "retry late max", "delivered")
    print("  ".join(f"{h:>14}" for h in head))
    for r in rows:
        lat, late = r["latency_s"], r["retry_late_s"]
        cells = (r["variant"][:14], r["phase"],
                 f"{lat[len(lat) // 2]:.2f} s" if lat else "-", f"{lat[-1]:.2f} s" if lat else "-",
                 f"{late[len(late) // 2]:+.2f} s" if late else "-",
                 f"{late[-1]:+.2f} s" if late else "-", f"{r['delivered']}/{r['expected']}")
        print("  ".join(f"{c:>14}" for c in cells))


