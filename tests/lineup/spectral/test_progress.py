"""Eigensolves that report progress: counted Lanczos steps, time-based LAPACK ticks.

The instrumentation must not change a single bit of the answer, and the reports must
move monotonically from the solve's start to its end.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import trimesh
from threadpoolctl import threadpool_limits

from lineup.meshio import Mesh
from lineup.spectral import basis as B  # noqa: N812 - short, used everywhere
from lineup.spectral.laplacian import operator


@pytest.fixture(scope="module")
def sphere() -> Mesh:
    s = trimesh.creation.icosphere(subdivisions=3)  # n = 642
    return Mesh(np.asarray(s.vertices), np.asarray(s.faces), name="sphere")


def test_counted_eigsh_is_bit_identical_to_plain_eigsh(sphere: Mesh) -> None:
    op = operator(sphere)
    k, n = 24, op.n
    steps: list[tuple[int, int]] = []
    vals, vecs = B._solve_eigsh(op.L, op.mass, k, lambda d, e: steps.append((d, e)))
    # the call _solve_eigsh made before it counted its steps, written out
    M = sp.diags(op.mass).tocsc()
    v0 = np.cos(np.arange(n) * 0.7) + 1.5
    with threadpool_limits(limits=1, user_api="blas"):
        ref_vals, ref_vecs = spla.eigsh(op.L.tocsc(), k=k, M=M, sigma=B._shift(op.L, op.mass),
                                        which="LM", v0=v0, ncv=B.eigsh_ncv(n, k),
                                        tol=B.EIGSH_TOL)
    order = np.argsort(ref_vals)
    np.testing.assert_array_equal(vals, ref_vals[order])
    np.testing.assert_array_equal(vecs, ref_vecs[:, order])
    done = [d for d, _ in steps]
    assert done == list(range(1, len(done) + 1))  # one report per operator application
    # ARPACK needs at least ncv applications (its first Lanczos factorisation)
    assert len(done) >= B.eigsh_ncv(n, k)
    assert {e for _, e in steps} == {round(B.EIGSH_STEPS_PER_NCV * B.eigsh_ncv(n, k))}


def test_the_dense_route_equals_scipys_evd_driver(sphere: Mesh) -> None:
    op = operator(sphere)
    vals, U = B._solve_dense(op.L, op.mass, 40)
    isq = 1.0 / np.sqrt(op.mass)
    S = (op.L.toarray() * isq[:, None]) * isq[None, :]
    ref = sla.eigh(S, driver="evd", eigvals_only=True)[:40]
    np.testing.assert_allclose(vals, ref, rtol=0, atol=1e-10 * abs(ref).max())
    # generalized eigenpairs, M-orthonormal: L U = M U diag(vals), U^T M U = I
    np.testing.assert_allclose(op.L @ U, (op.mass[:, None] * U) * vals[None, :],
                               atol=1e-8 * abs(vals).max())
    np.testing.assert_allclose(U.T @ (op.mass[:, None] * U), np.eye(40), atol=1e-10)


def _collect(mesh: Mesh, k: int, **kw) -> list[tuple[float, str, str]]:  # noqa: ANN003
    seen: list[tuple[float, str, str]] = []
    B.compute_basis(mesh, k, progress=lambda f, s: seen.append(
        (f, s, threading.current_thread().name)), **kw)
    return seen


def test_eigsh_progress_moves_with_the_lanczos_steps(sphere: Mesh) -> None:
    seen = _collect(sphere, 24, eigensolver="eigsh")
    fr = [f for f, _, _ in seen]
    assert fr == sorted(fr) and fr[-1] == 1.0
    solving = [f for f, s, _ in seen if s.startswith("eigensolve (eigsh")]
    assert len(solving) > B.eigsh_ncv(642, 24) and len({round(f, 3) for f in solving}) > 20
    assert max(solving) < 1.0  # "done" only once it is


def test_dense_progress_ticks_from_a_helper_thread(sphere: Mesh, monkeypatch) -> None:
    monkeypatch.setattr(B, "TICK_SECONDS", 0.002)
    monkeypatch.setattr(B, "DENSE_S_PER_N3", 1e-8)  # 2.6 s predicted: ticks stay low
    seen = _collect(sphere, 300, eigensolver="dense")
    ticks = [f for f, s, th in seen if th == "eigensolve-progress"]
    assert ticks and ticks == sorted(ticks) and max(ticks) < 0.95
    assert seen[-1][:2] == (1.0, "eigensolve done")
    assert "about" in seen[1][1]  # the stage names its expected length up front


def test_a_report_that_raises_stops_the_solve(sphere: Mesh, monkeypatch) -> None:
    class CanceledError(Exception):
        pass

    def eigsh_cancel(f: float, s: str) -> None:
        if s.startswith("eigensolve (") and f > 0.2:
            raise CanceledError

    with pytest.raises(CanceledError):
        B.compute_basis(sphere, 24, eigensolver="eigsh", progress=eigsh_cancel)
    # from the ticker thread: re-raised in the caller once LAPACK returns
    monkeypatch.setattr(B, "TICK_SECONDS", 0.001)

    def tick_cancel(f: float, s: str) -> None:
        if threading.current_thread().name == "eigensolve-progress":
            raise CanceledError

    with pytest.raises(CanceledError):
        B.compute_basis(sphere, 300, eigensolver="dense", progress=tick_cancel)


def test_time_fraction_is_monotone_and_never_done() -> None:
    ts = np.linspace(0, 50, 2001)
    f = np.array([B.time_fraction(t, 5.0) for t in ts])
    assert np.all(np.diff(f) >= 0) and f[0] == 0.0 and f.max() < 1.0
    assert B.time_fraction(5.0, 5.0) == pytest.approx(0.9)
    assert B.time_fraction(2.5, 5.0) == pytest.approx(0.45)


def test_predictions_follow_the_cost_model() -> None:
    # eigsh: c n k^2 + the LU's 2e-6 n; dense: d n^3
    c, n = B.EIGSH_S_PER_NK2, 6000
    assert B.predict_seconds(n, 200, "eigsh") == pytest.approx(c * n * 200**2 + 2e-6 * n)
    assert B.predict_seconds(n, 200, "eigsh") / B.predict_seconds(n, 100, "eigsh") == (
        pytest.approx((c * 200**2 + 2e-6) / (c * 100**2 + 2e-6)))
    assert B.predict_seconds(4000, None, "dense") / B.predict_seconds(2000, None, "dense") \
        == pytest.approx(8.0)
    assert B.predict_seconds(6146, 3000) == B.predict_seconds(6146, 3000, "dense")


def test_a_lineup_reports_inside_its_style_basis() -> None:
    from lineup.spectral.lineup import style_lineup

    s = trimesh.creation.icosphere(subdivisions=3)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    protos = {f"p{i}": Mesh(V * [1 + 0.2 * i, 1, 1], F, name=f"p{i}") for i in range(2)}
    style = Mesh(V * (1 + 0.03 * np.sin(6 * V[:, :1])), F, name="st")
    seen: list[tuple[float, str]] = []
    style_lineup(style, protos, {"content_band": [0, 20], "style_band": [20, 60]},
                 progress=lambda f, st: seen.append((f, st)))
    fr = [f for f, _ in seen]
    assert fr == sorted(fr) and fr[-1] == 1.0
    inner = [f for f, st in seen if st.startswith("style basis (st): eigensolve (")]
    assert len(inner) > 10 and max(inner) <= 1 / 3  # the style step's share of 3 steps
    assert any(st.startswith("basis p1: eigensolve") for _, st in seen)
