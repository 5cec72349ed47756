"""A stylize step through the service against a CLI step (issue 22: <= 1.3x).

The same content, style and settings run three ways, the order rotating, ``--repeat``
times:

* **CLI**: ``lineup stylize MESH --style cube --iterations N -o OUT --no-plot`` in a
  fresh process (the console script's own code path: its thread policy, its imports);
  the step time is read from the metrics it writes (``<stem>.losses.json``);
* **CLI, glibc's defaults**: the same command with :mod:`lineup.allocator` switched
  off (its ``keep_freed_memory`` replaced by a no-op before the console script runs):
  the CLI before the malloc thresholds were fixed, the baseline of that change;
* **service**: the real stack -- the API under uvicorn and one ``lineup worker``
  (Celery prefork, production defaults: concurrency, memory cap, progress reports),
  each a subprocess, on the Redis at ``--redis`` under a fresh namespace -- the mesh
  uploaded once, then ``POST /v1/stylizations`` with the same overrides, polled to
  ``succeeded`` while a second connection reads its event stream (as the studio
  does; the progress events counted); the step time is read from the job's result
  metrics. The fresh worker's first job has its own row: it pays the pool process's
  lazy imports and the style's Gram matrices (not in the step time: the metrics time
  the Adam loop only), and its steps are the process's first, as every CLI run's are;
  the later jobs run in a pool process that has stepped before, as a long-running
  worker's do.

The step time is the median wall time of one Adam iteration (``metrics.step_seconds``:
loss, backward, step, flip guard, progress report), so model loading and imports are
not in it. Also printed: each whole call (the CLI's process from start to exit; the
job from ``POST`` to ``succeeded`` as the client sees it) and the job's
``estimated_seconds`` at submission against its run time (``started_at`` ->
``finished_at``), with the load average before and after.

    python bench/service_step.py [--iterations 40] [--repeat 3] [--mesh PATH]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.service import _wait as _wait_up  # noqa: E402  (the API's start-up wait)
from lineup_server.embedded import free_port, stop_worker, wait_for_workers  # noqa: E402

DATA = Path(os.environ.get("LINEUP_SHARED_DIR", REPO.parent / "shared")) / "data"
SPOT = DATA / "common-3d-test-models/spot.obj"
KEY = "bench-step-key-0123456789"
HEAD = {"Authorization": f"Bearer {KEY}"}


def _env() -> dict[str, str]:
    """This environment without thread settings (each process applies its policy)."""
    env = {k: v for k, v in os.environ.items()
           if not k.endswith("_NUM_THREADS")
           and k not in ("LINEUP_THREADS", "VECLIB_MAXIMUM_THREADS")}
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _step_ms(metrics: dict[str, Any]) -> float:
    """The median step (ms); ``optimize_seconds / iterations`` from a version without it."""
    if metrics.get("step_seconds") is not None:
        return 1000.0 * float(metrics["step_seconds"])
    return 1000.0 * float(metrics["optimize_seconds"]) / int(metrics["iterations"])


def _same(metrics: dict[str, Any]) -> dict[str, Any]:
    """What says both paths did the same work with the same threads."""
    t = metrics.get("torch_threads") or {}
    return {"faces": metrics.get("faces"), "source_faces": metrics.get("source_faces"),
            "threads": f"{t.get('intra_op', '?')}/{t.get('inter_op', '?')}"}


def _lr(run: int) -> float:
    """The balanced preset's learning rate, 1e-9 apart per run: each job's parameters
    differ, so the computation cache never answers one from an earlier run (the step
    costs the same at any learning rate)."""
    return 0.008 + 1e-9 * run


#: the console script with lineup.allocator switched off: glibc's dynamic thresholds,
#: the CLI before it (the baseline row)
GLIBC_DEFAULT = ("import sys; import lineup.allocator as a; a.keep_freed_memory = lambda: False; "
                 "from lineup_server.cli import main; sys.exit(main())")


def run_cli(mesh: Path, style: str, iterations: int, tmp: Path, run: int, *,
            keep_freed: bool = True) -> dict[str, Any]:
    out = tmp / f"cli-{uuid.uuid4().hex[:6]}.obj"
    head = ["-m", "lineup_server"] if keep_freed else ["-c", GLIBC_DEFAULT]
    cmd = [sys.executable, *head, "stylize", str(mesh), "--style", style,
           "--iterations", str(iterations), "--lr", repr(_lr(run)), "-o", str(out),
           "--no-plot"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=_env(), cwd=tmp, capture_output=True, text=True,  # noqa: S603
                          check=False)
    wall = time.perf_counter() - t0
    if proc.returncode:
        raise SystemExit(f"CLI failed ({proc.returncode}): {proc.stderr[-2000:]}")
    metrics = json.loads(out.with_suffix(".losses.json").read_text())["metrics"]
    return {"step_ms": _step_ms(metrics), "whole_s": wall, **_same(metrics),
            "optimize_s": float(metrics["optimize_seconds"])}


def _when(stamp: str) -> float:
    return datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()


def _follow(client: httpx.Client, job_id: str, seen: list[str]) -> None:
    """Read the job's event stream (as the studio does) until it closes; the event
    names go to ``seen``."""
    with contextlib.suppress(httpx.HTTPError), client.stream(
            "GET", f"/v1/jobs/{job_id}/events", timeout=600) as r:
        for line in r.iter_lines():
            if line.startswith("event: "):
                seen.append(line[7:])


def run_job(client: httpx.Client, mesh_id: str, style: str, iterations: int, run: int
            ) -> dict[str, Any]:
    body = {"content": mesh_id, "style": style,
            "overrides": {"iterations": iterations, "lr": _lr(run)}}
    t0 = time.perf_counter()
    r = client.post("/v1/stylizations", json=body)
    if r.status_code != 202:
        raise SystemExit(f"POST /v1/stylizations: {r.status_code} {r.text[:500]}")
    job = r.json().get("job", r.json())
    estimate = job.get("estimated_seconds")
    events: list[str] = []
    reader = threading.Thread(target=_follow, args=(client, job["id"], events), daemon=True)
    reader.start()
    deadline = time.monotonic() + 1800
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job['id']}").json()
        if job["status"] in ("succeeded", "failed", "canceled"):
            break
        time.sleep(0.1)
    wall = time.perf_counter() - t0
    reader.join(30)
    if job["status"] != "succeeded":
        raise SystemExit(f"job {job['id']} ended {job['status']}: {job.get('error')}")
    if job.get("cache_hit"):
        raise SystemExit(f"job {job['id']} was answered from the computation cache")
    metrics = next(iter(job["result"]["metrics"].values()))
    run_s = _when(job["finished_at"]) - _when(job["started_at"])
    return {"step_ms": _step_ms(metrics), "whole_s": wall, "run_s": run_s, **_same(metrics),
            "events": events.count("progress"),
            "estimate_s": estimate, "optimize_s": float(metrics["optimize_seconds"])}


class Stack:
    """The API (uvicorn) and one ``lineup worker`` as subprocesses, own namespace."""

    def __init__(self, redis_url: str, tmp: Path) -> None:
        from jobs.config import Settings, env_for_subprocess

        self.settings = Settings(
            _env_file=None,  # type: ignore[call-arg]
            redis_url=redis_url, cache_dir=tmp / "store",
            namespace=f"lineup-bench-step-{uuid.uuid4().hex[:8]}",
            api_keys=f"{KEY}=bench", register_builtin=False, log_level="WARNING")
        env = {**_env(), **env_for_subprocess(self.settings)}
        port = free_port()
        self.base = f"http://127.0.0.1:{port}"
        self.api = subprocess.Popen(  # noqa: S603
            [sys.executable, "-m", "uvicorn", "--factory", "service.main:create_app",
             "--host", "127.0.0.1", "--port", str(port), "--log-level", "warning",
             "--no-access-log"],
            env=env, cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        name = f"lineup-step-{uuid.uuid4().hex[:6]}@bench"
        with open(tmp / "worker.log", "ab") as log:
            # `lineup worker` itself: the console script's entry, production defaults
            self.worker = subprocess.Popen(  # noqa: S603
                [sys.executable, "-m", "lineup_server", "worker", "--name", name],
                env=env, cwd=tmp, stdin=subprocess.DEVNULL, stdout=log,
                stderr=subprocess.STDOUT, start_new_session=True)
        self.worker.lineup_name = name  # type: ignore[attr-defined]
        _wait_up(f"{self.base}/healthz", self.api)
        wait_for_workers(self.settings, [self.worker], timeout=180)

    def close(self) -> None:
        from jobs.runtime import get_job_store

        stop_worker(self.worker, timeout=30)
        self.api.terminate()
        self.api.wait(20)
        get_job_store(self.settings).purge_namespace()


def _med(rows: list[dict[str, Any]], key: str) -> float:
    vals = [r[key] for r in rows if r.get(key) is not None]
    return statistics.median(vals) if vals else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--redis", default=os.environ.get("LINEUP_TEST_REDIS_URL",
                                                      "redis://127.0.0.1:6379/0"))
    ap.add_argument("--mesh", type=Path, default=SPOT)
    ap.add_argument("--style", default="cube")
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)

    load0 = os.getloadavg()
    got: dict[str, list[dict[str, Any]]] = {"cli": [], "glibc": [], "svc": []}
    first: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="lineup-service-step-") as d:
        tmp = Path(d)
        stack = Stack(args.redis, tmp)
        try:
            with httpx.Client(base_url=stack.base, headers=HEAD, timeout=600) as client:
                r = client.post("/v1/meshes",
                                files={"file": (args.mesh.name, args.mesh.read_bytes())})
                if r.status_code not in (200, 201):
                    raise SystemExit(f"upload: {r.status_code} {r.text[:300]}")
                mesh_id = r.json()["id"]
                # the fresh worker's first job pays the pool process's lazy imports and
                # the style's Gram matrices, and its steps run in a process that has not
                # stepped before -- as every CLI run's do; its own row
                first = run_job(client, mesh_id, args.style, args.iterations, -1)
                paths = list(got)
                for i in range(args.repeat):
                    # rotate which goes first: a load swing hits every path alike
                    for which in paths[i % 3:] + paths[:i % 3]:
                        if which == "svc":
                            row = run_job(client, mesh_id, args.style, args.iterations, i)
                        else:
                            row = run_cli(args.mesh, args.style, args.iterations, tmp, i,
                                          keep_freed=which == "cli")
                        got[which].append(row)
                        print(f"  {which}: {row}", file=sys.stderr)
        finally:
            stack.close()
    load1 = os.getloadavg()

    cli, svc = got["cli"], got["svc"]
    c_ms = _med(cli, "step_ms")
    print(f"\n{args.mesh.name} -> {args.style}, {args.iterations} iterations; load average "
          f"{load0[0]:.1f} before, {load1[0]:.1f} after (1 min); {os.cpu_count()} cores; "
          f"median of {args.repeat} (rotating which path runs first)\n")
    print("| path | torch threads (intra/inter) | working faces | step ms (median step) "
          "| ratio to CLI | optimize loop s | whole call s | estimated_seconds | job run s "
          "| run / estimate |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for label, rows in (("CLI (`lineup stylize`, fresh process)", cli),
                        ("CLI, glibc's default malloc thresholds (before)", got["glibc"])):
        ms = _med(rows, "step_ms")
        print(f"| {label} | {rows[0]['threads']} | {rows[0]['faces']} | {ms:.0f} "
              f"| {ms / c_ms:.2f} | {_med(rows, 'optimize_s'):.1f} "
              f"| {_med(rows, 'whole_s'):.1f} | - | - | - |")
    for label, rows in (("service, the fresh worker's first job", [first]),
                        ("service (API + `lineup worker`)", svc)):
        est, run_s, ms = _med(rows, "estimate_s"), _med(rows, "run_s"), _med(rows, "step_ms")
        print(f"| {label} | {rows[0]['threads']} | {rows[0]['faces']} | {ms:.0f} "
              f"| **{ms / c_ms:.2f}** | {_med(rows, 'optimize_s'):.1f} "
              f"| {_med(rows, 'whole_s'):.1f} | {est:.1f} | {run_s:.1f} | {run_s / est:.2f} |")
    print("\nper run (step ms): " + "; ".join(
        f"{k} " + ", ".join(f"{r['step_ms']:.0f}" for r in v) for k, v in got.items())
          + "; progress events read per job " + ", ".join(str(r["events"]) for r in svc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
