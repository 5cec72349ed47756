"""estimated_seconds: the cost model summed over a job's eigensolves, and its notes."""

from __future__ import annotations

import pytest

from jobs.estimates import (
    FAST_FILTER_S_PER_VERTEX,
    FIXED_S,
    LEVEL_S_PER_VERTEX,
    LONG_SECONDS,
    MEMBER_S_PER_VERTEX,
    MIX_MEMBER_S,
    STYLIZE_S_PER_CONTENT,
    STYLIZE_S_PER_CONTENT_VERTEX,
    estimate,
)
from jobs.events import remaining
from lineup.neural.params import SECONDS_PER_FACE_ITERATION
from lineup.spectral import multilevel
from lineup.spectral.basis import DENSE_S_PER_N3, EIGSH_S_PER_NK2, predict_seconds

N = 6082  # the built-in cars


def test_a_basis_is_one_eigensolve() -> None:
    assert estimate("basis", {"k": 100}, N).seconds == pytest.approx(
        FIXED_S + predict_seconds(N, 100))


def test_a_default_lineup_pays_the_style_solve_once() -> None:
    # the paper's bands [0,100) + [100,3000); the default solver (auto) keeps the fast
    # route there: the style's exact modes end at the band's lower edge (k = 100), the
    # filters do the rest
    params = {"method": "spectral", "weights": {}}
    cached = estimate("lineup", params, N, members=5, bases_ready=True)
    assert cached.seconds == pytest.approx(FIXED_S + predict_seconds(N, 100)
                                           + FAST_FILTER_S_PER_VERTEX * N + 5 * MIX_MEMBER_S)
    # a stored basis covering the whole style band: auto takes the exact route from it
    stored = estimate("lineup", params, N, members=5, bases_ready=True,
                      cached=lambda role, k: role == "style" and k == 3000)
    assert stored.seconds == pytest.approx(FIXED_S + 5 * MIX_MEMBER_S)
    cold = estimate("lineup", params, N, members=5, bases_ready=False)
    assert cold.seconds - cached.seconds == pytest.approx(5 * predict_seconds(N, 100))
    exact = estimate("lineup", {**params, "solver": "exact"}, N, members=5, bases_ready=True)
    assert exact.seconds == pytest.approx(FIXED_S + predict_seconds(N, 3000) + 5 * MIX_MEMBER_S)


def test_a_long_estimate_names_the_faster_solver() -> None:
    slow = estimate("lineup", {"weights": {}, "solver": "exact"}, 20_000, members=5,
                    bases_ready=True)
    assert slow.seconds > LONG_SECONDS and "route 'fast'" in slow.note
    fast = estimate("lineup", {"weights": {}, "solver": "fast"}, 20_000, members=5,
                    bases_ready=True)
    assert fast.seconds < slow.seconds / 10  # only the band's lower edge is solved
    assert f"about {fast.seconds:.0f} s" in slow.note


def test_a_large_family_is_costed_on_its_coarse_level() -> None:
    """Above MULTILEVEL_MIN_N a band-limited mix runs on a level of about
    COARSE_MIN_MODES_RATIO x the bands' top vertices; what grows with n is the fine
    members' prolongation and output. The 1.56M-vertex line-up was refused by the
    compute quota (8 h) while costed as fine-level solves (67 000 s)."""
    n, coarse = 1_556_482, multilevel.COARSE_MIN_MODES_RATIO * 3000
    # the level's build is charged unless it is stored (cached("level", top))
    stored = {"cached": lambda role, k: role == "level"}
    e = estimate("lineup", {"weights": {}}, n, members=5, bases_ready=True, **stored)
    assert e.seconds == pytest.approx(
        FIXED_S + predict_seconds(coarse, 100) + FAST_FILTER_S_PER_VERTEX * coarse
        + 5 * MEMBER_S_PER_VERTEX * n)
    cold = estimate("lineup", {"weights": {}}, n, members=5, bases_ready=True)
    assert cold.seconds - e.seconds == pytest.approx(LEVEL_S_PER_VERTEX * n)
    build = LEVEL_S_PER_VERTEX * n  # basis jobs are not asked: their level is charged
    # the preview's basis (k = 3000) is the coarse level's, unless asked for the fine one
    assert estimate("basis", {"k": 3000}, n).seconds == pytest.approx(
        FIXED_S + build + predict_seconds(coarse, 3000))
    assert estimate("basis", {"k": 3000, "level": "fine"}, n).seconds == pytest.approx(
        FIXED_S + predict_seconds(n, 3000))
    # a preview's content basis: its own band's 100 modes, on the level of the bands' top
    assert estimate("basis", {"k": 100, "band_top": 3000}, n).seconds == pytest.approx(
        FIXED_S + build + predict_seconds(coarse, 100))
    # a band to the top solves only its low modes, on the level (its detail is the fine
    # mesh's own, multilevel.lift); route exact solves the fine mesh itself
    to_top = {"content_band": [0, 100], "style_band": [100, None]}
    top = estimate("lineup", {"weights": to_top}, 100_000, members=5, bases_ready=True,
                   **stored)
    assert top.seconds == pytest.approx(
        FIXED_S + predict_seconds(multilevel.DECIMATED_MIN_VERTICES, 100)
        + 5 * MEMBER_S_PER_VERTEX * 100_000)
    fine = estimate("lineup", {"weights": to_top, "route": "exact"}, 100_000, members=5,
                    bases_ready=True)
    assert fine.seconds == pytest.approx(
        FIXED_S + predict_seconds(100_000, 100) + 5 * MEMBER_S_PER_VERTEX * 100_000)


def test_short_jobs_have_no_note_and_mean_needs_no_spectrum() -> None:
    e = estimate("lineup", {"weights": {"content_band": [0, 20], "style_band": [20, 60]}}, N,
                 members=5, bases_ready=True)
    assert e.seconds < LONG_SECONDS and e.note is None
    assert estimate("lineup", {"method": "mean"}, N, members=5).seconds == pytest.approx(
        FIXED_S + 5 * MIX_MEMBER_S)
    assert estimate("sleep", {}, N) is None and estimate("basis", {}, None) is None


def test_remaining_shrinks_with_progress() -> None:
    assert remaining(40.0, 0.0, "queued") == 40.0
    assert remaining(40.0, 0.25, "running") == 30.0
    assert remaining(40.0, 1.0, "running") == 0.0
    assert remaining(40.0, 0.5, "succeeded") is None and remaining(None, 0.5, "running") is None


def test_a_dense_basis_is_the_cubic_model_and_a_sparse_one_the_nk2_model() -> None:
    """k = 5000 of the car is past DENSE_FRACTION: the whole dense solve, n^3."""
    assert estimate("basis", {"k": 5000}, N).seconds == pytest.approx(
        FIXED_S + DENSE_S_PER_N3 * N**3)
    assert estimate("basis", {"k": 600}, N).seconds == pytest.approx(
        FIXED_S + EIGSH_S_PER_NK2 * N * 600**2 + 2e-6 * N)


def test_a_stylization_is_its_steps_and_its_content_size() -> None:
    params = {"iterations": 60, "target_faces": 2000}
    small = estimate("stylization", params, None, content_vertices=6082)
    big = estimate("stylization", params, None, content_vertices=24_330)
    assert small.seconds == pytest.approx(
        FIXED_S + STYLIZE_S_PER_CONTENT + 60 * 2000 * SECONDS_PER_FACE_ITERATION
        + STYLIZE_S_PER_CONTENT_VERTEX * 6082)
    assert big.seconds - small.seconds == pytest.approx(
        STYLIZE_S_PER_CONTENT_VERTEX * (24_330 - 6082))
    two = estimate("stylization", params, None, members=2, content_vertices=6082)
    assert two.seconds - FIXED_S == pytest.approx(2 * (small.seconds - FIXED_S))


def test_stored_bases_are_not_solved_again() -> None:
    """A mix (or an ad-hoc line-up) whose bases ``cached`` says are stored pays no
    solve for them; the question is asked with the modes the route solves."""
    bands = {"content_band": [0, 40], "style_band": [40, 200]}
    asked: list[tuple[str, int]] = []

    def all_cached(role: str, k: int) -> bool:
        asked.append((role, k))
        return True

    cold = estimate("mix", {"weights": bands}, N)
    warm = estimate("mix", {"weights": bands}, N, cached=all_cached)
    assert sorted(asked) == [("prototypes", 40), ("style", 200)]
    assert warm.seconds == pytest.approx(FIXED_S + MIX_MEMBER_S)
    assert cold.seconds - warm.seconds == pytest.approx(
        predict_seconds(N, 40) + predict_seconds(N, 200))
    only_style = estimate("mix", {"weights": bands}, N, cached=lambda r, k: r == "style")
    assert only_style.seconds == pytest.approx(warm.seconds + predict_seconds(N, 40))
    # on a large family the solves run on a level, another mesh: only the level's build
    # is asked about
    big, asked[:] = 100_000, []
    assert estimate("mix", {"weights": bands}, big, cached=all_cached).seconds == \
        pytest.approx(estimate("mix", {"weights": bands}, big).seconds
                      - LEVEL_S_PER_VERTEX * big)
    assert asked == [("level", 200)]


def test_auto_with_a_ramp_is_costed_as_the_exact_solve_it_runs() -> None:
    """mixing.style_term solves a ramped band under auto (the fast route's bound is for
    a hard cut), so the estimate and the memory budget cost its whole band; route fast
    filters above the band's lower edge + half the ramp (mixing.fast_split)."""
    from jobs.budget import memory_estimate
    from lineup.spectral.weights import MixWeights

    ramped = {"weights": {"ramp": 10}}
    w = MixWeights.parse(ramped["weights"])
    kc, ks = w.content(N).k, w.style(N).k  # the ramp widens both bands' modes
    auto = estimate("mix", ramped, N)
    assert auto.seconds == pytest.approx(
        FIXED_S + predict_seconds(N, ks) + predict_seconds(N, kc) + MIX_MEMBER_S)
    fast = estimate("mix", {**ramped, "route": "fast"}, N)
    assert fast.seconds == pytest.approx(
        FIXED_S + predict_seconds(N, 105) + FAST_FILTER_S_PER_VERTEX * N
        + predict_seconds(N, kc) + MIX_MEMBER_S)
    assert memory_estimate("mix", ramped, N).bytes > memory_estimate(
        "mix", {**ramped, "route": "fast"}, N).bytes
