"""How much memory a job will need, said when it is submitted, and what a worker has.

Each kind has a memory model from the request's parameters and the input meshes'
sizes only (no computation), built from the stages the job runs and measured here
(``bench/estimates.py`` compares it with the peak each case really reached):

* **meshes** in memory: float64 vertices and int64 faces and one working copy per
  mesh held (:func:`mesh_bytes`);
* **the operator** (cotangent Laplacian + mass, ~7 nonzeros per row, built through COO
  and CSC copies): :data:`OPERATOR_BYTES_PER_VERTEX`;
* **an eigensolve** of ``k`` modes on ``n`` vertices: shift-invert Lanczos
  (:func:`lineup.spectral.basis.eigsh_bytes`: ARPACK's ``n x ncv`` work arrays, the
  vectors and the sparse LU), or the **dense route** (``k > 0.1 n`` or ``n <= 400``:
  ``numpy.linalg.eigh`` holds three ``n x n`` float64 matrices at its peak, ``24 n^2``
  bytes: 0.9 GB at ``n = 6082``); a ramp or band that reaches the top of the spectrum
  is the dense route with ``k = n``;
* **bases held**: a line-up keeps every member's ``n x k`` basis (8 bytes a value);
* **the fit** of a style of another connectivity (:data:`FIT_BYTES_PER_VERTEX`);
* **a stylization**: torch and the network (:data:`TORCH_BYTES`) plus, per content
  vertex, the resampling, the transfer's solve and the result
  (:data:`STYLIZE_BYTES_PER_VERTEX`, ~24 kB measured; the 2000-face working mesh's
  activations are in the fixed part).

Every estimate includes the worker's own fixed cost (:data:`JOB_FIXED_BYTES`: the
imports a job pulls in beyond an idle pool process). At submit the API refuses a job
whose estimate is over :func:`worker_budget` (413 ``job-too-large``, naming the
estimate and what to change); the worker runs each job under a cap of
:func:`job_cap` (a little above its estimate, never above the budget), so a wrong
estimate fails that job (``job-exceeded-memory``) instead of the machine.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

from jobs.estimates import filtered_modes, level_size, mix_level_size, paper_head_top
from lineup.spectral.basis import choose_solver, eigsh_bytes
from lineup.spectral.weights import MixWeights

MIB = 2**20

#: What a job adds to an idle pool process before its own data: numpy/scipy work
#: arrays, trimesh, the store's buffers, a GLB being written: in a warm process a basis
#: of 100 modes of the car peaked at 83 MB in all, a default line-up at 61 MB
#: (bench/estimates.py).
JOB_FIXED_BYTES = 48 * MIB
#: The cotangent Laplacian and mass of one mesh with their COO / CSC copies.
OPERATOR_BYTES_PER_VERTEX = 1_200
#: A fit's working set per vertex of the input and the template (targets, k-d trees,
#: the prior's modes): a 24k-vertex car onto the 6k template peaked at 97 MB in a warm
#: process (bench/estimates.py); 300 MB RSS with the imports for 98k (docs/fit.md).
FIT_BYTES_PER_VERTEX = 1_000
FIT_FIXED_BYTES = 32 * MIB
#: torch, the MeshNet weights and the 2000-face working mesh's activations and grads
#: (importing lineup.neural.stylize: 68 MB).
TORCH_BYTES = 160 * MIB
#: per content vertex: resampling, the facet / thin-plate transfer and the result mesh,
#: measured 25.7 / 21.2 / 23.7 kB a vertex on the car and its subdivisions (6k, 24k,
#: 97k vertices); the 1.82 M-vertex instanced car grew a worker past 20 GB.
STYLIZE_BYTES_PER_VERTEX = 24_000
#: A basis stored in the cache: its float32 copy and the npz writer's buffers (dense
#: k = 5000 of the car peaked 1456 MB against 1251 MB without them).
STORED_BYTES_PER_VALUE = 8
#: Faces per vertex of a closed triangle mesh (Euler: F ~ 2V); the estimates use the
#: real face count when the catalogue has it.
FACES_PER_VERTEX = 2

#: The cap a worker sets on a job: this factor over the estimate plus a fixed slack.
CAP_FACTOR = 1.5
CAP_SLACK_BYTES = 256 * MIB
#: Share of the machine's (or the cgroup's) memory the workers may use between them.
MACHINE_SHARE = 0.75


@dataclass(frozen=True)
class MemoryEstimate:
    """Peak bytes of one job, and the stage that decides it (for the 413's message)."""

    bytes: int
    stage: str
    #: what would make the job smaller, said when it is refused
    advice: str = ""
    parts: dict[str, int] = field(default_factory=dict)


def mesh_bytes(n: int, faces: int | None = None) -> int:
    """A mesh a job holds: float64 vertices and int64 faces, and one working copy (the
    parse's larger peak, :func:`~lineup.meshio.limits.estimate_load_bytes`, is the
    upload's, paid by the API's parse child)."""
    m = faces if faces is not None else FACES_PER_VERTEX * n
    return 2 * (24 * n + 24 * m)


def solve_bytes(n: int, k: int, eigensolver: str = "auto") -> int:
    """Peak bytes of one eigensolve of ``k`` modes on ``n`` vertices (route as chosen)."""
    k = max(1, min(int(k), n))
    used = choose_solver(k, n) if eigensolver == "auto" else eigensolver
    if used == "dense" or k >= n - 1:
        return 24 * n * n + 8 * n * k
    return eigsh_bytes(n, k, 7 * n)


def basis_job_bytes(n: int, k: int, eigensolver: str = "auto") -> int:
    """A basis computed and stored: the mesh, the operator, the solve and the cache's
    float32 copy with its compression buffers."""
    return (mesh_bytes(n) + OPERATOR_BYTES_PER_VERTEX * n + solve_bytes(n, k, eigensolver)
            + STORED_BYTES_PER_VALUE * n * min(k, n))


def _spectral(n: int, params: dict[str, Any], members: int, *, fit_n: int | None
              ) -> MemoryEstimate:
    """A line-up or a mix: the largest of its solves, with the members' bases held.

    The route is costed as :func:`jobs.estimates.spectral_estimate` costs it: ``auto``
    and ``fast`` solve the style only up to its band's lower edge (+ the ramp) where
    the band needs more than ``FAST_EXACT_MAX_K`` modes (the filter works on a few
    vectors); a band reaching the top is then ``k = n``, the dense route."""
    method = params.get("method") or "spectral"
    if method == "mean":
        meshes = (members + 1) * 2 * mesh_bytes(n)
        return MemoryEstimate(JOB_FIXED_BYTES + meshes, f"{members + 1} meshes of {n} "
                              "vertices", "use fewer members or a smaller mesh")
    w = MixWeights.parse(params.get("weights") or {})
    level = mix_level_size(n, params)
    kc, ks = w.content(level).k, w.style(level).k
    route = params.get("route", params.get("solver", "auto"))
    # the style's exact modes as the route runs them (auto with a ramp solves its
    # whole band: costing it as filtered would estimate it far too low)
    k_fast = filtered_modes(w, level, route)
    k_style = min(level, k_fast) if k_fast is not None else ks
    own_style = method in ("spectral", "spectral-combinatorial")
    proto_k = kc if method == "spectral" else max(kc, ks)
    k = max(proto_k, k_style if own_style else 0, 1)
    solve = solve_bytes(level, k) + STORED_BYTES_PER_VALUE * level * k
    held = 8 * level * (proto_k * members + (k_style if own_style else 0))
    meshes = (members + 1) * 2 * mesh_bytes(n)  # inputs and their results
    parts = {"meshes": meshes, "eigensolve": solve, "bases": held,
             "operator": OPERATOR_BYTES_PER_VERTEX * level}
    if fit_n:
        parts["fit"] = FIT_FIXED_BYTES + FIT_BYTES_PER_VERTEX * (fit_n + n)
    total = JOB_FIXED_BYTES + meshes + max(solve + held + parts["operator"],
                                           parts.get("fit", 0))
    dense = choose_solver(k, level) == "dense" and k > 400
    stage = (f"a dense eigensolve of {k} modes on {level} vertices" if dense
             else f"{k} modes of {members + 1} meshes of {level} vertices")
    advice = ("narrow the bands or the ramp (weights): a band reaching the top of the "
              "spectrum is a dense solve of every mode" if dense
              else "use fewer members or a smaller mesh")
    return MemoryEstimate(int(total), stage, advice, parts)


def memory_estimate(kind: str, params: dict[str, Any], n: int | None, *,
                    members: int = 1, fit_n: int | None = None,
                    content_vertices: int | None = None) -> MemoryEstimate | None:
    """The memory model of one job (None where there is none: test kinds, no sizes).

    ``n``: vertices of the mesh the job's solves run on (the style / content / mesh);
    ``members``: prototypes or contents; ``fit_n``: vertices of a style that must be
    fitted first (another connectivity than the family's); ``content_vertices``: a
    stylization's contents, summed is not needed -- the largest decides, one at a time.
    """
    if kind == "stylization":
        nv = content_vertices or n or 0
        total = JOB_FIXED_BYTES + TORCH_BYTES + STYLIZE_BYTES_PER_VERTEX * nv
        return MemoryEstimate(int(total), f"stylizing a {nv}-vertex mesh",
                              "simplify the content mesh (fewer vertices)",
                              {"torch": TORCH_BYTES, "content": STYLIZE_BYTES_PER_VERTEX * nv})
    if n is None or n < 1:
        return None
    if kind in ("lineup", "mix"):
        return _spectral(n, params, members if kind == "lineup" else 1, fit_n=fit_n)
    if kind == "basis":
        k = int(params.get("k") or 100)
        level = n
        if params.get("level", "auto") == "auto":
            level = level_size(n, params.get("band_top") or k)
        solve = basis_job_bytes(level, k, params.get("eigensolver") or "auto")
        dense = solve_bytes(level, k, params.get("eigensolver") or "auto") >= 24 * level**2
        return MemoryEstimate(
            JOB_FIXED_BYTES + mesh_bytes(n) + solve,
            f"{min(k, level)} modes of a {level}-vertex mesh"
            + (" (a dense solve)" if dense else ""),
            "ask for fewer modes (k)")
    if kind == "prototype-set":
        k = int(params.get("k") or 100)
        level = level_size(n, paper_head_top(n))
        total = JOB_FIXED_BYTES + members * mesh_bytes(n) + basis_job_bytes(level, k) \
            + 8 * level * k * members
        return MemoryEstimate(int(total), f"{members} bases of {k} modes",
                              "use fewer members or fewer modes")
    if kind == "fit":
        total = JOB_FIXED_BYTES + FIT_FIXED_BYTES + FIT_BYTES_PER_VERTEX * (n + (fit_n or n))
        return MemoryEstimate(int(total), f"fitting a {n}-vertex mesh",
                              "simplify the mesh (fewer vertices)")
    return None


def job_cap(estimate_bytes: int | None, budget: int) -> int:
    """The data cap a worker sets on a job: :data:`CAP_FACTOR` x its estimate plus
    :data:`CAP_SLACK_BYTES`, never above ``budget`` (no estimate: the budget)."""
    if estimate_bytes is None:
        return budget
    return min(budget, int(CAP_FACTOR * estimate_bytes) + CAP_SLACK_BYTES)


def machine_memory_bytes() -> int:
    """This machine's memory, or its cgroup's limit where that is lower (v2 or v1)."""
    total = _meminfo_total()
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(path) as fh:
                raw = fh.read().strip()
        except OSError:
            continue
        if raw.isdigit() and 0 < int(raw) < total:
            total = int(raw)
    return total


def _meminfo_total() -> int:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemTotal:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    pages = os.sysconf("SC_PHYS_PAGES") if hasattr(os, "sysconf") else 0
    return int(pages * os.sysconf("SC_PAGE_SIZE")) if pages > 0 else 8 * 2**30


def worker_budget(worker_memory_bytes: int | None, worker_concurrency: int) -> int:
    """Bytes one job may use: the setting, else :data:`MACHINE_SHARE` of the machine's
    (or cgroup's) memory divided among the worker's processes."""
    if worker_memory_bytes:
        return int(worker_memory_bytes)
    return int(MACHINE_SHARE * machine_memory_bytes() / max(1, worker_concurrency))


def gib(b: float) -> str:
    """``b`` bytes in GB for a message (two decimals, at least 0.01)."""
    return f"{max(b / 2**30, 0.01):.2f} GB" if math.isfinite(b) else "?"
