"""estimated_seconds: the cost model summed over a job's eigensolves, and its notes."""

from __future__ import annotations

import pytest

from jobs.estimates import FIXED_S, LONG_SECONDS, MIX_MEMBER_S, estimate, remaining
from lineup.spectral.basis import predict_seconds

N = 6082  # the built-in cars


def test_a_basis_is_one_eigensolve() -> None:
    assert estimate("basis", {"k": 100}, N).seconds == pytest.approx(
        FIXED_S + predict_seconds(N, 100))


def test_a_default_lineup_pays_the_style_solve_once() -> None:
    # the paper's bands [0,100) + [100,3000): style k = 3000 (dense), prototypes k = 100
    params = {"method": "spectral", "weights": {}}
    cached = estimate("lineup", params, N, members=5, bases_ready=True)
    assert cached.seconds == pytest.approx(FIXED_S + predict_seconds(N, 3000) + 5 * MIX_MEMBER_S)
    cold = estimate("lineup", params, N, members=5, bases_ready=False)
    assert cold.seconds - cached.seconds == pytest.approx(5 * predict_seconds(N, 100))


def test_a_long_estimate_names_the_faster_solver() -> None:
    slow = estimate("lineup", {"weights": {}}, 20_000, members=5, bases_ready=True)
    assert slow.seconds > LONG_SECONDS and "solver='fast'" in slow.note
    fast = estimate("lineup", {"weights": {}, "solver": "fast"}, 20_000, members=5,
                    bases_ready=True)
    assert fast.seconds < slow.seconds / 10  # only the band's lower edge is solved
    assert f"about {fast.seconds:.0f} s" in slow.note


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
