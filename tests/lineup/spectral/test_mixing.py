"""Projections and Eq. 12 mixing: identities against naive dense implementations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lineup.errors import BandError, TopologyMismatchError
from lineup.mesh import Mesh
from lineup.spectral import (
    MixWeights,
    compute_basis,
    lowpass,
    mean_mesh,
    mix,
    mix_from_bases,
    project,
)
from lineup.spectral import mixing as mixing_mod


@pytest.fixture(scope="module")
def pair(knight: Mesh, shapes) -> tuple[Mesh, Mesh]:
    """Content = a smooth variant of the knight, style = the knight itself."""
    return shapes.smooth_variant(knight, 7, name="content"), knight


@pytest.fixture(scope="module")
def full_bases(pair, knight_full):
    c, _ = pair
    return compute_basis(c, None), knight_full


def _naive_mix(cb, Vc, sb, Vs, wc: np.ndarray, ws: np.ndarray) -> np.ndarray:
    """Eq. 12 with explicit dense diagonal W matrices and full bases."""
    Cc = cb.eigenvectors.T @ np.diag(cb.mass) @ Vc
    Cs = sb.eigenvectors.T @ np.diag(sb.mass) @ Vs
    return cb.eigenvectors @ np.diag(wc) @ Cc + sb.eigenvectors @ np.diag(ws) @ Cs


def test_identity_content_weights_return_content_exactly(pair) -> None:
    c, s = pair
    w = MixWeights(content_band=(0, None), style_gain=0.0, style_band=(30, 200))
    out = mix(c, s, w)
    assert np.array_equal(out, c.vertices)  # W_c = I costs no eigenvectors at all


def test_identity_via_full_head(pair, full_bases) -> None:
    c, s = pair
    cb, sb = full_bases
    n = c.n_vertices
    w = MixWeights(content_weights=[1.0] * n, style_gain=0.0)
    out = mix_from_bases(cb, c.vertices, sb, s.vertices, w)
    assert np.abs(out - c.vertices).max() < 1e-9 * c.diagonal


@settings(max_examples=20, deadline=None)
@given(cut=st.integers(1, 480), ramp=st.floats(0.0, 40.0))
def test_self_mix_through_complementary_bands(cut: int, ramp: float, pair, full_bases) -> None:
    _, s = pair
    sb = full_bases[1]
    w = MixWeights(content_band=(0, cut), style_band=(cut, None), ramp=ramp)
    out = mix_from_bases(sb, s.vertices, sb, s.vertices, w)
    assert np.abs(out - s.vertices).max() < 1e-9 * s.diagonal


def test_complement_route_equals_full_route(pair, full_bases) -> None:
    """[lo, top) as V - low-pass (lo eigenvectors) == the explicit sum over all modes."""
    c, s = pair
    cb, sb = full_bases
    n = c.n_vertices
    lo = 40
    short = MixWeights(content_band=(0, lo), style_band=(lo, None), ramp=10, style_gain=1.7)
    ws = short.style(n).full()
    wc = short.content(n).full()
    assert short.style(n).k == lo + 5  # only the modes below the ramp's end are needed
    long = MixWeights(content_weights=list(wc), style_weights=list(ws))
    a = mix_from_bases(cb, c.vertices, sb, s.vertices, short)
    b = mix_from_bases(cb, c.vertices, sb, s.vertices, long)
    naive = _naive_mix(cb, c.vertices, sb, s.vertices, wc, ws)
    assert np.abs(a - b).max() < 1e-9 * c.diagonal
    assert np.abs(a - naive).max() < 1e-9 * c.diagonal
    # and mix() with truncated bases (computed for k=45 only) gives the same
    assert np.abs(mix(c, s, short) - naive).max() < 1e-8 * c.diagonal


def test_paper_bands_against_naive(pair, full_bases) -> None:
    c, s = pair
    cb, sb = full_bases
    n = c.n_vertices
    w = MixWeights(content_band=(0, 25), style_band=(25, 300), ramp=6, style_gain=1.3)
    got = mix(c, s, w)  # own bases, exact route, truncated at 303 modes
    naive = _naive_mix(cb, c.vertices, sb, s.vertices, w.content(n).full(), w.style(n).full())
    assert np.abs(got - naive).max() < 1e-8 * c.diagonal


def test_shared_basis_against_naive(pair, full_bases) -> None:
    c, s = pair
    cb, _ = full_bases
    n = c.n_vertices
    w = MixWeights(content_band=(0, 25), style_band=(25, 300))
    got = mix(c, s, w, method="spectral-shared")
    # the style is projected onto the content basis with the content mass
    naive = _naive_mix(cb, c.vertices, cb, s.vertices, w.content(n).full(), w.style(n).full())
    assert np.abs(got - naive).max() < 1e-8 * c.diagonal
    # mixing a mesh with itself: the shared and own routes coincide
    own = mix(s, s, w)
    shared = mix(s, s, w, method="spectral-shared")
    assert np.abs(own - shared).max() < 1e-9 * s.diagonal


def test_combinatorial_basis_mix(pair) -> None:
    c, s = pair
    w = MixWeights(content_band=(0, 25), style_band=(25, None))
    got = mix(c, s, w, method="spectral-combinatorial")
    b = compute_basis(c, 25, laplacian="combinatorial")
    # identical basis for both meshes: V_c's low band + V_s - V_s's low band
    E = b.eigenvectors
    expect = E @ project(b, c.vertices) + s.vertices - E @ project(b, s.vertices)
    assert np.abs(got - expect).max() < 1e-9 * c.diagonal
    self_mix = mix(s, s, w, method="spectral-combinatorial")
    assert np.abs(self_mix - s.vertices).max() < 1e-9 * s.diagonal


def test_lowpass_parseval(pair, full_bases) -> None:
    """||V - lowpass_k V||_M^2 = sum_{i >= k} |c_i|^2 (M-orthonormal basis)."""
    _, s = pair
    sb = full_bases[1]
    C = project(sb, s.vertices)
    for k in (1, 4, 24, 100, 502):
        R = s.vertices - lowpass(sb, s.vertices, k)
        lhs = float((sb.mass[:, None] * R * R).sum())
        rhs = float((C[k:] ** 2).sum())
        assert lhs == pytest.approx(rhs, rel=1e-8, abs=1e-20 * float((C**2).sum()))
    with pytest.raises(BandError):
        lowpass(sb.truncated(10), s.vertices, 20)


def test_mean_mesh(pair) -> None:
    c, s = pair
    np.testing.assert_allclose(mean_mesh(c, s), (c.vertices + s.vertices) / 2)
    with pytest.raises(TopologyMismatchError):
        mean_mesh(c.vertices, s.vertices[:-1])


@pytest.mark.parametrize(
    ("method", "basis"),
    [("spectral", "own"), ("spectral-shared", "shared"),
     ("spectral-combinatorial", "combinatorial")],
)
def test_deprecated_basis_and_mix_by_method_are_mix_with_the_method(
    method: str, basis: str, pair
) -> None:
    """``mix(basis=)`` and ``mix_by_method`` still work for one release, and warn."""
    c, s = pair
    w = MixWeights(content_band=(0, 25), style_band=(25, None))
    expect = mix(c, s, w, method=method)
    with pytest.warns(DeprecationWarning, match="use method="):
        np.testing.assert_array_equal(mix(c, s, w, basis=basis), expect)
    with pytest.warns(DeprecationWarning, match=r"use mix\(method=...\)"):
        np.testing.assert_array_equal(mixing_mod.mix_by_method(c, s, w, method=method), expect)
    with pytest.warns(DeprecationWarning), pytest.raises(TypeError, match="both basis="):
        mix(c, s, w, basis=basis, method="mean")


def test_deprecated_route_keywords_warn_and_still_work(pair) -> None:
    c, s = pair
    w = MixWeights(content_band=(0, 25), style_band=(25, 250))
    got = mix(c, s, w, route="exact")
    with pytest.warns(DeprecationWarning, match="solver= is deprecated"):
        np.testing.assert_array_equal(mix(c, s, w, solver="exact"), got)
    with pytest.warns(DeprecationWarning, match="tolerance= is deprecated"):
        mix(c, s, w, route="exact", tolerance=0.5)


def test_mix_covers_the_whole_method_vocabulary(pair) -> None:
    from typing import get_args

    c, s = pair
    assert set(mixing_mod.BASIS_OF_METHOD) == set(get_args(mixing_mod.Method))
    np.testing.assert_array_equal(mix(c, s, method="mean"), mean_mesh(c, s))
    V, info = mix(c, s, method="mean", return_info=True)
    assert info == {"route": "mean"}
    with pytest.raises(BandError, match="unknown method"):
        mix(c, s, method="average")  # type: ignore[arg-type]


@pytest.mark.parametrize("method", ["spectral", "spectral-shared"])
def test_fast_route_is_its_transfer_function(method, pair, full_bases, monkeypatch) -> None:
    """fast = E_K (w_K C_K) + sum_{i >= K} h(lambda_i) e_i c_i, exactly.

    ``h`` is the Jackson-damped Chebyshev step the route evaluates with the recurrence;
    checking it against the eigen-expansion of the same polynomial proves the route's
    algebra (exact low part + filtered residual) independently of how well ``h``
    approximates the hard cut. The deviation from the hard cut is a property of the
    mesh's spectrum and is measured in bench/spectral.py on the cars.
    """
    from lineup.spectral import filters
    from lineup.spectral.laplacian import operator

    c, s = pair
    cb, sb = full_bases
    monkeypatch.setattr(mixing_mod, "FAST_EXACT_MAX_K", 50)
    w = MixWeights(content_band=(0, 25), style_band=(25, 250))
    assert mixing_mod.fast_split(w, c.n_vertices) == (25, 250, 1.0)
    fast = mix(c, s, w, route="fast", method=method)
    own = method == "spectral"
    B = sb if own else cb
    op = operator(s if own else c)
    form = filters.SymmetricForm(op.L, op.mass)
    lmax, cut = mixing_mod.filter_parameters(
        s if own else c, form, 250, "cotangent", "voronoi"
    )
    lam = cut.lam
    coeffs = filters.step_coefficients(2 * lam / lmax - 1, filters.DEFAULT_DEGREE)
    h = filters.evaluate_series(coeffs, 2 * B.eigenvalues / lmax - 1)
    n = c.n_vertices
    ws = w.style(n).full()
    wf = np.where(np.arange(n) < 25, ws, h)
    naive = _naive_mix(cb, c.vertices, B, s.vertices, w.content(n).full(), wf)
    assert np.abs(fast - naive).max() < 1e-9 * c.diagonal
    # the inertia counts put the cut exactly between modes 249 and 250
    assert cut.exact and int((B.eigenvalues < lam).sum()) == 250


def _area_rms(mesh: Mesh, X: np.ndarray) -> float:
    from lineup.spectral.laplacian import mass_matrix

    m = mass_matrix(mesh.vertices, mesh.faces)
    return float(np.sqrt((m[:, None] * X * X).sum() / m.sum()))


@pytest.mark.parametrize("method", ["spectral", "spectral-shared"])
def test_auto_estimate_bounds_the_true_error(method, pair, monkeypatch) -> None:
    """The fast route's a-posteriori estimate >= its true area-RMS deviation from exact.

    The knight cut at 250 of its 502 modes is the hard case (a cut in the middle of a
    coarse spectrum, where the roll-off's deviation is ~1e-3 of the diagonal): there
    ``auto`` must see that the estimate is above the default tolerance and solve
    exactly; with a loose tolerance it keeps the fast route, whose estimate must still
    bound the error it actually makes.
    """
    c, s = pair
    monkeypatch.setattr(mixing_mod, "FAST_EXACT_MAX_K", 50)
    w = MixWeights(content_band=(0, 25), style_band=(25, 250))
    exact = mix(c, s, w, route="exact", method=method)
    for degree in (30, 100, 300):
        fast, info = mix(c, s, w, route="fast", method=method, degree=degree, return_info=True)
        assert info["route"] == "fast" and info["degree"] == degree and info["cut_exact"]
        true = _area_rms(c, fast - exact)
        assert true <= info["error_estimate_abs"] * (1 + 1e-9)
        assert info["error_estimate"] == pytest.approx(info["error_estimate_abs"] / c.diagonal)
    # loose tolerance: auto keeps the fast route and reports the same numbers
    loose, info = mix(c, s, w, method=method, route_tolerance=1.0, return_info=True)
    assert info["route"] == "fast" and info["solver"] == "auto"
    # the route tolerance, relative to the diagonal, under its name and its old one
    assert info["route_tolerance"] == info["tolerance"] == pytest.approx(1.0)
    np.testing.assert_array_equal(loose, mix(c, s, w, route="fast", method=method))
    # default tolerance: the estimate is above 1e-4 here, so auto solves exactly
    got, info = mix(c, s, w, method=method, return_info=True)
    assert info["route"] == "exact" and info["fast_rejected"]["degree"] == mixing_mod.MAX_DEGREE
    assert info["fast_rejected"]["error_estimate_abs"] > 1e-4 * c.diagonal
    # (shared: the exact fallback solved the content for 25 and then 250 modes)
    assert np.abs(got - exact).max() < 1e-10 * c.diagonal


def test_auto_raises_the_degree_until_the_estimate_fits(pair, monkeypatch) -> None:
    """A tolerance between the degree-300 and degree-1200 estimates is met by raising it."""
    c, s = pair
    monkeypatch.setattr(mixing_mod, "FAST_EXACT_MAX_K", 50)
    w = MixWeights(content_band=(0, 25), style_band=(25, 250))
    e300 = mix(c, s, w, route="fast", return_info=True)[1]["error_estimate"]
    e1200 = mix(c, s, w, route="fast", degree=1200, return_info=True)[1]["error_estimate"]
    assert e1200 < e300
    tol = 0.5 * (e300 + e1200)
    _, info = mix(c, s, w, route_tolerance=tol, return_info=True)
    assert info["route"] == "fast" and 300 < info["degree"] <= mixing_mod.MAX_DEGREE
    assert info["error_estimate"] <= tol
    # the prediction (estimate ~ degree^-0.55) lands at or past the degree that fits
    lower = mix(c, s, w, route="fast", degree=info["degree"] - 10, return_info=True)[1]
    assert lower["error_estimate"] > 0.8 * tol


def test_auto_is_exact_when_no_polynomial_is_needed(pair) -> None:
    c, s = pair
    w = MixWeights(content_band=(0, 25), style_band=(25, 250))  # 250 <= FAST_EXACT_MAX_K
    got, info = mix(c, s, w, return_info=True)
    assert info == {"solver": "auto", "route": "exact", "error_estimate_abs": 0.0,
                    "error_estimate": 0.0, "reason": "few-modes"}
    np.testing.assert_array_equal(got, mix(c, s, w, route="exact"))


def test_topology_mismatch_names_both_ids(pair, shapes) -> None:
    c, _ = pair
    other = shapes.icosahedron()
    with pytest.raises(TopologyMismatchError) as ei:
        mix(c, other)
    msg = str(ei.value)
    assert c.topology_id in msg and other.topology_id in msg
    b1 = compute_basis(c, 5)
    b2 = compute_basis(other, 5)
    with pytest.raises(TopologyMismatchError):
        mix_from_bases(b1, c.vertices, b2, other.vertices)


def test_band_needs_more_modes_than_the_basis(pair) -> None:
    c, s = pair
    b = compute_basis(c, 10)
    with pytest.raises(BandError, match="need"):
        mix_from_bases(b, c.vertices, b, s.vertices, MixWeights(content_band=(0, 20)))
    with pytest.raises(BandError):
        mix(c, s, method="nope")  # type: ignore[arg-type]
    with pytest.raises(BandError):
        mix(c, s, route="slow")  # type: ignore[arg-type]


def test_unreferenced_vertices_pass_through(knight: Mesh, shapes) -> None:
    extra = np.array([[7.0, 7.0, 7.0]])
    content = Mesh(np.vstack([knight.vertices, extra]), knight.faces)
    style = Mesh(np.vstack([shapes.smooth_variant(knight, 3).vertices, extra * 2]), knight.faces)
    out = mix(content, style, MixWeights(content_band=(0, 20), style_band=(20, None)))
    np.testing.assert_array_equal(out[-1], extra[0])
    assert np.isfinite(out).all()


def test_float32_bases_mix_like_float64(pair) -> None:
    from lineup.spectral.cache import decode_basis, encode_basis

    c, s = pair
    w = MixWeights(content_band=(0, 25), style_band=(25, 300))
    cb, sb = compute_basis(c, 25), compute_basis(s, 300)
    cb32, sb32 = decode_basis(encode_basis(cb)), decode_basis(encode_basis(sb))
    assert sb32.eigenvectors.dtype == np.float32
    a = mix_from_bases(cb, c.vertices, sb, s.vertices, w)
    b = mix_from_bases(cb32, c.vertices, sb32, s.vertices, w)
    assert np.abs(a - b).max() < 1e-5 * c.diagonal


@settings(max_examples=15, deadline=None)
@given(
    cut=st.integers(1, 300),
    width=st.integers(1, 200),
    ramp=st.floats(0.0, 20.0),
    gain=st.floats(0.0, 3.0),
    top=st.booleans(),
)
def test_remixer_equals_mix_from_bases(cut, width, ramp, gain, top, pair, full_bases) -> None:
    """Cached projections + one reconstruction pass == the full mix, for any weights."""
    from lineup.spectral import Remixer

    c, s = pair
    cb, sb = full_bases
    hi = None if top else min(cut + width, c.n_vertices)
    w = MixWeights(content_band=(0, cut), style_band=(cut, hi), ramp=ramp, style_gain=gain)
    r = Remixer(cb, c.vertices, sb, s.vertices)
    a = r.mix(w)
    b = mix_from_bases(cb, c.vertices, sb, s.vertices, w)
    assert np.abs(a - b).max() < 1e-10 * c.diagonal


def test_fast_without_upper_cut_is_the_exact_complement(pair) -> None:
    """A style band to the top needs no polynomial: fast == exact, bit for bit."""
    c, s = pair
    w = MixWeights(content_band=(0, 30), style_band=(30, None), ramp=6)
    assert mixing_mod.fast_split(w, c.n_vertices) is None
    assert np.array_equal(mix(c, s, w, route="fast"), mix(c, s, w))
    seen: list[float] = []
    mix(c, s, w, progress=lambda f, _s: seen.append(f))
    assert seen == sorted(seen) and seen[-1] == 1.0


def test_unaffordable_exact_route_is_refused_before_it_starts(pair, monkeypatch) -> None:
    """An exact band whose eigsh is predicted to exceed EXACT_MAX_SECONDS is a 4xx."""
    c, s = pair
    w = MixWeights(content_band=(0, 25), style_band=(25, 250))
    monkeypatch.setattr(mixing_mod, "choose_solver", lambda k, n: "eigsh")
    monkeypatch.setattr(mixing_mod, "EXACT_MAX_SECONDS", 1e-6)
    with pytest.raises(BandError) as ei:
        mix(c, s, w, route="exact")
    assert ei.value.code == "basis-too-large" and "route='auto'" in str(ei.value)


def test_auto_with_a_ramp_is_exact(pair, monkeypatch) -> None:
    """The bound is for a hard upper cut; a ramped upper edge is solved exactly."""
    c, s = pair
    monkeypatch.setattr(mixing_mod, "FAST_EXACT_MAX_K", 50)
    w = MixWeights(content_band=(0, 25), style_band=(25, 250), ramp=6)
    got, info = mix(c, s, w, route_tolerance=1.0, return_info=True)
    assert info["route"] == "exact"
    np.testing.assert_array_equal(got, mix(c, s, w, route="exact"))


def test_remixer_gain_moves_reuse_the_reconstruction(pair, full_bases) -> None:
    """Eq. 12 is linear in each gain: one Remixer through a sequence of weights equals
    the full mix every time, and a change of the gains alone does not read the
    eigenvectors again (replaced by NaN after the first mix: the answer stays finite
    and equal until a band edge moves)."""
    from dataclasses import replace

    from lineup.spectral import Remixer

    c, s = pair
    cb, sb = full_bases
    r = Remixer(cb, c.vertices, sb, s.vertices)
    seq = [
        MixWeights(content_band=(0, 30), style_band=(30, 120), ramp=4),
        MixWeights(content_band=(0, 30), style_band=(30, 120), ramp=4, style_gain=2.5),
        MixWeights(content_band=(0, 30), style_band=(30, 120), ramp=4, content_gain=0.0),
        MixWeights(content_band=(0, 40), style_band=(40, None), ramp=0, style_gain=0.7),
        MixWeights(content_band=(0, 30), style_band=(30, 120), ramp=4, style_gain=1.5),
    ]
    for w in seq:
        expect = mix_from_bases(cb, c.vertices, sb, s.vertices, w)
        assert np.abs(r.mix(w) - expect).max() < 1e-10 * c.diagonal
    w0 = seq[-1]
    before = r.mix(w0.model_copy(update={"style_gain": 3.0}))
    nan = np.full_like(np.asarray(sb.eigenvectors), np.nan)
    r.style_basis = replace(sb, eigenvectors=nan)
    r.content_basis = replace(cb, eigenvectors=np.full_like(np.asarray(cb.eigenvectors), np.nan))
    np.testing.assert_array_equal(r.mix(w0.model_copy(update={"style_gain": 3.0})), before)
    assert np.isfinite(r.mix(w0.model_copy(update={"style_gain": 0.2}))).all()
    assert np.isnan(r.mix(w0.model_copy(update={"ramp": 2.0}))).any()


def test_pair_bases_solve_what_the_style_term_reads(pair) -> None:
    """``own``: the content basis has the content band's modes and the style term reads
    the style's basis; ``shared``: one content basis of the style band's modes serves
    both terms (no second solve) and the filter is the content's."""
    c, s = pair
    w = MixWeights(content_band=(0, 20), style_band=(20, 60))
    n = mixing_mod.spectrum_size(c)
    cb, basis_for, form = mixing_mod.pair_bases(
        c, s, w, n, mode="own", route="exact", laplacian="cotangent", mass="voronoi",
        cache=None, stage=lambda f, st: None)
    assert cb.k == 20 and form is s
    assert basis_for(60).k == 60 and basis_for(60).n == s.n_vertices
    cb, basis_for, form = mixing_mod.pair_bases(
        c, s, w, n, mode="shared", route="exact", laplacian="cotangent", mass="voronoi",
        cache=None, stage=lambda f, st: None)
    assert cb.k == 60 and form is c and basis_for(60) is cb


def test_the_fast_routes_start_degree_is_the_first_styles_not_raised_by_a_hard_one(
        tmp_path) -> None:
    """The degree a topology's fast route starts at is written once (by the first
    style: a prototype set's calibration) and never raised: a noisy style climbs to
    its own degree, and the styles after it start where the first did -- a style's
    degree is the same whatever came between (a fresh cache seeded by the first style
    alone gives the same), and below the hard style's."""
    from lineup import cars
    from lineup.spectral.cache import BasisCache
    from lineup.store import LocalStore

    content = cars.prototype_family()["sedan"]
    first, later = cars.car("gt"), cars.car("rally")
    rng = np.random.default_rng(0)
    # noise at 0.2 % of the diagonal: energy in every mode, also at the cut
    hard = first.with_vertices(first.vertices + rng.normal(0, 2e-3 * first.diagonal,
                                                           first.vertices.shape))

    def degree(style: Mesh, cache: BasisCache) -> int:
        _, info = mix(content, style, None, route="auto", cache=cache,
                      route_tolerance=1e-4, return_info=True)
        assert info["route"] == "fast"
        return int(info["degree"])

    cache = BasisCache(LocalStore(tmp_path / "a"))
    d_first, d_hard, d_later = (degree(m, cache) for m in (first, hard, later))
    assert d_hard > d_first and d_later < d_hard
    seeded = BasisCache(LocalStore(tmp_path / "b"))
    assert degree(first, seeded) == d_first
    assert degree(later, seeded) == d_later  # no trace of the hard style
    assert degree(first, cache) == d_first
