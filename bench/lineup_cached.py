"""Route ``auto`` on prepared prototypes whose exact bases are cached (issue 22).

Five Umetani cars are the prototypes, the sixth the unseen style; the method is
``spectral-shared`` with the paper's bands (content ``[0, 100)``, style ``[100, 3000)``).
The cache is prepared once (``--route exact`` stores each prototype's 3000-mode basis;
reused from ``--cache`` when it is there). Then, in the same run:

* the **whole CLI run** (``lineup lineup STYLE PROTOS --method spectral-shared``, a fresh
  process each time: interpreter, imports, six OBJ reads, the line-up, the GLB) with
  ``--route auto`` (now: the cached exact bases, reason ``cached``), ``--route exact``
  and ``--route fast`` (the Chebyshev filter: what ``auto`` took before, the baseline);
* the line-up **in process** (:func:`lineup.spectral.style_lineup`, warm imports and page
  cache) by each route, the route info of ``auto`` and the largest vertex deviation of
  each from the exact route (relative to the prototype's diagonal);
* ``auto`` on a cache that holds only what ``prepare_prototypes`` stores (no basis covers
  the style band): the filter, and its reason.

With ``--before DIR`` (a checkout of the code before a change, e.g. ``git worktree add
DIR <commit>``) the same whole CLI runs of ``auto`` are timed with that tree's code too,
in the same run: the baseline of a change to the CLI path (issue 22: the plain OBJ
reader, the lazy imports).

Every CLI run gets a bytecode cache (``PYTHONPYCACHEPREFIX`` in the run's temporary
folder, ``PYTHONDONTWRITEBYTECODE`` unset): an installed package has its ``.pyc`` files
(pip compiles them), and a checkout run with ``PYTHONDONTWRITEBYTECODE=1`` would compile
every module of the project on every run (~0.1 s of the CLI run here). The first,
untimed run of each route fills the cache.

The load average is printed with the table (the machine is shared: read the ratios).

    python bench/lineup_cached.py [--cache DIR] [--repeat 3] [--before DIR]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
SHARED = Path(os.environ.get("LINEUP_SHARED_DIR", REPO.parent / "shared")) / "data"
UMETANI = SHARED / "umetani_cars_xuyanwen2012"
STYLE = "1abeca7159db7ed9f200a72c9245aee7.obj"


def cars() -> tuple[Path, list[Path]]:
    files = sorted(UMETANI.glob("*.obj"))
    style = UMETANI / STYLE
    protos = [f for f in files if f.name != STYLE][:5]
    if not style.is_file() or len(protos) < 5:
        raise SystemExit(f"needs the six Umetani cars in {UMETANI}")
    return style, protos


#: where every CLI run keeps its bytecode (set by main: the run's temporary folder)
PYCACHE: Path | None = None


def cli(style: Path, protos: list[Path], route: str, cache: Path, out: Path,
        repo: Path = REPO) -> tuple[float, float]:
    """``(wall s, CPU s)`` of one whole CLI run of the code in ``repo`` (CPU: user +
    system of the child, which a loaded machine inflates far less than the wall time)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update(PYTHONPATH=str(repo) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               LINEUP_CACHE_DIR=str(cache))
    if PYCACHE is not None:  # one folder per tree: its modules' paths differ
        env["PYTHONPYCACHEPREFIX"] = str(PYCACHE)
    cmd = [sys.executable, "-m", "lineup_server.cli", "lineup", str(style), *map(str, protos),
           "--method", "spectral-shared", "--route", route, "-o", str(out), "-q"]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, cwd=repo)  # noqa: S603
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cache", type=Path, default=None,
                    help="a basis cache to reuse (default: a temporary one)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--before", type=Path, default=None,
                    help="a checkout of the code before a change: its auto runs too")
    args = ap.parse_args(argv)
    global PYCACHE
    import numpy as np

    from lineup.meshio import load_mesh
    from lineup.spectral import BasisCache, prepare_prototypes, style_lineup
    from lineup.store import LocalStore

    style_f, proto_f = cars()
    tmp = Path(tempfile.mkdtemp(prefix="lineup-bench-cached-"))
    PYCACHE = tmp / "pycache"
    cache_dir = (args.cache or tmp / "cache").resolve()
    out = tmp / "out.glb"
    t0 = time.perf_counter()
    cli(style_f, proto_f, "exact", cache_dir, out)  # prepares (a no-op when cached)
    print(f"prepare (route exact, 5 x 3000 modes; 0 s of solves when cached): "
          f"{time.perf_counter() - t0:.1f} s", flush=True)
    load0 = os.getloadavg()
    rows = {}
    for route in ("auto", "exact", "fast"):
        cli(style_f, proto_f, route, cache_dir, out)  # warm the page cache
        rows[route] = [cli(style_f, proto_f, route, cache_dir, out)
                       for _ in range(args.repeat)]
    before = None
    if args.before is not None:
        repo = args.before.resolve()
        cli(style_f, proto_f, "auto", cache_dir, out, repo)
        before = [cli(style_f, proto_f, "auto", cache_dir, out, repo)
                  for _ in range(args.repeat)]
    # in process
    style = load_mesh(style_f)
    protos = {f.stem[:8]: load_mesh(f) for f in proto_f}
    cache = BasisCache(LocalStore(cache_dir))
    inproc, members = {}, {}
    for route in ("exact", "auto", "fast"):
        times = []
        for _ in range(args.repeat):
            t = time.perf_counter()
            members[route] = style_lineup(style, protos, method="spectral-shared", route=route,
                                          cache=cache)
            times.append(time.perf_counter() - t)
        inproc[route] = statistics.median(times)

    def dev(route: str) -> float:
        return max(float(np.abs(a.mesh.vertices - b.mesh.vertices).max()) / b.mesh.diagonal
                   for a, b in zip(members[route], members["exact"], strict=True))

    info = members["auto"][0].extras
    # a cache without a covering basis: only what prepare_prototypes stores
    small = BasisCache(LocalStore(tmp / "prepared-only"))
    prepare_prototypes(protos, method="spectral-shared", cache=small)
    t = time.perf_counter()
    uncovered = style_lineup(style, protos, method="spectral-shared", cache=small)
    t_uncovered = time.perf_counter() - t
    load1 = os.getloadavg()
    base = statistics.median(w for w, _ in rows["fast"])
    base_cpu = statistics.median(c for _, c in rows["fast"])
    print(f"\nload average before {load0[0]:.1f}, after {load1[0]:.1f} (1 min); "
          f"{os.cpu_count()} cores; median of {args.repeat}\n")
    print("| route asked | route taken (reason) | whole CLI run: wall s | CPU s | "
          "wall / fast's | CPU / fast's | in process s | max deviation from exact "
          "(of the diagonal) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for route in ("auto", "exact", "fast"):
        m = members[route][0].extras
        wall = statistics.median(w for w, _ in rows[route])
        cpu = statistics.median(c for _, c in rows[route])
        print(f"| {route} | {m.get('route')} ({m.get('reason')}) | {wall:.2f} | {cpu:.2f} | "
              f"{wall / base:.2f} | {cpu / base_cpu:.2f} | {inproc[route]:.3f} | "
              f"{dev(route):.1e} |")
    if before is not None:
        wall = statistics.median(w for w, _ in before)
        cpu = statistics.median(c for _, c in before)
        print(f"| auto, the code of {args.before} (before) | - | {wall:.2f} | {cpu:.2f} | "
              f"{wall / base:.2f} | {cpu / base_cpu:.2f} | - | - |")
    u = uncovered[0].extras
    print(f"| auto, no covering basis (prepared only) | {u.get('route')} ({u.get('reason')}, "
          f"degree {u.get('degree')}, estimate {u.get('error_estimate', 0):.1e}) | - | - | - "
          f"| - | {t_uncovered:.3f} | - |")
    print(f"\nauto's route info: route {info.get('route')}, reason {info.get('reason')}, "
          f"error_estimate {info.get('error_estimate')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
