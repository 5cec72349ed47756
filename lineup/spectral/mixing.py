"""Spectral projections, reconstruction and the paper's eigenspace mixing (Eq. 10-12).

With an M-orthonormal basis ``E`` (``E^T M E = I``) the paper's ``C = E^T V`` becomes
``C = E^T M V`` (its Eq. 10 assumes an orthogonal ``E``; for the generalized problem the
inner product is the mass-weighted one) and ``V = E C`` (Eq. 11) holds on the full
basis. Mixing (Eq. 12) is

    V_mix = E_c W_c C_c + E_s W_s C_s,

with the diagonal weights of :class:`~lineup.spectral.weights.MixWeights`. Three
choices of bases, one per spectral :data:`Method` (its basis mode in brackets):

``spectral``                the paper: each mesh in its own basis (``own``).
``spectral-shared``         the style mesh is projected onto the *content* mesh's basis
                            (``C_s = E_c^T M_c V_s``): no eigensolve of the style car at
                            all (``shared``).
``spectral-combinatorial``  both in the graph-Laplacian basis ``1 - D^-1 A``, which
                            depends on connectivity only and is therefore identical
                            across the family (``combinatorial``).

``mean``, the paper's baseline, is the vertex average and uses no spectrum.

A band that reaches the top of the spectrum is never summed mode by mode: with
``tail`` the constant weight above the resolved head (see :class:`Resolved`),

    sum_i w_i e_i c_i = tail * V + sum_{i<K} (w_i - tail) e_i c_i,

i.e. high-pass = ``V - low-pass`` from only ``K`` eigenvectors (exact: the full basis
reproduces ``V``). With ``route="fast"`` a band whose *upper* end is below the top
(the paper's ``[100, 3000)``) is split as

    sum_i w_i e_i c_i ~ E_K (w_K * C_K) + g * h(A) (V - E_K C_K),

with ``K`` the modes below the band's lower edge (+ramp), exact from ``eigsh``, and
``h(A)`` the Chebyshev low-pass of ``A = M^-1 L`` at the estimated eigenvalue of the
band's upper index (:mod:`.filters`). Vertices that no face uses keep the content's
positions.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Literal, get_args

import numpy as np

from ..deprecation import renamed, warn_renamed
from ..errors import BandError, TopologyMismatchError
from ..progress import Progress
from . import filters, multilevel
from .basis import Basis, choose_solver, compute_basis
from .laplacian import operator
from .weights import MixWeights, Resolved

if TYPE_CHECKING:
    from ..mesh import Mesh
    from .cache import BasisCache

BasisMode = Literal["own", "shared", "combinatorial"]
Route = Literal["auto", "exact", "fast"]
ROUTES: tuple[str, ...] = ("auto", "exact", "fast")

#: The mixing methods, one vocabulary for the library, the CLI and the API:
#: ``spectral`` each mesh in its own basis (the paper); ``spectral-shared`` the style
#: projected on the content's basis; ``spectral-combinatorial`` the graph-Laplacian
#: basis shared by the whole family; ``mean`` the paper's baseline, the vertex average.
Method = Literal["spectral", "spectral-shared", "spectral-combinatorial", "mean"]
#: The methods that use a spectrum (all but ``mean``).
SpectralMethod = Literal["spectral", "spectral-shared", "spectral-combinatorial"]
METHODS: tuple[str, ...] = get_args(Method)
#: method -> the ``basis`` mode of :func:`mix` (``None``: no spectrum)
BASIS_OF_METHOD: dict[str, BasisMode | None] = {
    "spectral": "own",
    "spectral-shared": "shared",
    "spectral-combinatorial": "combinatorial",
    "mean": None,
}
#: the deprecated ``basis=`` modes of :func:`mix` -> the method each stands for
METHOD_OF_BASIS: dict[str, str] = {m: method for method, m in BASIS_OF_METHOD.items() if m}

#: In the fast route, bands needing at most this many modes are still solved exactly.
FAST_EXACT_MAX_K = 400
#: ``route="auto"``: largest a-posteriori estimate of the fast route's area-RMS
#: deviation from the exact route, as a fraction of the bbox diagonal.
AUTO_TOLERANCE = 1e-4
#: The fast route raises its degree up to this while its estimate is too large
#: (polynomial / rational filter).
MAX_DEGREE = 2400
MAX_RATIONAL_DEGREE = 800
#: ``route="auto"`` does not fall back to an exact eigsh predicted to take longer.
EXACT_MAX_SECONDS = 600.0


def _as_array(V: Any) -> np.ndarray:
    V = np.asarray(getattr(V, "vertices", V), dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise BandError(f"vertex array must be (n, 3), got {V.shape}")
    return V


def project(basis: Basis, V: np.ndarray, k: int | None = None) -> np.ndarray:
    """Spectral coefficients ``C = E^T M V`` (``(k, 3)``), the paper's Eq. 10."""
    V = _as_array(V)
    if V.shape[0] != basis.n:
        raise TopologyMismatchError(
            f"vertex array has {V.shape[0]} rows, the basis is for {basis.n} vertices"
        )
    k = basis.k if k is None else k
    E = basis.eigenvectors[:, :k]
    MV = (basis.mass[:, None] * V).astype(E.dtype, copy=False)
    return np.asarray(E.T @ MV, dtype=np.float64)


def reconstruct(basis: Basis, C: np.ndarray, *, fill: np.ndarray | None = None) -> np.ndarray:
    """``V = E C`` (Eq. 11) with the first ``len(C)`` modes.

    Unreferenced vertices (mass 0, not spanned by the basis) take ``fill``'s rows.
    """
    C = np.asarray(C, dtype=np.float64)
    E = basis.eigenvectors[:, : C.shape[0]]
    out = np.asarray(E @ C.astype(E.dtype, copy=False), dtype=np.float64)
    if fill is not None:
        unref = ~basis.referenced
        if unref.any():
            out[unref] = _as_array(fill)[unref]
    return out


def lowpass(basis: Basis, V: np.ndarray, k: int) -> np.ndarray:
    """Low-pass compression: reconstruction from the first ``k`` modes only."""
    if k > basis.k:
        raise BandError(f"low-pass of {k} modes needs a basis of >= {k} modes, got {basis.k}")
    return reconstruct(basis, project(basis, V, k), fill=V)


def band_part(basis: Basis, V: np.ndarray, w: Resolved) -> np.ndarray:
    """``sum_i w_i e_i c_i`` over all modes, using only ``w.k`` eigenvectors.

    ``tail * V + E_K ((w_K - tail) * C_K)`` (exact for a complete spectrum).
    """
    V = _as_array(V)
    if w.k > basis.k:
        raise BandError(
            f"the weights need {w.k} modes but the basis has only {basis.k}", code="invalid-band"
        )
    out = w.tail * V if w.tail != 0.0 else np.zeros_like(V)
    if w.k:
        # only the columns with a non-zero coefficient are read (the style band skips
        # its first 100 modes): this is most of the re-mix cost
        coef = w.head - w.tail
        nz = np.flatnonzero(coef)
        if nz.size:
            lo, hi = int(nz[0]), int(nz[-1]) + 1
            E = basis.eigenvectors[:, lo:hi]
            MV = (basis.mass[:, None] * V).astype(E.dtype, copy=False)
            C = E.T @ MV
            C *= coef[lo:hi, None].astype(C.dtype)
            out += E @ C
    return out


def _check_same_topology(a: Basis, b: Basis) -> None:
    if a.n != b.n or (a.topology_id and b.topology_id and a.topology_id != b.topology_id):
        raise TopologyMismatchError(
            f"content basis is for topology {a.topology_id or a.n} but style basis is for "
            f"{b.topology_id or b.n}: spectral mixing needs identical connectivity",
            content_topology=a.topology_id,
            style_topology=b.topology_id,
        )


def mix_from_bases(
    content_basis: Basis,
    content_V: np.ndarray,
    style_basis: Basis,
    style_V: np.ndarray,
    weights: MixWeights | dict | None = None,
) -> np.ndarray:
    """Eq. 12 from precomputed bases: projections and sums only, no solve (real time).

    For the shared-basis mode pass the content basis twice. Returns ``(n, 3)``.
    """
    w = MixWeights.parse(weights)
    _check_same_topology(content_basis, style_basis)
    Vc = _as_array(content_V)
    Vs = _as_array(style_V)
    wc = w.content(content_basis.n_modes or content_basis.n)
    ws = w.style(style_basis.n_modes or style_basis.n)
    out = band_part(content_basis, Vc, wc) + band_part(style_basis, Vs, ws)
    return keep_unreferenced(out, content_basis, Vc)


class Remixer:
    """Real-time re-mixing of one content/style pair while only the weights change.

    The paper's "manual fine-tuning of the eigendecomposition mixing in real time": the
    coefficients ``C_c = E_c^T M_c V_c`` and ``C_s = E_s^T M_s V_s`` do not depend on the
    weights, so they are computed once here and :meth:`mix` is a single pass over the
    band's eigenvectors (``E[:, lo:hi] (w * C)``). Equal to :func:`mix_from_bases`
    (tested); for the shared mode pass the content basis twice.

    Eq. 12 is linear in each gain (:meth:`MixWeights.content` / ``style`` scale the
    whole resolved weight vector, head and tail), so the two parts are kept at gain 1
    for the last band shape: a move of a gain slider is two scaled sums of ``(n, 3)``
    arrays (and the prolongation), not a pass over the eigenvectors -- which for the
    style band of a 6k car is the 70 MB of float32 that bound a re-mix's time.

    On a coarse level (``prolongation`` = the level's ``P``) with ``fine`` = the fine
    content and style vertices, a band to the top keeps the fine meshes' detail as
    :func:`~lineup.spectral.multilevel.lift` does: ``P (X_c - t R V) + t V``.
    """

    def __init__(
        self,
        content_basis: Basis,
        content_V: np.ndarray,
        style_basis: Basis,
        style_V: np.ndarray,
        prolongation: Any = None,
        fine: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        _check_same_topology(content_basis, style_basis)
        self.prolongation = prolongation
        # with a prolongation: the fine content and style vertices, which a band to the
        # top keeps its detail from (multilevel.lift); without them such a band is the
        # prolongated coarse mix
        self.fine = None if fine is None else (_as_array(fine[0]), _as_array(fine[1]))
        self.content_basis, self.style_basis = content_basis, style_basis
        self.content_V, self.style_V = _as_array(content_V), _as_array(style_V)
        self.content_C = project(content_basis, self.content_V)
        self.style_C = project(style_basis, self.style_V)
        # (band shape, content part, style part) at gain 1, replaced as one tuple so
        # concurrent mixes (the API's thread pool) see a consistent triple
        self._unit: tuple[str, np.ndarray, np.ndarray] | None = None

    @staticmethod
    def _part(basis: Basis, V: np.ndarray, C: np.ndarray, w: Resolved) -> np.ndarray:
        if w.k > basis.k:
            raise BandError(
                f"the weights need {w.k} modes but the basis has only {basis.k}",
                code="invalid-band",
            )
        out = w.tail * V if w.tail != 0.0 else np.zeros_like(V)
        coef = w.head - w.tail
        nz = np.flatnonzero(coef)
        if nz.size:
            lo, hi = int(nz[0]), int(nz[-1]) + 1
            E = basis.eigenvectors[:, lo:hi]
            wc = (coef[lo:hi, None] * C[lo:hi]).astype(E.dtype)
            out += E @ wc
        return out

    def _unit_parts(self, w: MixWeights) -> tuple[np.ndarray, np.ndarray]:
        """Content and style parts of ``w``'s bands at gain 1 (memoised: last shape)."""
        unit = w.model_copy(update={"content_gain": 1.0, "style_gain": 1.0})
        key = unit.model_dump_json()
        memo = self._unit
        if memo is not None and memo[0] == key:
            return memo[1], memo[2]
        cb, sb = self.content_basis, self.style_basis
        a = self._part(cb, self.content_V, self.content_C, unit.content(cb.n_modes or cb.n))
        b = self._part(sb, self.style_V, self.style_C, unit.style(sb.n_modes or sb.n))
        a.flags.writeable = b.flags.writeable = False  # shared by later calls
        self._unit = (key, a, b)
        return a, b

    def mix(self, weights: MixWeights | dict | None = None) -> np.ndarray:
        """Eq. 12 for new weights: reconstruction only, no projection; a change of the
        gains alone reuses the last reconstruction (see the class docstring)."""
        w = MixWeights.parse(weights)
        a, b = self._unit_parts(w)
        out = w.content_gain * a + w.style_gain * b
        out = keep_unreferenced(out, self.content_basis, self.content_V)
        if self.prolongation is None:
            return out
        if self.fine is not None:
            # the fine mesh's tails, as the library's lift reads them (a band to the top
            # has its gain there, on any spectrum its lower edge lies in)
            n_fine = self.fine[0].shape[0]
            tc, ts = w.content(n_fine).tail, w.style(n_fine).tail
            if tc != 0.0 or ts != 0.0:
                # the same arithmetic as multilevel.lift, on this level's matrices
                for t, Vl in ((tc, self.content_V), (ts, self.style_V)):
                    if t != 0.0:
                        out = out - t * Vl
                fine = multilevel.prolongate(self.prolongation, out)
                for t, V in zip((tc, ts), self.fine, strict=True):
                    if t != 0.0:
                        fine += t * V
                return fine
        return multilevel.prolongate(self.prolongation, out)


def keep_unreferenced(out: np.ndarray, basis: Basis, Vc: np.ndarray) -> np.ndarray:
    """Vertices no face references have no spectrum: they keep the content's position."""
    unref = ~basis.referenced
    if unref.any():
        out[unref] = Vc[unref]
    return out


def mean_mesh(a: Any, b: Any) -> np.ndarray:
    """The paper's baseline (Sec. 3.3): the per-vertex average of two meshes."""
    Va, Vb = _as_array(a), _as_array(b)
    if Va.shape != Vb.shape:
        raise TopologyMismatchError(f"cannot average meshes of shapes {Va.shape} and {Vb.shape}")
    return 0.5 * (Va + Vb)


# ------------------------------------------------------------------ bases on demand


def bases_of_mesh(
    mesh: Mesh,
    laplacian: str,
    mass: str,
    cache: BasisCache | None,
    progress: Progress | None = None,
) -> Callable[[int], Basis]:
    """``k -> the first k modes of mesh`` (from the cache when given)."""
    return lambda k: get_basis(mesh, k, laplacian=laplacian, mass=mass, cache=cache,
                               progress=progress)


def get_basis(
    mesh: Mesh,
    k: int,
    *,
    laplacian: str = "cotangent",
    mass: str = "voronoi",
    cache: BasisCache | None = None,
    progress: Progress | None = None,
) -> Basis:
    """``k`` modes of ``mesh`` from ``cache`` (computed and stored on a miss)."""
    k = max(int(k), 1)
    if cache is not None:
        return cache.get_or_compute(mesh, k, laplacian=laplacian, mass=mass, progress=progress)
    return compute_basis(mesh, k, laplacian=laplacian, mass=mass, progress=progress)


def fast_split(w: MixWeights, n: int) -> tuple[int, int, float] | None:
    """For the fast route: ``(K exact modes, upper cut index, gain)`` of the style band.

    ``None`` when the band needs no polynomial (it reaches the top, it is small
    enough to solve exactly, or it is an explicit array).
    """
    if w.style_weights is not None:
        return None
    res = w.style(n)
    lo, _ = w.style_band
    if res.tail != 0.0 or res.k <= FAST_EXACT_MAX_K:
        return None
    hi = w.style_band[1]
    assert hi is not None
    k_lo = max(1, min(n, int(math.ceil(lo + w.ramp / 2.0))))
    return k_lo, int(hi), float(w.style_gain)


def filter_parameters(
    form_mesh: Mesh,
    form: filters.SymmetricForm,
    cut: int,
    laplacian: str,
    mass: str,
    cache: BasisCache | None = None,
) -> tuple[float, filters.Cut]:
    """``(lambda_max bound, the cut below mode index cut)`` of an operator, memoised.

    Both depend only on the mesh and the operator, so a cached prototype never pays
    the Lanczos / KPM / inertia iterations twice (this keeps the shared fast route
    cheap).
    """
    name = f"{form_mesh.geometry_hash}-{laplacian}-{mass}-cut{cut}-inertia"
    if cache is not None:
        hit = cache.get_meta(name)
        if hit is not None:
            return float(hit["lmax"]), filters.Cut(**hit["cut"])
    lmax = filters.spectral_bound(form)
    found = filters.locate_cut(form, cut, lmax)
    if cache is not None:
        cache.put_meta(name, {"lmax": lmax, "cut": dataclasses.asdict(found)})
    return lmax, found


def style_band_fast(
    style: Mesh,
    style_basis: Basis,
    form_mesh: Mesh,
    k_exact: int,
    cut: int,
    gain: float,
    res: Resolved,
    laplacian: str,
    mass: str,
    degree: int | None,
    cache: BasisCache | None = None,
    tolerance_abs: float | None = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """``E_K (w_K * C_K) + g h(A) (V - E_K C_K)`` on the referenced vertices, and its info.

    ``A`` is the operator of ``form_mesh`` (the style itself for own bases, the
    content for the shared basis) and ``style_basis`` its first ``K`` modes. The
    degree starts at ``degree`` and grows (:func:`next_degree`, up to ``MAX_DEGREE``)
    while the a-posteriori estimate of the area-RMS deviation from the exact route (see
    :meth:`.filters.StepFilter.bound`) exceeds ``tolerance_abs``; ``info`` reports
    the estimate (absolute, in mesh units), the degree and how the cut was found.
    """
    Vs = _as_array(style)
    op = operator(form_mesh, laplacian, mass)  # type: ignore[arg-type]
    ref = op.referenced
    form = filters.SymmetricForm(op.L[ref][:, ref].tocsr(), op.mass[ref])
    lmax, found = filter_parameters(form_mesh, form, cut, laplacian, mass, cache)
    C = project(style_basis, Vs, k_exact)
    E = style_basis.eigenvectors[:, :k_exact]
    low_exact = np.asarray(E @ (res.head[:k_exact, None] * C), dtype=np.float64)
    resid = (Vs - np.asarray(E @ C, dtype=np.float64))[ref]
    sqrt_area = math.sqrt(float(form.mass.sum()))
    ambiguity = 0.0
    if not found.exact:
        # modes inside the KPM bracket may sit on either side of the true cut: add
        # their energy (a band-pass of the bracket) to the bound
        band = filters.step_coefficients(2.0 * found.lam_hi / lmax - 1.0, filters.DEFAULT_DEGREE)
        band -= filters.step_coefficients(2.0 * found.lam_lo / lmax - 1.0, filters.DEFAULT_DEGREE)
        ambiguity = filters.m_norm(form.mass, filters.apply_series(form, resid, band, lmax))
    hint_name = degree_hint_name(form_mesh.topology_id, laplacian, mass, cut)
    hint = None
    auto = degree is None
    if auto and cache is not None and tolerance_abs is not None:
        # a family shares its connectivity and (nearly) its spectrum: start at the
        # degree the first mesh of this topology needed (the prototype set's
        # calibration) instead of climbing from the default again
        hint = cache.get_meta(hint_name)
        if hint is not None:
            degree = int(hint["degree"])
    filt_ = filters.step_filter(form, found.lam, lmax, degree)
    max_degree = MAX_DEGREE if filt_.kind == "polynomial" else MAX_RATIONAL_DEGREE
    while True:
        y = filt_.apply(resid)
        bound = filt_.bound(y) + ambiguity
        estimate = abs(gain) * bound / sqrt_area
        if tolerance_abs is None or estimate <= tolerance_abs or filt_.degree >= max_degree:
            break
        filt_ = filters.step_filter(
            form, found.lam, lmax, next_degree(filt_.degree, estimate, tolerance_abs, max_degree),
            filt_.kind,
        )
    deg = filt_.degree
    if (auto and hint is None and cache is not None and tolerance_abs is not None
            and estimate <= tolerance_abs):
        # written once, never raised: a style that needs more climbs from here on its
        # own; raising the start for every later style (what this did) made a family's
        # line-ups after one hard style 3x the work (degree 630 for styles that meet
        # the tolerance at 220: bench/scale_service.py, docs/performance.md)
        cache.put_meta(hint_name, {"degree": deg, "kind": filt_.kind})
    filt = np.zeros_like(Vs)
    filt[ref] = y
    info = {
        "route": "fast",
        "degree": deg,
        "filter": filt_.kind,
        "error_estimate_abs": estimate,
        "cut_eigenvalue": found.lam,
        "cut_exact": found.exact,
        "lambda_max": lmax,
    }
    return low_exact + gain * filt, info


def degree_hint_name(topology_id: str, laplacian: str, mass: str, cut: int) -> str:
    """The cache entry of the degree a topology's fast route starts at
    (:func:`style_band_fast`). ``start-degree``: the entries named ``degree`` were raised
    by every style that needed more, so a store keeps those it has and ignores them."""
    return f"{topology_id}-{laplacian}-{mass}-cut{cut}-start-degree"


def next_degree(degree: int, estimate: float, tolerance: float, max_degree: int) -> int:
    """The degree predicted to bring ``estimate`` below ``0.9 tolerance``.

    The estimate is the energy of the modes inside the roll-off, whose width is
    ``~1/degree``, so it falls like ``degree^-1/2`` when the residual's spectrum is
    flat near the cut; measured on the cars it falls like ``degree^-0.55 .. -0.6``
    (polynomial and rational), so the exponent ``0.55`` over-predicts slightly. At least
    ``1.25 x`` per step, at most ``max_degree``.
    """
    want = degree * (estimate / (0.9 * tolerance)) ** (1.0 / 0.55)
    return int(min(max_degree, max(math.ceil(1.25 * degree), math.ceil(want / 10.0) * 10)))


def exact_feasible(n: int, k: int) -> bool:
    """Whether the exact route's ``k``-mode basis of an ``n``-vertex mesh is affordable.

    Dense for ``k > 0.1 n`` needs ``n <= DENSE_MAX_N``; ``eigsh`` costs about
    ``4.8e-9 n k^2`` s (docs/spectral.md), so more than ``EXACT_MAX_SECONDS`` is
    refused rather than started.
    """
    return choose_solver(k, n) == "dense" or 4.8e-9 * n * k * k <= EXACT_MAX_SECONDS


def cached_exact(
    cache: BasisCache | None, form_mesh: Mesh, k: int, laplacian: str, mass: str
) -> Basis | None:
    """A basis of ``form_mesh`` with ``>= k`` modes that ``cache`` holds already (the
    exact route at the cost of a lookup and, for a local store, a memory map), else
    ``None``. Nothing is computed and a miss is not counted."""
    if cache is None:
        return None
    return cache.peek(form_mesh, k, laplacian, mass)


def style_term(
    style: Mesh,
    basis_for: Callable[[int], Basis],
    form_mesh: Mesh,
    w: MixWeights,
    n_modes: int,
    *,
    route: Route,
    tolerance_abs: float,
    laplacian: str,
    mass: str,
    degree: int | None,
    cache: BasisCache | None = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """The style term ``E_s W_s C_s`` of Eq. 12 by the requested route, and its info.

    ``basis_for(k)`` returns the basis the style is expanded in (the style's own, or
    the content's for the shared mode) of ``form_mesh``. ``route="auto"`` takes the
    cheapest route that meets ``tolerance_abs`` given what is cached:

    1. a cached exact basis of ``form_mesh`` that covers the style band (``>= k``
       modes, :func:`cached_exact`): the exact route, nearly free (``reason``
       ``cached``);
    2. else the fast route, kept when its a-posteriori estimate is ``<= tolerance_abs``
       (mesh units, area-RMS; ``estimate``), else the exact solve (``fast_rejected``,
       ``estimate-above-tolerance``) -- unless that is unaffordable
       (:func:`exact_feasible`): the fast result stays, flagged (``exact-unaffordable``).

    A band that needs no filter (it reaches the top, is small, or is given mode by
    mode) is exact (``few-modes``), and so are weights with a ramp under ``auto``
    (``ramp``: the bound is for a hard cut). ``exact`` and ``fast`` are ``requested``.
    The ``reason`` is in the info.
    """
    ws = w.style(n_modes)
    split = fast_split(w, n_modes) if route != "exact" else None
    # "solver": the route asked for (the key the route info has always had)
    info: dict[str, Any] = {"solver": route}
    if route == "auto" and split is not None:
        hit = cached_exact(cache, form_mesh, ws.k, laplacian, mass)
        if hit is not None:
            info.update(route="exact", error_estimate_abs=0.0, reason="cached",
                        tolerance_abs=tolerance_abs)
            return band_part(hit, style.vertices, ws), info
        if w.ramp > 0:
            # the estimate bounds the deviation from a *hard* upper cut; with a ramp the
            # exact route's upper edge is a raised cosine, which it does not bound
            split, info["reason"] = None, "ramp"
    if split is not None:
        part, fast_info = style_band_fast(
            style, basis_for(split[0]), form_mesh, *split, ws, laplacian, mass,
            degree, cache, tolerance_abs if route == "auto" else None,
        )
        info.update(fast_info, tolerance_abs=tolerance_abs)
        ok = fast_info["error_estimate_abs"] <= tolerance_abs
        if route == "fast" or ok:
            info["reason"] = "requested" if route == "fast" else "estimate"
            return part, info
        if not exact_feasible(n_modes, ws.k):
            info.update(exact_unavailable=True, reason="exact-unaffordable")
            return part, info
        info["fast_rejected"] = {k: fast_info[k] for k in ("degree", "error_estimate_abs")}
        info["reason"] = "estimate-above-tolerance"
    elif not exact_feasible(n_modes, ws.k):
        raise BandError(
            f"the exact route needs {ws.k} eigenvectors of a {n_modes}-vertex mesh "
            f"(about {4.8e-9 * n_modes * ws.k**2:.0f} s and {8 * n_modes * ws.k / 2**30:.1f} "
            "GB); use route='auto' or a smaller band",
            code="basis-too-large",
        )
    sb = basis_for(ws.k)
    info.setdefault("reason", "requested" if route == "exact" else "few-modes")
    info.update(route="exact", error_estimate_abs=0.0)
    return band_part(sb, style.vertices, ws), info


def relative_info(info: dict[str, Any], diagonal: float) -> dict[str, Any]:
    """``info`` with the estimate and the route tolerance also relative to a bbox diagonal.

    ``tolerance`` repeats ``route_tolerance`` for one release (its old name).
    """
    out = dict(info)
    d = diagonal if diagonal > 0 else 1.0
    out["error_estimate"] = info.get("error_estimate_abs", 0.0) / d
    if "tolerance_abs" in info:
        out["route_tolerance"] = out["tolerance"] = info["tolerance_abs"] / d
    return out


def mix(
    content: Mesh,
    style: Mesh,
    weights: MixWeights | dict | None = None,
    *,
    method: Method = "spectral",
    route: Route = "auto",
    cache: BasisCache | None = None,
    progress: Progress | None = None,
    laplacian: str = "cotangent",
    mass: str = "voronoi",
    degree: int | None = None,
    route_tolerance: float = AUTO_TOLERANCE,
    return_info: bool = False,
    basis: BasisMode | None = None,
    solver: Route | None = None,
    tolerance: float | None = None,
) -> np.ndarray | tuple[np.ndarray, dict[str, Any]]:
    """Mix the low band of ``content`` with the high band of ``style`` (Eq. 12).

    Parameters
    ----------
    content, style
        Meshes with identical connectivity.
    weights
        :class:`MixWeights` (or a dict of its fields); default: the paper's bands.
    method
        ``spectral`` (each mesh in its own basis, the paper), ``spectral-shared`` (style
        projected onto the content basis), ``spectral-combinatorial`` (the family-wide
        graph basis; ``laplacian`` is ignored) or ``mean`` (the paper's baseline, the
        vertex average: no spectrum, the other options are ignored).
    route
        ``auto`` (default: the fast route when its a-posteriori error estimate is
        within ``route_tolerance``, else exact; a mesh above
        ``multilevel.MULTILEVEL_MIN_N`` mixes on a coarse level, a band to the top
        with its fine detail added back, ``info["level"]``), ``exact`` (eigenvectors
        of the mesh itself for every mode a band touches, never a coarse level) or
        ``fast`` (the upper end of the style band by a Chebyshev
        filter, see the module docstring).
    cache
        A :class:`~lineup.spectral.cache.BasisCache`; bases are computed once.
    progress
        ``progress(fraction, stage)``.
    route_tolerance
        ``auto``'s bound on the estimated area-RMS deviation from the exact route, as
        a fraction of the content's bbox diagonal.
    return_info
        Also return the route info: ``route`` (``exact``/``fast``/``mean``),
        ``error_estimate`` (relative to the diagonal) and ``error_estimate_abs``,
        ``route_tolerance``, ``degree``, ...
    basis, solver, tolerance
        Deprecated spellings of ``method`` (``own``/``shared``/``combinatorial``),
        ``route`` and ``route_tolerance``; they warn and still work for one release.

    Returns
    -------
    numpy.ndarray
        ``(n, 3)`` mixed vertex positions in the content's vertex order (and the info
        dict with ``return_info=True``).
    """
    method = renamed("mix", "basis", method_of_basis(basis), "method", method, "spectral")
    route = renamed("mix", "solver", solver, "route", route, "auto")
    route_tolerance = renamed("mix", "tolerance", tolerance, "route_tolerance",
                              route_tolerance, AUTO_TOLERANCE)
    mode = basis_mode(method)
    if mode is None:
        V = mean_mesh(content, style)
        return (V, {"route": "mean"}) if return_info else V
    check_pair(content, style)
    check_route(route)
    w = MixWeights.parse(weights)
    n_modes = spectrum_size(content)
    level = multilevel.level_for(content, w, n_modes, cache) if route != "exact" else None
    if level is not None:
        # a large mix: on the coarse level (detected or decimated), prolongated; a band
        # to the top adds back its fine detail (multilevel.lift: no fine eigensolve)
        lc, ls = level.restrict(content), level.restrict(style)
        Vl, info = mix(  # type: ignore[misc]
            lc, ls, w, method=method, route=route,
            cache=cache, progress=progress, laplacian=laplacian, mass=mass, degree=degree,
            route_tolerance=route_tolerance, return_info=True,
        )
        tc, ts = multilevel.tails(w, n_modes)
        out = multilevel.lift(level, Vl, [(tc, content.vertices, lc.vertices),
                                          (ts, style.vertices, ls.vertices)])
        info["level"] = multilevel.lift_summary(level, w, n_modes)
        return (out, info) if return_info else out
    out, info = mix_on_mesh(
        content, style, w, mode=mode, route=route, route_tolerance=route_tolerance,
        cache=cache, progress=progress, laplacian=laplacian, mass=mass, degree=degree,
    )
    return (out, info) if return_info else out


def method_of_basis(basis: str | None) -> str | None:
    """The :data:`Method` a deprecated ``basis=`` mode stands for (unknown ones pass on)."""
    if basis is None:
        return None
    return METHOD_OF_BASIS.get(basis, basis)


def basis_mode(method: str) -> BasisMode | None:
    """The basis mode of ``method`` (``None`` for ``mean``); unknown methods raise."""
    if method not in BASIS_OF_METHOD:
        raise BandError(f"unknown method {method!r}; one of {', '.join(METHODS)}")
    return BASIS_OF_METHOD[method]


def check_route(route: str) -> None:
    """Raise :class:`BandError` unless ``route`` is one of :data:`ROUTES`."""
    if route not in ROUTES:
        raise BandError(f"route must be auto, exact or fast, got {route!r}")


def check_pair(content: Mesh, style: Mesh) -> None:
    """Raise :class:`TopologyMismatchError` naming both topology ids on a mismatch."""
    if content.topology_id != style.topology_id:
        raise TopologyMismatchError(
            f"content {content.name!r} has topology {content.topology_id} but style "
            f"{style.name!r} has {style.topology_id}: spectral mixing needs identical "
            "connectivity",
            content_topology=content.topology_id,
            style_topology=style.topology_id,
        )


def mix_on_mesh(
    content: Mesh,
    style: Mesh,
    w: MixWeights,
    *,
    mode: BasisMode,
    route: Route,
    route_tolerance: float,
    cache: BasisCache | None,
    progress: Progress | None,
    laplacian: str,
    mass: str,
    degree: int | None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Eq. 12 on the meshes themselves (no coarse level): ``E_c W_c C_c + E_s W_s C_s``.

    The content term is :func:`band_part` of the content basis, the style term
    :func:`style_term` by ``route``; returns the mixed vertices and the route info with
    the estimate relative to the content's diagonal (:func:`relative_info`).
    """
    lap = "combinatorial" if mode == "combinatorial" else laplacian
    n_modes = spectrum_size(content)

    def stage(f: float, s: str) -> None:
        if progress:
            progress(f, s)

    stage(0.0, "content basis")
    cb, basis_for, form_mesh = pair_bases(content, style, w, n_modes, mode=mode, route=route,
                                          laplacian=lap, mass=mass, cache=cache, stage=stage)
    part, info = style_term(
        style, basis_for, form_mesh, w, n_modes, route=route,
        tolerance_abs=route_tolerance * content.diagonal, laplacian=lap, mass=mass,
        degree=degree, cache=cache,
    )
    stage(0.8, "mixing")
    Vc = np.asarray(content.vertices)
    out = keep_unreferenced(band_part(cb, Vc, w.content(n_modes)) + part, cb, Vc)
    stage(1.0, "done")
    return out, relative_info(info, content.diagonal)


def pair_bases(
    content: Mesh,
    style: Mesh,
    w: MixWeights,
    n_modes: int,
    *,
    mode: BasisMode,
    route: Route,
    laplacian: str,
    mass: str,
    cache: BasisCache | None,
    stage: Callable[[float, str], None],
) -> tuple[Basis, Callable[[int], Basis], Mesh]:
    """``(content basis, k -> the basis the style term reads, the filter's mesh)``.

    ``own``: the content basis has the content band's modes; the style term reads the
    style's own basis and its filter is of the style's operator. ``shared`` and
    ``combinatorial``: one basis serves both terms, so the content basis is solved for
    as many modes as the style term will read first (the fast route's exact head, or
    the whole style band), and the filter is of the content's operator.
    """
    kc = w.content(n_modes).k
    if mode != "own":
        split = fast_split(w, n_modes) if route != "exact" else None
        kc = max(kc, split[0] if split else w.style(n_modes).k)
    cb = get_basis(content, kc, laplacian=laplacian, mass=mass, cache=cache)
    if mode == "own":
        stage(0.4, "style basis")
        return cb, bases_of_mesh(style, laplacian, mass, cache), style

    def basis_for(k: int) -> Basis:
        if cb.k >= k:
            return cb
        return get_basis(content, k, laplacian=laplacian, mass=mass, cache=cache)

    return cb, basis_for, content


def spectrum_size(mesh: Mesh) -> int:
    """Number of referenced vertices: the size of the mesh's Laplacian spectrum."""
    used = np.zeros(mesh.n_vertices, dtype=bool)
    used[np.asarray(mesh.faces).ravel()] = True
    return int(used.sum())


def mix_by_method(
    content: Mesh,
    style: Mesh,
    weights: MixWeights | dict | None = None,
    *,
    method: Method = "spectral",
    **kwargs: Any,
) -> np.ndarray | tuple[np.ndarray, dict[str, Any]]:
    """Deprecated (one release): :func:`mix`, which now takes ``method=`` itself."""
    warn_renamed("mix_by_method()", "mix_by_method()", "mix(method=...)")
    return mix(content, style, weights, method=method, **kwargs)
