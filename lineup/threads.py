"""The thread policy: how many CPU threads torch, BLAS and OpenMP may use in a process.

Why: every numeric library starts one thread per core it sees, and a process that
runs several jobs at once (a worker pool), or shares its cores with another busy
process, then has more runnable threads than cores. Threads that synchronise after
every small operation (torch's intra-op OpenMP regions, OpenBLAS) then wait for a
sibling that the scheduler has put aside: a stylize step of a 2000-face mesh cost
0.3 s instead of 0.067 s that way, and a whole run 162 s instead of 27 s.

The rule (:func:`plan_threads`):

1. **cores this process may use** = the CPUs of its affinity mask
   (``os.sched_getaffinity``), capped by the cgroup CPU quota when one is set
   (cgroup v2 ``cpu.max``, v1 ``cpu.cfs_quota_us / cpu.cfs_period_us``; a quota of
   1.5 CPUs counts as 1 core -- a second thread would be throttled), at least 1;
2. **threads per job** = ``(cores - reserved) // jobs_at_once``, at least 1, where
   ``jobs_at_once`` is the jobs that run at once (the worker's concurrency; 1 for a
   command-line run) and ``reserved`` (:func:`reserved_cores`) is one core left to
   everything else on a machine of up to 4 cores (the worker's main process, the API,
   Redis, a neighbour's process), none on larger ones: never more threads in all than
   cores;
3. an **override** (``LINEUP_THREADS``, or an explicit argument) replaces the result
   of 2, still capped at the cores.

Why the reserved core: a thread that waits at a barrier for a sibling the scheduler
put aside loses a whole time slice, and the neural steps are hundreds of small
parallel regions. On the shared 2-core machine (load 4-7) a 30-step stylize of Spot
took 1.2-1.9 s per step with 2 threads and 0.12-0.34 s with one (bench/threads.py,
docs/neural.md "Threads"); on a quiet machine the second thread gains at most ~1.8x.
The loss on a busy machine is 10x, the gain on a quiet one under 2x: on small machines
the policy leaves the last core free. ``LINEUP_THREADS=2`` takes it back.

:func:`apply_thread_policy` sets it once per process: ``OMP_NUM_THREADS`` /
``MKL_NUM_THREADS`` / ``OPENBLAS_NUM_THREADS`` / ... in ``os.environ`` (libraries
loaded later and child processes read them), the BLAS / OpenMP pools already loaded
through threadpoolctl, and torch's intra- and inter-op threads when torch is already
imported (it is never imported for this: torch reads ``OMP_NUM_THREADS`` when it is
imported later). :func:`current_policy` / :func:`describe` report what was set (for
diagnostics).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from collections.abc import Mapping, MutableMapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

#: Environment variables that size the thread pools of OpenMP and the BLAS libraries
#: (read when a library is loaded, so they reach later imports and child processes).
THREAD_ENV_VARS = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "BLIS_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
)

#: The override: a thread count per job (still capped at the cores).
OVERRIDE_ENV = "LINEUP_THREADS"

CGROUP_ROOT = Path("/sys/fs/cgroup")


# ------------------------------------------------------------------ pure functions


def parse_cpu_max(text: str) -> float | None:
    """CPUs allowed by a cgroup v2 ``cpu.max`` (``"<quota> <period>"``, quota ``max``
    for none); ``None`` when unlimited or unreadable."""
    parts = text.split()
    if not parts or parts[0] == "max":
        return None
    try:
        quota = int(parts[0])
        period = int(parts[1]) if len(parts) > 1 else 100_000
    except ValueError:
        return None
    if quota <= 0 or period <= 0:
        return None
    return quota / period


def parse_cfs_quota(quota_text: str, period_text: str) -> float | None:
    """CPUs allowed by cgroup v1 ``cpu.cfs_quota_us`` / ``cpu.cfs_period_us``
    (quota ``-1`` for none); ``None`` when unlimited or unreadable."""
    try:
        quota = int(quota_text.strip())
        period = int(period_text.strip())
    except ValueError:
        return None
    if quota <= 0 or period <= 0:
        return None
    return quota / period


def _cgroup_dirs(proc_cgroup: str, root: Path) -> tuple[list[Path], list[Path]]:
    """Candidate v2 and v1 (cpu controller) directories of this process's cgroup,
    its own first, then each ancestor up to the mount (a parent's quota binds too)."""
    v2: list[Path] = []
    v1: list[Path] = []
    for line in proc_cgroup.splitlines():
        hier, _, rest = line.partition(":")
        controllers, _, path = rest.partition(":")
        if not hier:
            continue
        rel = path.strip().lstrip("/")
        chain = []
        p = Path(rel) if rel else Path()
        while True:
            chain.append(p)
            if p == Path() or p == p.parent:
                break
            p = p.parent
        if hier == "0" and controllers == "":
            v2.extend(root / c for c in chain)
        elif "cpu" in controllers.split(","):
            for mount in (controllers, "cpu", "cpu,cpuacct", "cpuacct,cpu"):
                base = root / mount
                v1.extend(base / c for c in chain)
    return v2, v1


def cgroup_cpu_limit(root: str | Path = CGROUP_ROOT, proc_cgroup: str | None = None
                     ) -> float | None:
    """The tightest CPU quota of this process's cgroup and its ancestors, in CPUs
    (``2.0`` = two cores' worth), or ``None`` when there is none.

    ``root`` is the cgroup mount, ``proc_cgroup`` the text of ``/proc/self/cgroup``
    (both for tests: fixture trees).
    """
    root = Path(root)
    if proc_cgroup is None:
        try:
            proc_cgroup = Path("/proc/self/cgroup").read_text()
        except OSError:
            proc_cgroup = "0::/\n"
    v2, v1 = _cgroup_dirs(proc_cgroup, root)
    limits: list[float] = []
    for d in v2:
        try:
            got = parse_cpu_max((d / "cpu.max").read_text())
        except OSError:
            continue
        if got is not None:
            limits.append(got)
    for d in v1:
        try:
            got = parse_cfs_quota((d / "cpu.cfs_quota_us").read_text(),
                                  (d / "cpu.cfs_period_us").read_text())
        except OSError:
            continue
        if got is not None:
            limits.append(got)
    return min(limits) if limits else None


def affinity_cores() -> int:
    """CPUs in this process's affinity mask (``os.cpu_count()`` where there is none)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


def usable_cores(affinity: int, quota: float | None) -> int:
    """Cores this process may keep busy: the affinity capped by the quota (rounded
    down: 1.5 CPUs of quota keep one thread busy, a second would be throttled)."""
    cores = max(1, int(affinity))
    if quota is not None:
        cores = min(cores, max(1, math.floor(quota + 1e-9)))
    return cores


#: Machines of up to this many usable cores keep one core out of the division.
SMALL_MACHINE_CORES = 4


def reserved_cores(cores: int) -> int:
    """Cores kept out of the division: 1 on machines of 2 to ``SMALL_MACHINE_CORES``
    cores, else 0 (see the module docstring)."""
    return 1 if 2 <= cores <= SMALL_MACHINE_CORES else 0


def threads_per_job(cores: int, jobs_at_once: int) -> int:
    """The division rule: ``(cores - reserved_cores(cores)) // jobs_at_once``, at least 1."""
    usable = int(cores) - reserved_cores(int(cores))
    return max(1, usable // max(1, int(jobs_at_once)))


def parse_override(value: str | int | None) -> int | None:
    """``LINEUP_THREADS``: a positive integer, else ``None`` (empty, ``0``, ``auto``)."""
    if value is None:
        return None
    if isinstance(value, int):
        return value if value > 0 else None
    text = value.strip().lower()
    if text in ("", "0", "auto"):
        return None
    try:
        n = int(text)
    except ValueError:
        raise ValueError(f"{OVERRIDE_ENV} must be a positive integer or 'auto', "
                         f"got {value!r}") from None
    if n < 0:
        raise ValueError(f"{OVERRIDE_ENV} must be a positive integer or 'auto', got {value!r}")
    return n or None


@dataclass
class ThreadPolicy:
    """What the policy decided (and, after :func:`apply_thread_policy`, what it set)."""

    #: CPUs of the affinity mask
    affinity: int
    #: cgroup CPU quota in CPUs, ``None`` without one
    cgroup_quota: float | None
    #: cores this process may use (affinity capped by the quota)
    cores: int
    #: jobs that run at once in this process's group (worker concurrency)
    jobs_at_once: int
    #: threads each job (each pool process) uses: torch intra-op, BLAS, OpenMP
    threads: int
    #: ``policy`` (the division rule) or ``override`` (LINEUP_THREADS / an argument)
    source: str
    #: what was set: env vars, the threadpoolctl pools seen, torch (after apply)
    applied: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def summary(self) -> str:
        quota = "none" if self.cgroup_quota is None else f"{self.cgroup_quota:g}"
        return (f"{self.threads} thread(s) per job: {self.cores} core(s) (affinity "
                f"{self.affinity}, cgroup quota {quota}), {reserved_cores(self.cores)} "
                f"reserved, {self.jobs_at_once} job(s) at once [{self.source}]")


def plan_threads(jobs_at_once: int = 1, *, override: int | str | None = None,
                 affinity: int | None = None, quota: float | None | str = "detect",
                 environ: Mapping[str, str] | None = None) -> ThreadPolicy:
    """The policy for a process that runs ``jobs_at_once`` jobs at once (no side effect).

    ``override`` (else ``$LINEUP_THREADS``) replaces the division; ``affinity`` and
    ``quota`` default to this process's (for tests).
    """
    env = os.environ if environ is None else environ
    aff = affinity_cores() if affinity is None else max(1, int(affinity))
    q = cgroup_cpu_limit() if quota == "detect" else quota
    cores = usable_cores(aff, q)  # type: ignore[arg-type]
    jobs = max(1, int(jobs_at_once))
    forced = parse_override(override if override is not None else env.get(OVERRIDE_ENV))
    if forced is not None:
        return ThreadPolicy(aff, q, cores, jobs, min(forced, cores), "override")  # type: ignore[arg-type]
    return ThreadPolicy(aff, q, cores, jobs, threads_per_job(cores, jobs), "policy")  # type: ignore[arg-type]


# ------------------------------------------------------------------ applying it

_CURRENT: ThreadPolicy | None = None
#: the threadpoolctl limiter of the last apply (its ``restore_original_limits()`` undoes it)
_LIMITER: Any = None


def set_thread_env(threads: int, environ: MutableMapping[str, str] | None = None) -> None:
    """``OMP_NUM_THREADS`` & co. = ``threads`` (for libraries loaded later, children)."""
    env = os.environ if environ is None else environ
    for name in THREAD_ENV_VARS:
        env[name] = str(threads)


def _limit_pools(threads: int) -> list[dict[str, Any]]:
    """Limit every BLAS / OpenMP pool loaded now; the pools threadpoolctl then sees."""
    global _LIMITER
    try:
        from threadpoolctl import threadpool_info, threadpool_limits
    except ImportError:  # pragma: no cover - a dependency of the library
        return []
    _LIMITER = threadpool_limits(limits=threads)
    return [{k: info.get(k) for k in ("user_api", "internal_api", "prefix", "num_threads")}
            for info in threadpool_info()]


def _set_torch(threads: int, interop: int) -> dict[str, Any] | None:
    """torch's intra-/inter-op threads, only when torch is imported already."""
    torch = sys.modules.get("torch")
    if torch is None or not hasattr(torch, "set_num_threads"):
        return None
    torch.set_num_threads(threads)
    # fails once inter-op work has started (or it was set before): keep what is
    with contextlib.suppress(RuntimeError):
        torch.set_num_interop_threads(interop)
    return {"intra_op": int(torch.get_num_threads()),
            "inter_op": int(torch.get_num_interop_threads())}


def apply_thread_policy(jobs_at_once: int = 1, *, override: int | str | None = None
                        ) -> ThreadPolicy:
    """Plan (:func:`plan_threads`) and set the policy for this process; returns it.

    Sets the thread env vars, limits the loaded BLAS / OpenMP pools (threadpoolctl),
    and torch's threads if torch is imported (intra-op = the threads, inter-op = 1:
    Lineup runs no inter-op parallel work). Call it once at process start (a CLI run,
    a worker pool process, the API); calling it again replaces the previous one.
    """
    global _CURRENT
    policy = plan_threads(jobs_at_once, override=override)
    set_thread_env(policy.threads)
    policy.applied = {
        "env": {name: os.environ[name] for name in THREAD_ENV_VARS},
        "pools": _limit_pools(policy.threads),
        "torch": _set_torch(policy.threads, 1),
    }
    _CURRENT = policy
    return policy


def torch_follows_policy() -> dict[str, Any] | None:
    """Set torch's threads to the policy in force, once per policy (call it after
    ``import torch``: the library's torch entry points do). Torch reads
    ``OMP_NUM_THREADS`` for its intra-op pool when it is imported, but its inter-op
    pool is one per core unless set; a policy applied before torch was imported is
    completed here. No policy applied: nothing (a library caller keeps torch's own)."""
    policy = _CURRENT
    if policy is None or "torch" not in sys.modules:
        return None
    if policy.applied.get("torch") is None:
        policy.applied["torch"] = _set_torch(policy.threads, 1)
    return policy.applied["torch"]


def current_policy() -> ThreadPolicy | None:
    """The policy :func:`apply_thread_policy` set in this process, if any."""
    return _CURRENT


def describe(jobs_at_once: int = 1) -> dict[str, Any]:
    """The policy in force (or the one :func:`plan_threads` would choose) and the
    live thread counts of the loaded pools and of torch, as JSON-able data."""
    policy = _CURRENT or plan_threads(jobs_at_once)
    out = policy.as_dict()
    out.pop("applied")
    out["reserved"] = reserved_cores(policy.cores)
    out["set"] = _CURRENT is not None
    try:
        from threadpoolctl import threadpool_info

        out["pools"] = [{k: i.get(k) for k in ("user_api", "internal_api", "num_threads")}
                        for i in threadpool_info()]
    except ImportError:  # pragma: no cover
        out["pools"] = []
    torch = sys.modules.get("torch")
    out["torch"] = ({"intra_op": int(torch.get_num_threads()),
                     "inter_op": int(torch.get_num_interop_threads())}
                    if torch is not None and hasattr(torch, "get_num_threads") else None)
    return out
