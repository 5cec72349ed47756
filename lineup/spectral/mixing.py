"""Spectral projections, reconstruction and the paper's eigenspace mixing (Eq. 10-12).

With an M-orthonormal basis ``E`` (``E^T M E = I``) the paper's ``C = E^T V`` becomes
``C = E^T M V`` (its Eq. 10 assumes an orthogonal ``E``; for the generalized problem the
inner product is the mass-weighted one) and ``V = E C`` (Eq. 11) holds on the full
basis. Mixing (Eq. 12) is

    V_mix = E_c W_c C_c + E_s W_s C_s,

with the diagonal weights of :class:`~lineup.spectral.weights.MixWeights`. Three
choices of bases:

``own``            the paper: each mesh in its own basis.
``shared``         the style mesh is projected onto the *content* mesh's basis
                   (``C_s = E_c^T M_c V_s``): no eigensolve of the style car at all.
``combinatorial``  both in the graph-Laplacian basis ``1 - D^-1 A``, which depends on
                   connectivity only and is therefore identical across the family.

A band that reaches the top of the spectrum is never summed mode by mode: with
``tail`` the constant weight above the resolved head (see :class:`Resolved`),

    sum_i w_i e_i c_i = tail * V + sum_{i<K} (w_i - tail) e_i c_i,

i.e. high-pass = ``V - low-pass`` from only ``K`` eigenvectors (exact: the full basis
reproduces ``V``). With ``solver="fast"`` a band whose *upper* end is below the top
(the paper's ``[100, 3000)``) is split as

    sum_i w_i e_i c_i ~ E_K (w_K * C_K) + g * h(A) (V - E_K C_K),

with ``K`` the modes below the band's lower edge (+ramp), exact from ``eigsh``, and
``h(A)`` the Chebyshev low-pass of ``A = M^-1 L`` at the estimated eigenvalue of the
band's upper index (:mod:`.filters`). Vertices that no face uses keep the content's
positions.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Literal, get_args

import numpy as np

from ..errors import BandError, TopologyMismatchError
from ..progress import Progress
from . import filters
from .basis import Basis, compute_basis
from .laplacian import operator
from .weights import MixWeights, Resolved

if TYPE_CHECKING:
    from ..mesh import Mesh
    from .cache import BasisCache

BasisMode = Literal["own", "shared", "combinatorial"]
Route = Literal["exact", "fast"]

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

#: In the fast route, bands needing at most this many modes are still solved exactly.
FAST_EXACT_MAX_K = 400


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
    """

    def __init__(
        self,
        content_basis: Basis,
        content_V: np.ndarray,
        style_basis: Basis,
        style_V: np.ndarray,
    ) -> None:
        _check_same_topology(content_basis, style_basis)
        self.content_basis, self.style_basis = content_basis, style_basis
        self.content_V, self.style_V = _as_array(content_V), _as_array(style_V)
        self.content_C = project(content_basis, self.content_V)
        self.style_C = project(style_basis, self.style_V)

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

    def mix(self, weights: MixWeights | dict | None = None) -> np.ndarray:
        """Eq. 12 for new weights: reconstruction only, no projection."""
        w = MixWeights.parse(weights)
        cb, sb = self.content_basis, self.style_basis
        wc = w.content(cb.n_modes or cb.n)
        ws = w.style(sb.n_modes or sb.n)
        out = self._part(cb, self.content_V, self.content_C, wc)
        out += self._part(sb, self.style_V, self.style_C, ws)
        return keep_unreferenced(out, cb, self.content_V)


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
    degree: int,
    laplacian: str,
    mass: str,
    cache: BasisCache | None = None,
) -> tuple[float, float]:
    """``(lambda_max bound, lambda at mode index cut)`` of an operator, memoised in ``cache``.

    Both depend only on the mesh and the operator, so a cached prototype never pays
    the Lanczos / KPM iterations twice (this is what keeps the shared fast route cheap).
    """
    name = f"{form_mesh.geometry_hash}-{laplacian}-{mass}-cut{cut}-deg{degree}"
    if cache is not None:
        hit = cache.get_meta(name)
        if hit is not None:
            return float(hit["lmax"]), float(hit["lam_cut"])
    lmax = filters.spectral_bound(form)
    lam = filters.eigenvalue_at_index(form, cut, lmax, degree=degree)
    if cache is not None:
        cache.put_meta(name, {"lmax": lmax, "lam_cut": lam, "cut": cut, "degree": degree})
    return lmax, lam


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
    degree: int,
    cache: BasisCache | None = None,
) -> np.ndarray:
    """``E_K (w_K * C_K) + g h(A) (V - E_K C_K)`` on the referenced vertices.

    ``A`` is the operator of ``form_mesh`` (the style itself for own bases, the
    content for the shared basis) and ``style_basis`` its first ``K`` modes.
    """
    Vs = _as_array(style)
    op = operator(form_mesh, laplacian, mass)  # type: ignore[arg-type]
    ref = op.referenced
    form = filters.SymmetricForm(op.L[ref][:, ref].tocsr(), op.mass[ref])
    lmax, lam = filter_parameters(form_mesh, form, cut, degree, laplacian, mass, cache)
    C = project(style_basis, Vs, k_exact)
    E = style_basis.eigenvectors[:, :k_exact]
    low_exact = np.asarray(E @ (res.head[:k_exact, None] * C), dtype=np.float64)
    resid = Vs - np.asarray(E @ C, dtype=np.float64)
    filt = np.zeros_like(Vs)
    filt[ref] = filters.lowpass_filter(form, resid[ref], lam, lmax, degree)
    return low_exact + gain * filt


def mix(
    content: Mesh,
    style: Mesh,
    weights: MixWeights | dict | None = None,
    *,
    basis: BasisMode = "own",
    solver: Route = "exact",
    cache: BasisCache | None = None,
    progress: Progress | None = None,
    laplacian: str = "cotangent",
    mass: str = "voronoi",
    degree: int = filters.DEFAULT_DEGREE,
) -> np.ndarray:
    """Mix the low band of ``content`` with the high band of ``style`` (Eq. 12).

    Parameters
    ----------
    content, style
        Meshes with identical connectivity.
    weights
        :class:`MixWeights` (or a dict of its fields); default: the paper's bands.
    basis
        ``own`` (the paper), ``shared`` (style projected onto the content basis) or
        ``combinatorial`` (the family-wide graph basis; ``laplacian`` is ignored).
    solver
        ``exact`` (eigenvectors for every mode a band touches) or ``fast`` (the upper
        end of the style band by a Chebyshev filter, see the module docstring).
    cache
        A :class:`~lineup.spectral.cache.BasisCache`; bases are computed once.
    progress
        ``progress(fraction, stage)``.

    Returns
    -------
    numpy.ndarray
        ``(n, 3)`` mixed vertex positions in the content's vertex order.
    """
    if content.topology_id != style.topology_id:
        raise TopologyMismatchError(
            f"content {content.name!r} has topology {content.topology_id} but style "
            f"{style.name!r} has {style.topology_id}: spectral mixing needs identical "
            "connectivity",
            content_topology=content.topology_id,
            style_topology=style.topology_id,
        )
    if basis not in ("own", "shared", "combinatorial"):
        raise BandError(f"basis must be own, shared or combinatorial, got {basis!r}")
    if solver not in ("exact", "fast"):
        raise BandError(f"solver must be exact or fast, got {solver!r}")
    w = MixWeights.parse(weights)
    lap = "combinatorial" if basis == "combinatorial" else laplacian
    n_modes = spectrum_size(content)
    wc, ws = w.content(n_modes), w.style(n_modes)
    split = fast_split(w, n_modes) if solver == "fast" else None

    def stage(f: float, s: str) -> None:
        if progress:
            progress(f, s)

    stage(0.0, "content basis")
    k_style = split[0] if split else ws.k
    kc = wc.k if basis == "own" else max(wc.k, k_style)
    cb = get_basis(content, kc, laplacian=lap, mass=mass, cache=cache)
    if basis == "own":
        stage(0.4, "style basis")
        sb = get_basis(style, k_style, laplacian=lap, mass=mass, cache=cache)
    else:
        sb = cb
    stage(0.8, "mixing")
    Vc, Vs = content.vertices, style.vertices
    if split is None:
        out = mix_from_bases(cb, Vc, sb, Vs, w)
    else:
        k_exact, cut, gain = split
        form_mesh = style if basis == "own" else content
        out = band_part(cb, Vc, wc) + style_band_fast(
            style, sb, form_mesh, k_exact, cut, gain, ws, lap, mass, degree, cache
        )
        out = keep_unreferenced(out, cb, np.asarray(Vc))
    stage(1.0, "done")
    return out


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
) -> np.ndarray:
    """:func:`mix` named by :data:`Method` (the CLI's and the API's vocabulary).

    ``mean`` is the paper's baseline (Sec. 3.3) and uses no spectrum at all; the other
    methods are :func:`mix` with ``basis`` = :data:`BASIS_OF_METHOD` ``[method]`` and
    the remaining keyword arguments passed on.
    """
    if method not in BASIS_OF_METHOD:
        raise BandError(f"unknown method {method!r}; one of {', '.join(METHODS)}")
    mode = BASIS_OF_METHOD[method]
    if mode is None:
        return mean_mesh(content, style)
    return mix(content, style, weights, basis=mode, **kwargs)
