"""How long a job will take, said when it is submitted: ``estimated_seconds``.

The estimate is the sum of the predicted costs of the job's stages: its eigensolves
(:func:`lineup.spectral.basis.predict_seconds`, the measured cost model ``eigsh ~ n k^2``,
``dense ~ n^3``; a band or ramp past the prototypes' cached modes recomputes their
bases, dense at ``k = n``), the fit of a style of another connectivity
(:func:`fit_seconds`), a stylization's steps and per-vertex stages, plus small measured
constants for everything else, from the request's parameters and the input meshes'
sizes only (no computation); ``bench/estimates.py`` compares it with the actual. It is
the quiet-machine figure: under load the same solves took 2-13x longer here
(docs/queue.md), which is why the public number is called an estimate and the progress
keeps moving past it.

A long estimate comes with a note naming what is faster, when there is something:
``solver="fast"`` (the Chebyshev filter: no eigenvectors above the band's lower edge)
or ``method="spectral-shared"`` (only the prototypes' cached bases).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from lineup.neural.params import SECONDS_PER_FACE_ITERATION
from lineup.spectral import multilevel
from lineup.spectral.basis import predict_seconds
from lineup.spectral.mixing import FAST_EXACT_MAX_K, fast_split
from lineup.spectral.weights import MixWeights

#: an estimate longer than this comes with a note (and the studio shows it up front)
LONG_SECONDS = 30.0
#: measured here: a mix of two cars whose bases were cached took 0.03 s in all, loading
#: both, mixing, the GLB and the member files (bench/estimates.py, load 4.9, reference
#: slowness 0.85): ~0.02 s fixed, ~0.03 s a member of ~6k vertices (0.2 s / 0.05 s
#: before made that job 0.25 s, 8x its actual); a neural Adam step on a 2000-face mesh
#: ~ 0.03 s (bench/neural_timing.py: 300 steps in 8-12 s)
MIX_MEMBER_S = 0.03
NEURAL_STEP_S = 0.033
FIXED_S = 0.02  # loading inputs, writing results
#: one fine member's prolongation, GLB and member files, per vertex: re-measured
#: 2026-12-24 at load 1.6-2.1 through the service (bench/scale_service.py --sizes 1.6M
#: --lineup-only, after the GLB writer's column-wise bounds and shared indices): five
#: 1.56M-vertex members' line-up GLB 1.17-1.66 s, member GLBs 0.34-0.59 s, their
#: prolongation ~0.3 s and reads ~0.5 s, 0.47-0.6 s a member, 3.0-3.9e-7 s per vertex.
#: (3.6e-6 before: 6.7 s + 21 s of GLB at load 7-8 with the older writer, which
#: estimated that line-up at 28.6 s against 3.2-3.7 s.)
MEMBER_S_PER_VERTEX = 3.5e-7
#: a prototype set's work besides its bases, per fine vertex: reading the members and
#: finding (or restricting to) the family's level -- 1.31 s of the 2.83 s that the
#: 1.56M subdivided family's set took at load 0.8 (bench/scale_service.py, same run as
#: above; its bases on the 6082-vertex level 1.5 s), 8.4e-7 s per vertex
SET_S_PER_VERTEX = 8e-7
#: the fast route's filters (Chebyshev / rational, lineup.spectral.filters: sparse LU
#: solves on the mix's mesh) for a style band past FAST_EXACT_MAX_K: 0.21-0.23 s of a
#: mix of the 6082-vertex car with the paper's bands [100, 3000), 0.37 s of the default
#: line-up's style term (bench/estimates.py with BENCH_PROFILE, one thread, slowness
#: 0.8; not costed before: a mix of two cached cars was estimated 0.05 s, took 0.25 s)
FAST_FILTER_S_PER_VERTEX = 4e-5
#: building a family's decimated level (decimation, the P / R fit; lineup.spectral.
#: multilevel.decimated_level), once per family and level, then stored: 0.55 s at 24k
#: vertices (bench/estimates.py with BENCH_PROFILE, reference slowness 2.5), 2.85 s /
#: 8.19 s at 97k / 389k (bench/band_top.py, load 5-6); alone, at load 1.5 (2026-12-24):
#: 0.19 / 1.00 / 6.44 s at 24k / 97k / 389k (7.8e-6 - 1.65e-5 s a vertex; a cold mix of
#: the 389k family took 7.6 s against 6.4 s estimated). Charged where the level is not
#: stored yet (``cached("level", top)``;
#: no answer: charged). A detected subdivision hierarchy needs no decimation, which the
#: catalogue does not know: its estimate is this much too high (1.56M vertices: +19 s).
LEVEL_S_PER_VERTEX = 1.2e-5
#: the fit of a style of another connectivity (lineup.fit): a fixed part (the frame's
#: four sign choices each scored by a short prior fit, the template's targets) and a
#: part per input vertex, through two measurements: 12.8 s for a 98k-vertex input
#: (docs/fit.md) and 3.8 s for the 24k-vertex car in its job at one thread
#: (bench/estimates.py, 2026-12-24, load 4.1, reference slowness 0.81; 4.0 s fixed
#: before made it 6.2 s, 0.61x)
FIT_FIXED_S = 2.5
FIT_S_PER_VERTEX = 9e-5
#: a stylization's work per content vertex beyond the Adam steps on the working mesh
#: (the transfer to the user's mesh: its sparse LU and closest points): 0.52 s for the
#: 6082-vertex car, 3.41 s for the 24k one (bench/estimates.py with BENCH_PROFILE,
#: one thread as a pool child has, load 2.0, reference slowness 0.9); the 3e-4 before
#: was measured with two threads on a loaded machine, where torch lost 3-10x
STYLIZE_S_PER_CONTENT_VERTEX = 1.5e-4
#: a stylization's fixed part per content in a warm pool process (resampling,
#: features, the style's Gram matrices, the GLB and the loss plot): 0.29 s / 0.44 s in
#: the same two profiles. The first stylization of a process also imports torch and
#: matplotlib (~2 s, the bench's warm-up); lineup.neural.params.SECONDS_PER_CONTENT
#: (3 s) is the CLI's, a whole process with those imports.
STYLIZE_S_PER_CONTENT = 0.5


@dataclass(frozen=True)
class Estimate:
    seconds: float
    note: str | None = None


def _weights(params: dict[str, Any]) -> MixWeights:
    return MixWeights.parse(params.get("weights") or {})


def level_size(n: int, top: int | None) -> int:
    """Vertices of the level a mix of ``n``-vertex meshes whose bands' heads need
    ``top`` modes runs on (:func:`lineup.spectral.multilevel.head_top`: a band-limited
    mix's top, a band to the top's lower edge): above ``MULTILEVEL_MIN_N`` every mix
    runs on a coarse level of about ``COARSE_MIN_MODES_RATIO`` x ``top`` vertices, at
    least ``DECIMATED_MIN_VERTICES`` (:mod:`lineup.spectral.multilevel`; a subdivision
    hierarchy's coarsest such level has up to 4x that, or fewer where its base is
    smaller: an estimate). ``None``: the mesh itself (``route="exact"``)."""
    if n <= multilevel.MULTILEVEL_MIN_N or top is None:
        return n
    return min(n, max(multilevel.DECIMATED_MIN_VERTICES,
                      multilevel.COARSE_MIN_MODES_RATIO * top))


def mix_level_size(n: int, params: dict[str, Any]) -> int:
    """:func:`level_size` of a line-up's or a mix's parameters: ``route="exact"`` mixes
    the mesh itself, any other route the level of its bands' heads (a band to the top
    included: only its low modes are solved there, its detail is the fine mesh's)."""
    if params.get("route", params.get("solver", "auto")) == "exact":
        return n
    return level_size(n, multilevel.head_top(_weights(params), n))


def paper_head_top(n: int) -> int | None:
    """The modes the paper's bands' heads need on an ``n``-vertex family (a prototype
    set's preparation level: :func:`level_size` of it); ``None`` for a family of at most
    ``MULTILEVEL_MIN_N`` vertices, which has no level -- and whose spectrum may end
    below the paper's bands (a 42-vertex family: the bands are the job's to clamp)."""
    if n <= multilevel.MULTILEVEL_MIN_N:
        return None
    return multilevel.head_top(MixWeights(), n)


def level_build_seconds(n: int, top: int | None, cached: Cached | None = None) -> float:
    """The decimated level's build in a job on ``n`` fine vertices whose bands' heads
    need ``top`` modes: 0 where it runs on the mesh itself or the level is stored."""
    if level_size(n, top) == n or top is None:
        return 0.0
    return 0.0 if cached is not None and cached("level", top) else LEVEL_S_PER_VERTEX * n


def filtered_modes(w: MixWeights, n: int, route: str) -> int | None:
    """The style's exact modes where its band is filtered (the fast route:
    :func:`lineup.spectral.mixing.fast_split`'s lower edge), ``None`` where the band is
    solved exactly: ``route="exact"``, a band that needs no filter (it reaches the top,
    it has at most ``FAST_EXACT_MAX_K`` modes, explicit weights), or ``auto`` with a
    ramp (its bound is for a hard cut: ``mixing.style_term`` solves such a band)."""
    if route not in ("fast", "auto") or (route == "auto" and w.ramp > 0):
        return None
    split = fast_split(w, n)
    return None if split is None else split[0]


def fit_seconds(n: int) -> float:
    """Seconds of one fit of an ``n``-vertex input onto the family's template."""
    return FIT_FIXED_S + FIT_S_PER_VERTEX * n


#: ``cached(role, k)``: whether the bases of a job's ``"style"`` or every one of its
#: ``"prototypes"`` (a mix's content) with ``k`` modes are stored already
Cached = Callable[[str, int], bool]


def spectral_estimate(
    n: int, params: dict[str, Any], *, prototypes: int, prototype_bases_ready: bool,
    bases_k: int | None = None, cached: Cached | None = None,
) -> Estimate:
    """A line-up (``prototypes`` > 0) or a mix (``prototypes`` = 1, content basis needed).

    route ``auto`` is costed as the fast route where the style band needs more
    than ``FAST_EXACT_MAX_K`` modes (auto keeps it unless its error estimate is too
    large); a large band-limited mix as its coarse level's solves plus the fine
    members' prolongation and output, which grow with ``n``. A solve whose basis
    ``cached`` says is stored is not counted (on the mesh itself only: a level's bases
    are another mesh's): a mix of two cached cars took 0.07 s against 0.9 s costed
    with both solves (bench/estimates.py).
    """
    method = params.get("method") or "spectral"
    per_member = max(MIX_MEMBER_S, MEMBER_S_PER_VERTEX * n)
    if method == "mean":
        return Estimate(FIXED_S + per_member * max(prototypes, 1))
    w = _weights(params)
    fine_n, n = n, mix_level_size(n, params)
    on_mesh = cached is not None and n == fine_n
    kc, ks = w.content(n).k, w.style(n).k
    # ``route`` (a record written before the rename: ``solver``, jobs.contract)
    route = params.get("route", params.get("solver", "auto"))
    own_style = method in ("spectral", "spectral-combinatorial")
    k_fast = filtered_modes(w, n, route)
    # auto takes the exact route where a stored basis covers the style band (the
    # style's own, or the content's in the shared mode: mixing.style_term, "cached")
    if k_fast is not None and route == "auto" and on_mesh and cached is not None \
            and cached("style" if own_style else "prototypes", ks):
        k_fast = None
    fast = k_fast is not None
    k_style = min(n, max(k_fast if k_fast is not None else ks, 1))
    style_ready = on_mesh and cached is not None and cached("style", k_style)
    style_s = predict_seconds(n, k_style) if own_style and not style_ready else 0.0
    proto_k = kc if method == "spectral" else max(kc, ks)
    # ready bases serve only the modes they have: a band past them (a huge ramp, the
    # whole spectrum) recomputes every member's basis, dense at k = n
    ready = prototype_bases_ready and (bases_k is None or bases_k >= proto_k)
    ready = ready or (on_mesh and cached is not None and cached("prototypes", min(n, proto_k)))
    proto_s = 0.0 if ready else prototypes * predict_seconds(n, proto_k)
    level_s = 0.0 if n == fine_n else level_build_seconds(
        fine_n, multilevel.head_top(w, fine_n), cached)
    filter_s = FAST_FILTER_S_PER_VERTEX * n if fast else 0.0
    total = (FIXED_S + level_s + style_s + filter_s + proto_s
             + per_member * max(prototypes, 1))
    note = None
    if total > LONG_SECONDS:
        if own_style and not fast and ks > FAST_EXACT_MAX_K:
            faster = spectral_estimate(fine_n, {**params, "route": "fast"},
                                       prototypes=prototypes,
                                       prototype_bases_ready=prototype_bases_ready,
                                       bases_k=bases_k, cached=cached)
            note = (f"about {total:.0f} s: the style band needs {ks} eigenvectors of a "
                    f"{n}-vertex mesh; route 'fast' (Chebyshev filter, deviation ~3e-4 of "
                    f"the diagonal) takes about {faster.seconds:.0f} s")
        elif own_style:
            note = (f"about {total:.0f} s of eigensolves; method='spectral-shared' uses only "
                    "the prototypes' bases")
        else:
            note = f"about {total:.0f} s of eigensolves"
    return Estimate(total, note)


def estimate(kind: str, params: dict[str, Any], n: int | None, *,
             members: int = 1, bases_ready: bool = False, bases_k: int | None = None,
             fit_n: int | None = None, content_vertices: int | None = None,
             cached: Cached | None = None) -> Estimate | None:
    """The estimate of one job, or None when there is none to give (test kinds).

    ``bases_k``: the modes of a prototype set's ready bases (ready when given);
    ``fit_n``: vertices of a style fitted onto the family first (its fit is a stage
    of the line-up's estimate); ``content_vertices``: a stylization's largest content;
    ``cached``: which of a line-up's or a mix's bases are stored (:data:`Cached`).
    """
    if kind == "stylization":
        return Estimate(FIXED_S + members * _stylize_seconds(params, content_vertices))
    if n is None or n < 1:
        return None
    if kind == "fit":
        return Estimate(FIXED_S + fit_seconds(n))
    if kind == "lineup":
        est = spectral_estimate(n, params, prototypes=members,
                                prototype_bases_ready=bases_ready or bases_k is not None,
                                bases_k=bases_k, cached=None if fit_n else cached)
        if fit_n:
            return Estimate(est.seconds + fit_seconds(fit_n), est.note)
        return est
    if kind == "mix":
        return spectral_estimate(n, params, prototypes=1, prototype_bases_ready=False,
                                 cached=cached)
    if kind == "basis":
        k = params.get("k") or 100
        level_s = 0.0
        if params.get("level", "auto") == "auto":
            top = params.get("band_top") or k
            level_s, n = level_build_seconds(n, top, cached), level_size(n, top)
        return Estimate(FIXED_S + level_s
                        + predict_seconds(n, k, params.get("eigensolver") or "auto"))
    if kind == "prototype-set":  # bases on the level of the paper's bands, as the job does
        top, fine_n = paper_head_top(n), n
        level_s, n = level_build_seconds(n, top, cached), level_size(n, top)
        return Estimate(FIXED_S + level_s + SET_S_PER_VERTEX * fine_n
                        + members * predict_seconds(n, params.get("k") or 100))
    return None


def _stylize_seconds(params: dict[str, Any], content_vertices: int | None) -> float:
    """One content: the neural model of :func:`lineup.neural.params.estimate_seconds`
    (iterations x working faces) or cubic's steps, plus the per-vertex stages."""
    steps = int(params.get("iterations", 300))  # the settings the caller gave, or defaults
    faces = int(params.get("target_faces", 2000))
    work = steps * faces * SECONDS_PER_FACE_ITERATION if params.get("method") != "cubic" \
        else steps * NEURAL_STEP_S
    return STYLIZE_S_PER_CONTENT + work + STYLIZE_S_PER_CONTENT_VERTEX * (content_vertices or 0)
