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

from dataclasses import dataclass
from typing import Any

from lineup.neural.params import SECONDS_PER_CONTENT, SECONDS_PER_FACE_ITERATION
from lineup.spectral import multilevel
from lineup.spectral.basis import predict_seconds
from lineup.spectral.mixing import FAST_EXACT_MAX_K
from lineup.spectral.weights import MixWeights

#: an estimate longer than this comes with a note (and the studio shows it up front)
LONG_SECONDS = 30.0
#: measured here: one member's mixing and GLB (n ~ 6k) ~ 0.05 s; a neural Adam step on a
#: 2000-face mesh ~ 0.03 s (bench/neural_timing.py: 300 steps in 8-12 s)
MIX_MEMBER_S = 0.05
NEURAL_STEP_S = 0.033
FIXED_S = 0.2  # loading inputs, writing results
#: one fine member's prolongation, GLB and member files: 5 members of 1.56M vertices
#: took 6.7 s + 21 s of GLB (bench/scale.py, load 7-8), 3.6e-6 s per vertex
MEMBER_S_PER_VERTEX = 3.6e-6
#: the fit of a style of another connectivity (lineup.fit): a fixed part (the frame's
#: four sign choices each scored by a short prior fit, the template's targets) and a
#: part per input vertex, through the two quiet measurements: 12.8 s for a 98k-vertex
#: input (docs/fit.md) and ~6.2 s for a 24k-vertex car (bench/estimates.py, its time
#: divided by the machine's slowness at that moment)
FIT_FIXED_S = 4.0
FIT_S_PER_VERTEX = 9e-5
#: a stylization's work per content vertex beyond the Adam steps on the working mesh
#: (resampling, features, the transfer's solve to the user's mesh): the 24k-vertex car
#: took 4.7-13 s more than the 6k one (bench/estimates.py, slowness divided out: torch
#: suffers more from a loaded machine than the reference solve, so this is noisy)
STYLIZE_S_PER_CONTENT_VERTEX = 3e-4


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


def fit_seconds(n: int) -> float:
    """Seconds of one fit of an ``n``-vertex input onto the family's template."""
    return FIT_FIXED_S + FIT_S_PER_VERTEX * n


def spectral_estimate(
    n: int, params: dict[str, Any], *, prototypes: int, prototype_bases_ready: bool,
    bases_k: int | None = None,
) -> Estimate:
    """A line-up (``prototypes`` > 0) or a mix (``prototypes`` = 1, content basis needed).

    route ``auto`` is costed as the fast route where the style band needs more
    than ``FAST_EXACT_MAX_K`` modes (auto keeps it unless its error estimate is too
    large); a large band-limited mix as its coarse level's solves plus the fine
    members' prolongation and output, which grow with ``n``.
    """
    method = params.get("method") or "spectral"
    per_member = max(MIX_MEMBER_S, MEMBER_S_PER_VERTEX * n)
    if method == "mean":
        return Estimate(FIXED_S + per_member * max(prototypes, 1))
    w = _weights(params)
    n = mix_level_size(n, params)
    kc, ks = w.content(n).k, w.style(n).k
    # ``route`` (a record written before the rename: ``solver``, jobs.contract)
    route = params.get("route", params.get("solver", "auto"))
    fast = route in ("fast", "auto") and ks > FAST_EXACT_MAX_K
    k_style = int(w.style_band[0] + w.ramp) if fast else ks
    own_style = method in ("spectral", "spectral-combinatorial")
    style_s = predict_seconds(n, min(n, max(k_style, 1))) if own_style else 0.0
    proto_k = kc if method == "spectral" else max(kc, ks)
    # ready bases serve only the modes they have: a band past them (a huge ramp, the
    # whole spectrum) recomputes every member's basis, dense at k = n
    ready = prototype_bases_ready and (bases_k is None or bases_k >= proto_k)
    proto_s = 0.0 if ready else prototypes * predict_seconds(n, proto_k)
    total = FIXED_S + style_s + proto_s + per_member * max(prototypes, 1)
    note = None
    if total > LONG_SECONDS:
        if own_style and not fast and ks > FAST_EXACT_MAX_K:
            faster = spectral_estimate(n, {**params, "route": "fast"}, prototypes=prototypes,
                                       prototype_bases_ready=prototype_bases_ready,
                                       bases_k=bases_k)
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
             fit_n: int | None = None, content_vertices: int | None = None
             ) -> Estimate | None:
    """The estimate of one job, or None when there is none to give (test kinds).

    ``bases_k``: the modes of a prototype set's ready bases (ready when given);
    ``fit_n``: vertices of a style fitted onto the family first (its fit is a stage
    of the line-up's estimate); ``content_vertices``: a stylization's largest content.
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
                                bases_k=bases_k)
        if fit_n:
            return Estimate(est.seconds + fit_seconds(fit_n), est.note)
        return est
    if kind == "mix":
        return spectral_estimate(n, params, prototypes=1, prototype_bases_ready=False)
    if kind == "basis":
        k = params.get("k") or 100
        if params.get("level", "auto") == "auto":
            n = level_size(n, params.get("band_top") or k)
        return Estimate(FIXED_S + predict_seconds(n, k, params.get("eigensolver") or "auto"))
    if kind == "prototype-set":  # bases on the level of the paper's bands, as the job does
        n = level_size(n, multilevel.head_top(MixWeights(), n))
        return Estimate(FIXED_S + members * predict_seconds(n, params.get("k") or 100))
    return None


def _stylize_seconds(params: dict[str, Any], content_vertices: int | None) -> float:
    """One content: the neural model of :func:`lineup.neural.params.estimate_seconds`
    (iterations x working faces) or cubic's steps, plus the per-vertex stages."""
    steps = int(params.get("iterations", 300))  # the settings the caller gave, or defaults
    faces = int(params.get("target_faces", 2000))
    work = steps * faces * SECONDS_PER_FACE_ITERATION if params.get("method") != "cubic" \
        else steps * NEURAL_STEP_S
    return SECONDS_PER_CONTENT + work + STYLIZE_S_PER_CONTENT_VERTEX * (content_vertices or 0)
