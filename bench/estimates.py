"""Estimates against actuals: each case submitted through the real API, run by the
real runner in one long-lived process (like a pool child), and its
``estimated_seconds`` / memory estimate compared with the job's duration and the
memory peak its worker sampled.

    python bench/estimates.py [--json out.json] [--only name,name]

Needs Redis (``LINEUP_TEST_REDIS_URL`` or ``redis://127.0.0.1:6379/0``); uses its own
namespace and deletes it at the end. No worker runs: each job is run by
``worker.runner.run_job`` in one child process that reads job ids from its stdin, as
a pool child runs tasks (a warm-up job pays its lazy imports first; this process keeps
the leases, as a worker's main process does). The ratio columns are actual / estimate;
the issue's target is within 2x either way. Seconds depend on the machine's load (the
estimates are the quiet machine's), so before each case one reference solve (eigsh,
100 modes of the car, 0.3 s by the model) is timed: ``slow`` is how much slower than
the model the machine is at that moment, and ``/slow`` the time ratio divided by it.

The child is set up as a worker's pool child: the thread policy of
``worker.celery_app`` (``lineup.threads``: one BLAS / torch thread a job on this 2-core
machine -- the reference solve runs at the same count), and a warm-up line-up and
stylization pay the lazy imports (torch, matplotlib) first. Its glibc mmap threshold is
fixed (``MALLOC_MMAP_THRESHOLD_``) so that a job's sampled growth is its own peak, not
what earlier jobs left free in the heap: the memory column is then what the per-job cap
must hold. ``BENCH_PROFILE=dir`` writes a cProfile of each job there (which stage took
the time: how the constants of ``jobs/estimates.py`` were re-fitted).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

KEY = "bench-estimates-key-0123456789"
H = {"Authorization": f"Bearer {KEY}"}


def _settings(tmp: Path) -> Any:
    from jobs.config import Settings

    return Settings(
        _env_file=None,  # type: ignore[call-arg]
        redis_url=os.environ.get("LINEUP_TEST_REDIS_URL", "redis://127.0.0.1:6379/0"),
        namespace=f"lineup-bench-est-{uuid.uuid4().hex[:8]}", cache_dir=tmp,
        api_keys=f"{KEY}=bench", register_builtin=True, json_logs=False,
        log_level="WARNING", max_upload_bytes=64 * 2**20,
        task_soft_time_limit=3000, task_time_limit=3500, visibility_timeout=4000,
    )


def _obj(vertices: Any, faces: Any) -> bytes:
    buf = io.StringIO()
    for v in vertices:
        buf.write(f"v {v[0]:.9g} {v[1]:.9g} {v[2]:.9g}\n")
    for f in faces:
        buf.write(f"f {f[0] + 1} {f[1] + 1} {f[2] + 1}\n")
    return buf.getvalue().encode()


def _upload(client: Any, data: bytes, name: str) -> str:
    r = client.post("/v1/meshes", headers=H, files={"file": (name, data)})
    assert r.status_code in (200, 201), r.text
    return r.json()["id"]


class Runner:
    """One long-lived child that runs job ids from its stdin with the real runner, as
    a worker's pool child does (its imports paid once, by the warm-up job)."""

    def __init__(self, settings: Any) -> None:
        from jobs.config import env_for_subprocess

        # the thread policy a pool child sets (worker.celery_app at worker_process_init:
        # on this 2-core machine one thread a job); BENCH_PROFILE=dir writes a cProfile
        # of each job there (which stage takes the time)
        code = ("import os, sys, cProfile\nfrom lineup.threads import apply_thread_policy\n"
                f"apply_thread_policy({settings.worker_concurrency})\n"
                "from worker.runner import run_job\n"
                "prof = os.environ.get('BENCH_PROFILE')\n"
                "for line in sys.stdin:\n"
                "    job = line.strip()\n"
                "    if prof:\n"
                "        cProfile.run('run_job(job, killable=True)', f'{prof}/{job}.prof')\n"
                "    else:\n"
                "        run_job(job, killable=True)\n"
                "    print('done', flush=True)\n")
        # a fixed mmap threshold (glibc's is dynamic: after a large array is freed it
        # rises to 32 MB and later arrays come from a heap that never shrinks), so each
        # job's VmData growth is its own peak, not what the previous jobs left free: the
        # memory column is then the fresh pool process's peak, the one the cap must hold
        self.proc = subprocess.Popen(
            [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            env={**env_for_subprocess(settings), "PYTHONPATH": str(ROOT),
                 "MALLOC_MMAP_THRESHOLD_": str(2**20)}, cwd=ROOT, text=True,
        )

    def run(self, job_id: str) -> float:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        t = time.perf_counter()
        self.proc.stdin.write(job_id + "\n")
        self.proc.stdin.flush()
        if self.proc.stdout.readline().strip() != "done":
            raise RuntimeError(f"the runner died on {job_id}")
        return time.perf_counter() - t

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self.proc.wait(timeout=60)


def _cases(client: Any) -> list[tuple[str, str, dict[str, Any]]]:
    """``(name, path, body)`` of each case, after the uploads they need."""
    import numpy as np
    import trimesh

    from lineup.cars import car

    pset = client.get("/v1/prototype-sets/builtin", headers=H).json()
    members = [m["mesh_id"] for m in pset["members"]]
    style = car("gt")
    # a car of another connectivity: the sedan's triangles split once (4x faces)
    sv, sf = trimesh.remesh.subdivide(style.vertices, style.faces)
    other = _upload(client, _obj(sv, sf), "subdivided.obj")
    # another car of that connectivity (a new fit: no cache hit)
    other2 = _upload(client, _obj(sv * [1.05, 1.0, 0.97], sf), "subdivided2.obj")
    gt = _upload(client, _obj(style.vertices, style.faces), "gt.obj")
    # a small family for the dense fallback (a ramp reaching the top of the spectrum)
    ico = trimesh.creation.icosphere(subdivisions=3)
    rng = np.random.default_rng(0)
    small = [_upload(client, _obj(ico.vertices * (1 + 0.1 * rng.random(3)), ico.faces),
                     f"ball{i}.obj") for i in range(3)]
    # a large family that is no detected subdivision (issue 22): three prototypes and the
    # style car subdivided once (24k vertices), vertices permuted as bench/band_top.py
    # does; a band to the top runs its low modes on a decimated level (multilevel.lift)
    large = _large_family(client)
    to_top = {"method": "spectral-shared",
              "weights": {"content_band": [0, 100], "style_band": [100, None]}}
    return [
        # not reported: pays the runner's lazy imports, as a pool child's first job does
        ("warm-up", "/v1/lineups", {"style": small[0], "prototypes": small[1:]}),
        # and a stylization's (torch, the network): measured, not in the table
        ("warm-up stylization", "/v1/stylizations",
         {"content": small[0], "style": "cube", "overrides": {"iterations": 2}}),
        ("basis k=100", f"/v1/meshes/{gt}/basis", {"k": 100}),
        ("basis k=600", f"/v1/meshes/{gt}/basis", {"k": 600}),
        ("basis k=5000 (dense)", f"/v1/meshes/{gt}/basis", {"k": 5000}),
        ("lineup default", "/v1/lineups", {"style": gt, "prototype_set": "builtin"}),
        # before the line-up that fits the same car (its fit would be a cache hit)
        ("fit 24k-vertex car", f"/v1/meshes/{other}/fit", {"prototype_set": "builtin"}),
        ("lineup + fit (24k-vertex style)", "/v1/lineups",
         {"style": other2, "prototype_set": "builtin"}),
        ("lineup ramp 1e6 (dense, n=642)", "/v1/lineups",
         {"style": small[0], "prototypes": small[1:], "weights": {"ramp": 1e6}}),
        ("stylization 60 steps", "/v1/stylizations",
         {"content": gt, "style": "cube", "overrides": {"iterations": 60}}),
        ("stylization 60 steps, 24k vertices", "/v1/stylizations",
         {"content": other, "style": "cube", "overrides": {"iterations": 60}}),
        ("mix default", "/v1/mixes", {"content": members[0], "style": gt}),
        # cold: the family's level is decimated in the job, the prototypes' k = 100
        # bases solved on it; then a mix of a third member on the stored level
        ("lineup band to top, 24k, 2 prototypes", "/v1/lineups",
         {"style": large[0], "prototypes": large[1:3], **to_top}),
        ("mix band to top, 24k (decimated level)", "/v1/mixes",
         {"content": large[3], "style": large[0], **to_top}),
    ]


def _large_family(client: Any) -> list[str]:
    """Mesh ids of ``gt`` and three prototypes, subdivided once, vertices permuted."""
    import numpy as np

    from lineup.cars import car, prototype_family
    from lineup.spectral import multilevel as ml

    meshes = [car("gt")] + list(prototype_family().values())[:3]
    fine = [ml.subdivide(m) for m in meshes]
    perm = np.random.default_rng(13).permutation(fine[0].n_vertices)
    inv = np.argsort(perm)
    return [_upload(client, _obj(m.vertices[perm], inv[m.faces]), f"large{i}.obj")
            for i, m in enumerate(fine)]


def run(only: set[str] | None = None) -> list[dict[str, Any]]:
    from fastapi.testclient import TestClient

    from jobs.leases import start_lease_keeper
    from jobs.runtime import get_job_store
    from lineup.threads import apply_thread_policy
    from service.main import create_app

    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as d:
        s = _settings(Path(d))
        # the reference solve at the jobs' thread count (lineup.threads: one here)
        apply_thread_policy(s.worker_concurrency)
        jobs = get_job_store(s)
        # this process is the runs' parent, as a worker's main process is its pool's:
        # it keeps their leases while they are in long native calls
        start_lease_keeper(s, jobs)
        runner = Runner(s)
        try:
            with TestClient(create_app(s), raise_server_exceptions=False) as client:
                # the built-in set's bases, as a case too (its job id is the store's:
                # the API never shows a tenant the built-in tenant's job)
                pset = jobs.get_prototype_set("builtin", "bench")
                if pset is not None and pset.basis_job_id:
                    rows.append(_measure(runner, jobs, "prototype-set (builtin)",
                                         pset.basis_job_id))
                    print(json.dumps(rows[-1]), flush=True)
                for name, path, body in _cases(client):
                    if only and not name.startswith("warm-up") and not any(o in name for o in only):
                        continue
                    r = client.post(path, headers=H, json=body)
                    if r.status_code != 202:
                        rows.append({"case": name, "refused": r.status_code,
                                     "detail": r.json().get("detail")})
                        continue
                    rows.append(_measure(runner, jobs, name, r.json()["id"]))
                    print(json.dumps(rows[-1]), flush=True)
            for r in rows:
                if r["case"].startswith("warm-up"):
                    print(f"{r['case']}: {r['actual_s']} s (lazy imports)", flush=True)
            rows = [r for r in rows if not r["case"].startswith("warm-up")]
        finally:
            runner.close()
            jobs.purge_namespace()
    return rows


def load_factor() -> float:
    """How much slower than the cost model this machine is right now: one eigsh of
    100 modes of the car (0.3 s predicted on the quiet 2-core machine), timed."""
    from lineup.cars import car
    from lineup.spectral.basis import compute_basis, predict_seconds

    m = car("gt")
    t = time.perf_counter()
    compute_basis(m, 100)
    return (time.perf_counter() - t) / predict_seconds(m.n_vertices, 100)


def _measure(runner: Runner, jobs: Any, name: str, job_id: str) -> dict[str, Any]:
    before = jobs.get(job_id)
    slow = load_factor()
    wall = runner.run(job_id)
    rec = jobs.get(job_id)
    actual = rec.duration_s or wall
    out: dict[str, Any] = {
        "case": name, "status": rec.status.value, "load": round(os.getloadavg()[0], 1),
        "estimated_s": before.estimate_s, "actual_s": round(actual, 2),
        "estimated_mb": (before.memory_estimate_bytes or 0) // 2**20,
        "peak_mb": (rec.memory_peak_bytes or 0) // 2**20,
    }
    out["load_factor"] = round(slow, 2)
    if before.estimate_s:
        out["time_ratio"] = round(actual / before.estimate_s, 2)
        # the model's error with the machine's slowness at that moment divided out
        out["time_ratio_quiet"] = round(actual / before.estimate_s / max(slow, 1.0), 2)
    if before.memory_estimate_bytes and rec.memory_peak_bytes:
        out["memory_ratio"] = round(rec.memory_peak_bytes / before.memory_estimate_bytes, 2)
    if rec.error:
        out["error"] = rec.error.get("code")
    return out


def print_table(rows: list[dict[str, Any]]) -> None:
    print(f"\n{'case':40} {'est s':>7} {'act s':>7} {'ratio':>6} {'/slow':>6} {'est MB':>7} "
          f"{'peak MB':>7} {'ratio':>6} {'load':>5} {'slow':>5}")
    for r in rows:
        if "refused" in r:
            print(f"{r['case']:40} refused {r['refused']}: {r['detail']}")
            continue
        print(f"{r['case']:40} {r['estimated_s'] or 0:7.2f} {r['actual_s']:7.2f} "
              f"{r.get('time_ratio', 0):6.2f} {r.get('time_ratio_quiet', 0):6.2f} "
              f"{r['estimated_mb']:7d} {r['peak_mb']:7d} "
              f"{r.get('memory_ratio', 0):6.2f} {r['load']:5.1f} {r['load_factor']:5.1f}"
              + (f"  {r['status']} {r.get('error', '')}" if r["status"] != "succeeded" else ""))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the rows here")
    ap.add_argument("--only", help="comma-separated substrings of case names")
    a = ap.parse_args(argv)
    rows = run(set(a.only.split(",")) if a.only else None)
    print_table(rows)
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
