"""The memory model of each job kind (jobs.budget) and the estimates that are costs
(jobs.estimates: the fit stage, ready bases that do not cover the band, the dense
fallback). Numbers from the models' own derivations."""

from __future__ import annotations

import pytest

from jobs.budget import (
    CAP_FACTOR,
    CAP_SLACK_BYTES,
    JOB_FIXED_BYTES,
    STYLIZE_BYTES_PER_VERTEX,
    TORCH_BYTES,
    job_cap,
    machine_memory_bytes,
    memory_estimate,
    solve_bytes,
    worker_budget,
)
from jobs.estimates import FIXED_S, estimate, fit_seconds
from lineup.spectral.basis import eigsh_bytes, predict_seconds

N = 6082  # the built-in cars


def test_a_dense_solve_of_every_mode_costs_three_n_by_n_matrices() -> None:
    # numpy's eigh holds S, its copy and U (3 x 8 n^2) and the k kept columns (8 n k)
    assert solve_bytes(N, N) == 24 * N * N + 8 * N * N
    assert solve_bytes(N, 5000) == 24 * N * N + 8 * N * 5000  # k > 0.1 n: dense
    assert solve_bytes(N, 100) == eigsh_bytes(N, 100, 7 * N)  # the sparse route


def test_a_huge_ramp_is_a_dense_lineup_and_says_what_to_change() -> None:
    est = memory_estimate("lineup", {"weights": {"ramp": 1e6}}, N, members=5)
    assert "dense eigensolve of 6082 modes" in est.stage and "ramp" in est.advice
    default = memory_estimate("lineup", {"weights": {}}, N, members=5)
    assert est.bytes - default.bytes > 24 * N * N  # ~0.9 GB more


def test_the_instanced_car_stylization_is_over_a_24_gb_machine() -> None:
    """The 1.82 M-vertex stylization of issue 20 grew a worker past 20 GB: estimated
    96 MiB + 160 MiB + 24 kB x 1 824 600 = 44 GB > 0.75 x 24 GB / 1 worker."""
    est = memory_estimate("stylization", {}, None, content_vertices=300 * N)
    assert est.bytes == JOB_FIXED_BYTES + TORCH_BYTES + STYLIZE_BYTES_PER_VERTEX * 300 * N
    assert est.bytes > worker_budget(None, 1) or machine_memory_bytes() > 30 * 2**30
    assert est.bytes > worker_budget(24 * 2**30 * 3 // 4, 1)


def test_the_cap_is_a_little_above_the_estimate_and_never_above_the_budget() -> None:
    assert job_cap(2**30, 8 * 2**30) == int(CAP_FACTOR * 2**30) + CAP_SLACK_BYTES
    assert job_cap(7 * 2**30, 8 * 2**30) == 8 * 2**30
    assert job_cap(None, 8 * 2**30) == 8 * 2**30
    assert worker_budget(None, 4) == pytest.approx(worker_budget(None, 1) / 4, rel=1e-6)
    assert worker_budget(123, 4) == 123


def test_ready_bases_that_do_not_cover_the_band_are_recomputed() -> None:
    """issue 20: weights.ramp = 1e6 on the built-in set (bases of 100 modes ready) was
    estimated as one dense solve (14.6 s) and ran six (~10.8 min): every prototype's
    basis is recomputed at k = n, and so is the style's."""
    params = {"weights": {"ramp": 1e6}}
    est = estimate("lineup", params, N, members=5, bases_k=100)
    dense = predict_seconds(N, N)
    assert est.seconds >= 6 * dense
    covered = estimate("lineup", {"weights": {}}, N, members=5, bases_k=100)
    assert covered.seconds < dense  # k = 100 bases serve the default content band


def test_a_lineup_that_fits_first_pays_its_fit() -> None:
    plain = estimate("lineup", {"weights": {}}, N, members=5, bases_k=100)
    fitted = estimate("lineup", {"weights": {}}, N, members=5, bases_k=100, fit_n=24_000)
    assert fitted.seconds - plain.seconds == pytest.approx(fit_seconds(24_000))
    assert estimate("fit", {}, 24_000).seconds == pytest.approx(FIXED_S + fit_seconds(24_000))


def test_a_large_basis_is_a_dense_solve_in_both_models() -> None:
    est = estimate("basis", {"k": 5000}, N)
    assert est.seconds == pytest.approx(FIXED_S + predict_seconds(N, 5000))
    mem = memory_estimate("basis", {"k": 5000}, N)
    assert "dense" in mem.stage and mem.bytes > 24 * N * N


def test_a_stylization_estimate_grows_with_steps_faces_and_content() -> None:
    base = estimate("stylization", {}, None, content_vertices=N).seconds
    assert estimate("stylization", {"iterations": 600}, None,
                    content_vertices=N).seconds > 1.5 * base
    assert estimate("stylization", {"target_faces": 8000}, None,
                    content_vertices=N).seconds > 2 * base
    assert estimate("stylization", {}, None, content_vertices=300 * N).seconds > base + 30
