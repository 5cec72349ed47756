"""``lineup doctor``: the version, the numeric libraries and the thread policy.

What a bug report needs about the machine: the lineup, Python, numpy, scipy and torch
versions (torch found, not imported: a diagnostic costs no 3-6 s), and the thread
policy this process applied (:mod:`lineup.threads`: the usable cores from the
affinity and the cgroup quota, the reserved core, the jobs at once, the threads per
job, and the BLAS / OpenMP pools as threadpoolctl sees them). ``--jobs N`` shows the
policy of a worker of ``N`` processes; ``--json`` prints it as one JSON document.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import json
import platform
from typing import Any

from .. import __version__
from ._common import EXIT_OK


def report(jobs: int = 1) -> dict[str, Any]:
    """The diagnostic as data (see the module docstring)."""
    from ..threads import apply_thread_policy, current_policy, describe, plan_threads

    libs: dict[str, str | None] = {}
    for name in ("numpy", "scipy", "threadpoolctl", "torch"):
        try:
            libs[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            libs[name] = None
    libs["torch"] = libs["torch"] if importlib.util.find_spec("torch") else None
    if current_policy() is None:
        apply_thread_policy(1)
    threads = describe()
    if jobs != 1:
        worker = plan_threads(jobs).as_dict()
        worker.pop("applied")
        threads["with_jobs"] = worker
    return {"lineup": __version__, "python": platform.python_version(),
            "platform": platform.platform(), "libraries": libs, "threads": threads}


def cmd_doctor(args: argparse.Namespace) -> int:
    data = report(args.jobs)
    if args.json:
        print(json.dumps(data, indent=1))
        return EXIT_OK
    t = data["threads"]
    print(f"lineup {data['lineup']} (Python {data['python']}, {data['platform']})")
    print("libraries: " + ", ".join(f"{k} {v or 'absent'}" for k, v in data["libraries"].items()))
    quota = "none" if t["cgroup_quota"] is None else f"{t['cgroup_quota']:g} CPUs"
    print(f"cores: {t['cores']} usable (affinity {t['affinity']}, cgroup quota {quota}), "
          f"{t['reserved']} reserved")
    print(f"threads per job: {t['threads']} for {t['jobs_at_once']} job(s) at once "
          f"[{t['source']}; LINEUP_THREADS overrides]")
    pools = ", ".join(f"{p['internal_api']} {p['num_threads']}" for p in t["pools"]) or "none"
    print(f"loaded pools: {pools}; torch: "
          + ("not imported (reads OMP_NUM_THREADS when it is)" if t["torch"] is None
             else f"{t['torch']['intra_op']} intra-op, {t['torch']['inter_op']} inter-op"))
    if "with_jobs" in t:
        w = t["with_jobs"]
        print(f"a worker of {w['jobs_at_once']} processes: {w['threads']} thread(s) each")
    return EXIT_OK


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``doctor``."""
    p = sub.add_parser("doctor", help="versions and the CPU thread policy",
                       description="Print the lineup / Python / numpy / scipy / torch "
                       "versions and the thread policy (usable cores, threads per job).")
    p.add_argument("--jobs", type=int, default=1,
                   help="also show the policy for a worker of this many processes")
    p.add_argument("--json", action="store_true", help="one JSON document")
    p.set_defaults(func=cmd_doctor)
