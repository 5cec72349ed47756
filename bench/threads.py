"""The thread policy under load: stylize and a spectral route, quiet vs a busy neighbour.

Each measurement is a fresh process (so torch, OpenBLAS and OpenMP start with the
configuration under test) that times only the work itself:

* ``stylize``: :func:`lineup.neural.stylize.stylize` of Spot (the shared data; a
  bumpy sphere without it) towards ``cube``, ``--iterations`` Adam steps; the time
  per step (median of the steps' intervals) and the whole call;
* ``spectral``: :func:`lineup.spectral.mixing.mix` of the built-in ``sedan`` with
  ``rally``, the fast route, no cache (a low-band ``eigsh`` + the Chebyshev filter),
  and a ``compute_basis(k=300)`` of ``sedan``.

Configurations:

* ``default``: no thread settings at all (the old behaviour: torch and OpenBLAS one
  thread per core each);
* ``policy``: :func:`lineup.threads.apply_thread_policy` with the jobs at once of the
  scenario, as the CLI / the worker's pool processes now do;
* ``1-thread``: ``LINEUP_THREADS=1`` (the override).

Scenarios: ``quiet`` (nothing else started by the bench), ``busy`` (a second
CPU-heavy process -- a pure-Python busy loop -- on the same cores, started before
and stopped after each measurement), and ``2 jobs`` (two measurements at once, as a
worker of concurrency 2 runs them; the policy divides the cores between them). The
table gives each time and its ratio to the ``default`` configuration's quiet time of
the same case (baseline in the same run). The load average is printed with each table.

    python bench/threads.py [--iterations 40] [--repeat 3] [--cases stylize,spectral]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("LINEUP_SHARED_DIR", REPO.parent / "shared")) / "data"
SPOT = DATA / "common-3d-test-models/spot.obj"

CONFIGS = ("default", "policy", "1-thread")
HOG = "import time\nt = time.time()\nwhile time.time() - t < 3600: pass"


# ------------------------------------------------------------------ the child


def _content():  # noqa: ANN202 - a Mesh
    import numpy as np

    from lineup.mesh import Mesh
    from lineup.meshio import load_mesh

    if SPOT.is_file():
        return load_mesh(SPOT)
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=5)
    v = np.array(s.vertices)
    return Mesh(v + 0.1 * np.sin(4 * v[:, [1, 2, 0]]), np.array(s.faces), "blob")


def child(case: str, config: str, jobs: int, iterations: int) -> dict:
    sys.path.insert(0, str(REPO))
    from lineup.threads import apply_thread_policy, describe

    if config != "default":
        apply_thread_policy(jobs)
    out: dict = {}
    if case == "stylize":
        import torch  # noqa: F401  (imported after the policy, as the library does)

        from lineup.neural.stylize import StylizeParams, stylize

        content = _content()
        stamps: list[float] = []

        def progress(fraction: float, stage: str, info: dict | None = None) -> None:
            if stage == "optimize":
                stamps.append(time.perf_counter())

        t0 = time.perf_counter()
        stylize(content, "cube", StylizeParams(iterations=iterations), progress=progress)
        out["seconds"] = time.perf_counter() - t0
        steps = [b - a for a, b in zip(stamps, stamps[1:], strict=False)]
        out["step_ms"] = 1000.0 * statistics.median(steps) if steps else float("nan")
    else:
        from lineup.cars import car
        from lineup.spectral.basis import compute_basis
        from lineup.spectral.mixing import mix

        a, b = car("sedan"), car("rally")
        t0 = time.perf_counter()
        mix(a, b, route="fast")
        out["seconds"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        compute_basis(a, 300)
        out["basis_s"] = time.perf_counter() - t0
    d = describe()
    out["threads"] = d["threads"] if d["set"] else "default"
    out["torch"] = d["torch"]
    out["pools"] = [p["num_threads"] for p in d["pools"]]
    return out


# ------------------------------------------------------------------ the parent


def _env(config: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if not k.endswith("_NUM_THREADS") and k not in ("LINEUP_THREADS",
                                                          "VECLIB_MAXIMUM_THREADS")}
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    if config == "1-thread":
        env["LINEUP_THREADS"] = "1"
    return env


def _start(case: str, config: str, jobs: int, iterations: int) -> subprocess.Popen:
    return subprocess.Popen(  # noqa: S603
        [sys.executable, __file__, "--child", case, "--config", config, "--jobs", str(jobs),
         "--iterations", str(iterations)],
        env=_env(config), stdout=subprocess.PIPE, text=True,
    )


def _result(p: subprocess.Popen) -> dict:
    out, _ = p.communicate(timeout=1800)
    if p.returncode:
        raise SystemExit(f"child failed ({p.returncode})")
    return json.loads(out.strip().splitlines()[-1])


def measure(case: str, config: str, scenario: str, iterations: int) -> dict:
    hog = None
    if scenario == "busy":
        hog = subprocess.Popen([sys.executable, "-c", HOG])  # noqa: S603
        time.sleep(0.5)
    try:
        if scenario == "2 jobs":
            ps = [_start(case, config, 2, iterations) for _ in range(2)]
            rs = [_result(p) for p in ps]
            r = dict(rs[0])
            for key in ("seconds", "step_ms", "basis_s"):
                if key in r:
                    r[key] = max(x[key] for x in rs)  # the pair is done when both are
            return r
        return _result(_start(case, config, 1, iterations))
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="stylize,spectral")
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--scenarios", default="quiet,busy,2 jobs")
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--config", default="default", help=argparse.SUPPRESS)
    ap.add_argument("--jobs", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, args.config, args.jobs, args.iterations)))
        return 0

    configs = args.configs.split(",")
    scenarios = args.scenarios.split(",")
    for case in args.cases.split(","):
        load0 = os.getloadavg()
        rows = []
        for scenario in scenarios:
            for config in configs:
                got = [measure(case, config, scenario, args.iterations)
                       for _ in range(args.repeat)]
                rows.append((scenario, config, got))
        load1 = os.getloadavg()
        key = "step_ms" if case == "stylize" else "seconds"
        base = {c: statistics.median(r[key] for r in got)
                for s, c, got in rows if s == scenarios[0]}
        ref = base.get("default") or next(iter(base.values()))
        print(f"\n**{case}** -- load average before {load0[0]:.1f} (1 min), after "
              f"{load1[0]:.1f}; {os.cpu_count()} cores; median of {args.repeat}\n")
        extra = "whole call s" if case == "stylize" else "compute_basis k=300 s"
        unit = f"step ms ({args.iterations} its)" if case == "stylize" else "mix fast s"
        print(f"| scenario | config | threads (torch / pools) | {unit} | ratio to quiet "
              f"default | ratio to its own quiet | {extra} |")
        print("|---|---|---|---:|---:|---:|---:|")
        for scenario, config, got in rows:
            v = statistics.median(r[key] for r in got)
            x = statistics.median(r["seconds"] if case == "stylize" else r["basis_s"]
                                  for r in got)
            t = got[0]
            tor = t["torch"]["intra_op"] if t["torch"] else "-"
            print(f"| {scenario} | {config} | {t['threads']} ({tor} / {t['pools']}) | "
                  f"{v:.3g} | {v / ref:.2f} | {v / base[config]:.2f} | {x:.2f} |")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
