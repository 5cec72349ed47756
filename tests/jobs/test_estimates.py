"""estimated_seconds: the cost model summed over a job's eigensolves, and its notes."""

from __future__ import annotations

import pytest

from jobs.estimates import (
    FIXED_S,
    LONG_SECONDS,
    MEMBER_S_PER_VERTEX,
    MIX_MEMBER_S,
    estimate,
)
from jobs.events import remaining
from lineup.spectral import multilevel
from lineup.spectral.basis import predict_seconds

N = 6082  # the built-in cars


def test_a_basis_is_one_eigensolve() -> None:
    assert estimate("basis", {"k": 100}, N).seconds == pytest.approx(
        FIXED_S + predict_seconds(N, 100))


def test_a_default_lineup_pays_the_style_solve_once() -> None:
    # the paper's bands [0,100) + [100,3000); the default solver (auto) keeps the fast
    # route there: the style's exact modes end at the band's lower edge (k = 100)
    params = {"method": "spectral", "weights": {}}
    cached = estimate("lineup", params, N, members=5, bases_ready=True)
    assert cached.seconds == pytest.approx(FIXED_S + predict_seconds(N, 100) + 5 * MIX_MEMBER_S)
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
    e = estimate("lineup", {"weights": {}}, n, members=5, bases_ready=True)
    assert e.seconds == pytest.approx(
        FIXED_S + predict_seconds(coarse, 100) + 5 * MEMBER_S_PER_VERTEX * n)
    # the preview's basis (k = 3000) is the coarse level's, unless asked for the fine one
    assert estimate("basis", {"k": 3000}, n).seconds == pytest.approx(
        FIXED_S + predict_seconds(coarse, 3000))
    assert estimate("basis", {"k": 3000, "level": "fine"}, n).seconds == pytest.approx(
        FIXED_S + predict_seconds(n, 3000))
    # a preview's content basis: its own band's 100 modes, on the level of the bands' top
    assert estimate("basis", {"k": 100, "band_top": 3000}, n).seconds == pytest.approx(
        FIXED_S + predict_seconds(coarse, 100))
    # a band to the top solves only its low modes, on the level (its detail is the fine
    # mesh's own, multilevel.lift); route exact solves the fine mesh itself
    to_top = {"content_band": [0, 100], "style_band": [100, None]}
    top = estimate("lineup", {"weights": to_top}, 100_000, members=5, bases_ready=True)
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
