"""Eigenbases of mesh Laplacians: ``L e = lambda M e``, M-orthonormal, ascending.

Solvers (chosen by ``k`` and ``n`` from measurements on the project's 2-core machine,
n = 6146, float64; see docs/spectral.md):

``eigsh``  sparse shift-invert Lanczos (ARPACK) around ``sigma`` slightly below 0, so
           ``L - sigma M`` is positive definite although ``L`` is singular. Cost grows
           roughly like ``n k^2``: k = 100 / 300 / 1000 took 0.49 / 2.3 / 29.7 s.
``dense``  one full LAPACK divide-and-conquer solve (``syevd``, scipy driver ``evd``) of
           the *standard* form ``S = M^-1/2 L M^-1/2`` (15.5 s for n = 6146), then
           ``E = M^-1/2 U`` and a slice. The generalized ``gvd`` driver is ~20 % slower
           (18.3 s) and the subset drivers (``evr``/``evx``/``gvx`` for k = 3000) are
           *slower than the full solve* (52-57 s), so they are never used.
``auto``   dense when ``k > DENSE_FRACTION * n`` and the dense matrices fit
           (``n <= DENSE_MAX_N``), otherwise eigsh. From the anchors above eigsh costs
           ~4.8e-9 n k^2 s and dense ~6.7e-11 n^3 s; they cross at k ~ 0.12 n.

Float32 *solves* are not accurate enough (low eigenvalues off by up to 3 %), so all
solves are float64; float32 is only used to *store* bases (:mod:`.cache`).

Conventions that make cached bases reproducible:

* eigenvalues ascending; eigenvectors ``E`` with ``E^T M E = I``;
* the null space (one zero eigenvalue per connected component) is replaced by the
  exact M-normalised component indicators ``1_c / sqrt(M(c))``, ordered by the
  lowest vertex index of each component, with eigenvalue exactly 0 -- so
  ``lambda_1 = 0`` with a constant eigenvector, deterministically;
* every other eigenvector is signed so that its largest-magnitude entry is positive;
  entries within a relative 1e-6 of the largest count as ties and the lowest vertex
  index among them decides (left-right symmetric cars have exact +/- pairs);
* vertices no face references have mass 0 and are left out of the solve; their rows
  of ``E`` are 0 and the mixing code passes their positions through.

Within a repeated eigenvalue (symmetric shapes) the basis is whatever the solver
returns; the cache is what makes that reproducible.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Literal

import numpy as np
from threadpoolctl import threadpool_limits

from ..deprecation import renamed
from ..errors import BandError
from ..progress import Progress
from .laplacian import Operator, effective_mass_kind, operator

if TYPE_CHECKING:  # annotations only; scipy is imported where it is used
    import scipy.sparse as sp

#: how a basis is computed (docs/glossary.md: the eigensolver, not the route)
Eigensolver = Literal["auto", "eigsh", "dense"]
Solver = Eigensolver  # the old name of the type, kept for one release

#: Code version that goes into every cache key; bump when results would change.
CODE_VERSION = "1"
#: ``auto`` uses the dense solver above this fraction of the spectrum.
DENSE_FRACTION = 0.1
#: Largest n for the dense solver (three n x n float64 matrices at the peak: 3 x 3.2 GB
#: at 20000).
DENSE_MAX_N = 20_000
#: Relative Ritz-residual tolerance of the shift-invert eigsh.
EIGSH_TOL = 1e-8
#: Largest estimated memory of one shift-invert eigsh (checked before it starts).
EIGSH_MAX_BYTES = 6 * 2**30
#: Relative tolerance for ties in the sign convention.
SIGN_TIE_RTOL = 1e-6


@dataclass(frozen=True, eq=False)
class Basis:
    """A truncated M-orthonormal eigenbasis of one mesh.

    Attributes
    ----------
    eigenvalues
        ``(k,)`` float64, ascending, ``eigenvalues[0] == 0``.
    eigenvectors
        ``(n, k)`` float64 (fresh) or float32 (from the cache); ``E^T diag(mass) E = I``.
    mass
        ``(n,)`` float64 lumped mass (0 on unreferenced vertices).
    laplacian, mass_kind
        Operator the basis belongs to.
    key
        Cache key (see :func:`basis_key`).
    n
        Number of mesh vertices.
    n_modes
        Size of the full spectrum (number of referenced vertices): the top index a band
        may reach.
    topology_id, solver, seconds
        Provenance: connectivity id, the eigensolver used (``solver``: the field's
        stored name, also read as :attr:`eigensolver`), solve time.
    """

    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    mass: np.ndarray
    laplacian: str
    mass_kind: str
    key: str
    n: int
    n_modes: int = 0
    topology_id: str = ""
    solver: str = ""
    seconds: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def eigensolver(self) -> str:
        """The eigensolver that computed the basis (``eigsh``, ``dense``; ``""`` unknown)."""
        return self.solver

    @property
    def k(self) -> int:
        return int(self.eigenvalues.shape[0])

    @property
    def referenced(self) -> np.ndarray:
        return self.mass > 0

    def truncated(self, k: int) -> Basis:
        """The first ``k`` modes (a view, no copy)."""
        if k > self.k:
            raise BandError(f"basis has {self.k} modes, {k} requested", code="invalid-band")
        return replace(
            self, eigenvalues=self.eigenvalues[:k], eigenvectors=self.eigenvectors[:, :k],
            extra=dict(self.extra),
        )


def basis_key(mesh: object, k: int, laplacian: str, mass: str) -> str:
    """``(geometry hash, laplacian, mass, k, code version)`` as a file-name-safe string.

    The combinatorial basis depends on connectivity only, so its key uses the
    topology id: one cached basis serves the whole family.
    """
    mk = effective_mass_kind(laplacian, mass)
    ident = mesh.topology_id if laplacian == "combinatorial" else mesh.geometry_hash  # type: ignore[attr-defined]
    return f"{ident}-{laplacian}-{mk}-k{int(k)}-v{CODE_VERSION}"


def choose_solver(k: int, n: int) -> str:
    """``dense`` if ``k > DENSE_FRACTION * n`` and ``n <= DENSE_MAX_N``, else ``eigsh``."""
    if n <= DENSE_MAX_N and (k > DENSE_FRACTION * n or n <= 400):
        return "dense"
    return "eigsh"


#: The measured cost model of the module docstring (2-core machine, quiet, float64):
#: eigsh ~ EIGSH_S_PER_NK2 * n * k^2 s, dense ~ DENSE_S_PER_N3 * n^3 s. Under load from
#: other work the same solves took 2-7x longer; estimates say "about".
EIGSH_S_PER_NK2 = 4.8e-9
DENSE_S_PER_N3 = 6.7e-11
#: ARPACK applied (L - sigma M)^-1 1.25-1.8 x ncv times on the cars (n = 6082,
#: k = 10..200, measured by counting): the expected length of a solve, in steps
EIGSH_STEPS_PER_NCV = 1.6
#: seconds between two time-based progress reports during a dense (LAPACK) solve
TICK_SECONDS = 0.5


def eigsh_ncv(n: int, k: int) -> int:
    """Lanczos basis size used by :func:`_solve_eigsh`."""
    return min(n, max(2 * k + 1, k + 32))


def predict_seconds(
    n: int, k: int | None, eigensolver: str = "auto", *, solver: str | None = None
) -> float:
    """Expected seconds of one eigensolve of ``k`` modes (all when None) of ``n`` vertices.

    From the measured cost model above; used for progress during solves that report
    nothing themselves (LAPACK) and for the service's ``estimated_seconds``. ``solver``
    is the deprecated spelling of ``eigensolver``.
    """
    eigensolver = renamed("predict_seconds", "solver", solver, "eigensolver", eigensolver,
                          "auto")
    k = n if k is None else min(int(k), n)
    used = choose_solver(k, n) if eigensolver == "auto" else eigensolver
    if used == "eigsh" and k < n - 1:
        return EIGSH_S_PER_NK2 * n * k * k + 2e-6 * n  # + the sparse LU, measured ~10 ms
    return DENSE_S_PER_N3 * float(n) ** 3


def scaled_progress(progress: Progress | None, lo: float, hi: float,
                    prefix: str = "") -> Progress | None:
    """``progress`` for a sub-step that covers ``[lo, hi]`` of its caller's range."""
    if progress is None:
        return None

    def sub(fraction: float, stage: str) -> None:
        progress(lo + (hi - lo) * min(1.0, max(0.0, fraction)), prefix + stage)

    return sub


def time_fraction(elapsed: float, expected: float) -> float:
    """Progress of a step that is ``elapsed`` s into an ``expected``-second solve.

    Linear up to 0.9 at the expected time; past it (a loaded machine: the same solves
    took 2-13x the quiet-machine model here) it keeps creeping toward, never to, 1
    (0.9 + 0.1 (1 - e^-(t-T)/T)), so the bar still moves and never claims "done".
    """
    T = max(expected, 1e-3)
    if elapsed <= T:
        return 0.9 * elapsed / T
    return 0.9 + 0.1 * (1.0 - math.exp(-(elapsed - T) / T)) * 0.98


@contextmanager
def _ticking(progress: Progress | None, stage: str, seconds: float, lo: float,
             hi: float) -> Iterator[None]:
    """Report time-based progress every TICK_SECONDS while the body runs.

    For solves that cannot report (one LAPACK call): the fraction is elapsed time over
    the predicted ``seconds``, held below ``hi``. An exception a report raises (a
    cancel) is re-raised here once the body is done; the solve itself cannot be
    interrupted.
    """
    if progress is None:
        yield
        return
    stop = threading.Event()
    raised: list[BaseException] = []
    t0 = time.perf_counter()

    def tick() -> None:
        while not stop.wait(TICK_SECONDS):
            f = time_fraction(time.perf_counter() - t0, seconds)
            try:
                progress(lo + (hi - lo) * f, stage)
            except BaseException as exc:  # noqa: BLE001 - handed to the solving thread
                raised.append(exc)
                return

    th = threading.Thread(target=tick, name="eigensolve-progress", daemon=True)
    th.start()
    try:
        yield
    finally:
        stop.set()
        th.join()
    if raised:
        raise raised[0]


def _shift(L: sp.csr_matrix, mass: np.ndarray) -> float:
    """Shift-invert target below 0, scaled with the mesh.

    For a round surface of area A, lambda_2 ~ 8 pi / A; sigma = -1 % of that keeps
    ``L - sigma M`` positive definite and well conditioned, and scales correctly when
    the mesh is scaled (mm vs m).
    """
    area = float(mass.sum())
    return -0.01 * 8.0 * np.pi / area


def eigsh_bytes(n: int, k: int, nnz: int) -> int:
    """Estimated peak bytes of :func:`_solve_eigsh`: ARPACK's Lanczos basis and work
    arrays (``2 n ncv`` doubles), the returned vectors (``n k``), and the sparse LU of
    ``L - sigma M``, whose fill on surface meshes grows like ``nnz log2 n`` (measured on
    the car: 0.27 M entries for nnz = 43 k, ~6.3 nnz; 12 + 4 bytes per entry)."""
    ncv = min(n, max(2 * k + 1, k + 32))
    fill = nnz * max(1.0, np.log2(max(n, 2))) / 2.0
    return int(8 * (2 * n * ncv + n * k) + 16 * fill)


def _solve_eigsh(
    L: sp.csr_matrix, mass: np.ndarray, k: int, step: Callable[[int, int], None] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Shift-invert Lanczos; ``step(steps done, steps expected)`` after each step.

    The inverse ``(L - sigma M)^-1`` is the one scipy builds itself (``splu`` of the
    CSC matrix, as ``arpack.get_OPinv_matvec`` does), passed as ``OPinv`` only to count
    its applications: the eigenpairs are bit-identical to a plain ``eigsh`` call.
    """
    import scipy.sparse as sp  # lazy: a cached basis's line-up never needs scipy
    import scipy.sparse.linalg as spla  # lazy: as scipy.sparse

    n = L.shape[0]
    sigma = _shift(L, mass)
    M = sp.diags(mass).tocsc()
    A = L.tocsc()
    # a deterministic start vector: ARPACK's default is random
    v0 = np.cos(np.arange(n) * 0.7) + 1.5
    ncv = eigsh_ncv(n, k)
    lu = spla.splu((A - sigma * M).tocsc())
    expected = max(1, round(EIGSH_STEPS_PER_NCV * ncv))
    steps = 0

    def apply_inverse(x: np.ndarray) -> np.ndarray:
        nonlocal steps
        steps += 1
        if step is not None:
            step(steps, expected)
        return lu.solve(np.asarray(x, dtype=np.float64))

    OPinv = spla.LinearOperator(A.shape, matvec=apply_inverse, dtype=np.float64)
    # one BLAS thread: ARPACK's work is BLAS-2 on an n x ncv block, which threads do not
    # speed up but do slow down badly on a loaded machine (car, k = 100: 0.66 s with one
    # thread, 5.3 s with two while other processes kept both cores busy)
    # tol: Ritz residuals below 1e-8 relative give eigenvalues to ~1e-16 (Rayleigh
    # quotients are quadratic in the vector error); on the car (k = 100) it saves one
    # restart, 20 % of the time, with eigenvalues equal to the default's to the last bit
    with threadpool_limits(limits=1, user_api="blas"):
        vals, vecs = spla.eigsh(A, k=k, M=M, sigma=sigma, which="LM", v0=v0, ncv=ncv,
                                tol=EIGSH_TOL, OPinv=OPinv)
    order = np.argsort(vals)
    return vals[order], vecs[:, order]


def _solve_dense(L: sp.csr_matrix, mass: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    isq = 1.0 / np.sqrt(mass)
    S = L.toarray()
    S *= isq[:, None]
    S *= isq[None, :]
    # numpy's eigh is the same LAPACK syevd as scipy's driver="evd" (bit-identical
    # results here), but its gufunc releases the GIL during the solve, so the progress
    # ticker (and the worker's heartbeat threads) keep running; scipy's f2py wrapper
    # holds the GIL for the whole call (a 2000 x 2000 solve: 1 tick of 166). The price
    # is one internal copy of S (3 n x n matrices at the peak instead of 2).
    vals, U = np.linalg.eigh(S, UPLO="L")
    del S
    U = U[:, :k]
    U *= isq[:, None]
    return vals[:k], U


def _fix_null_space(
    labels: np.ndarray, mass: np.ndarray, vals: np.ndarray, vecs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Replace the first ``c`` modes by M-normalised component indicators (exact zeros).

    ``L`` is a sum of PSD triangle elements whose null spaces are the constants, so its
    null space is exactly the span of the per-component indicators.
    """
    _, labels = np.unique(labels, return_inverse=True)
    n_comp = int(labels.max()) + 1
    c = min(n_comp, vecs.shape[1])
    # components in order of their lowest vertex index
    first = np.full(n_comp, labels.shape[0])
    np.minimum.at(first, labels, np.arange(labels.shape[0]))
    order = np.argsort(first)
    for j in range(c):
        ind = (labels == order[j]).astype(np.float64)
        vecs[:, j] = ind / np.sqrt(float(mass @ ind))
        vals[j] = 0.0
    if c < vecs.shape[1]:
        # remove the solver's round-off components along the null space
        N = vecs[:, :c]
        rest = vecs[:, c:]
        rest -= N @ (N.T @ (mass[:, None] * rest))
    return vals, vecs


def _fix_signs(vecs: np.ndarray, start: int) -> np.ndarray:
    """Largest-|entry| positive, ties (rtol 1e-6) broken by the lowest vertex index."""
    if start >= vecs.shape[1]:
        return vecs
    X = vecs[:, start:]
    a = np.abs(X)
    big = a >= (1.0 - SIGN_TIE_RTOL) * a.max(axis=0, keepdims=True)
    idx = np.argmax(big, axis=0)  # first True = lowest vertex index among ties
    s = np.sign(X[idx, np.arange(X.shape[1])])
    s[s == 0] = 1.0
    X *= s[None, :]
    return vecs


def _eigsh_within_limits(
    Lr: sp.csr_matrix, mr: np.ndarray, k: int, stage: str, progress: Progress | None
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_solve_eigsh` unless its memory (:func:`eigsh_bytes`) is over
    :data:`EIGSH_MAX_BYTES` (``basis-too-large``); progress by Lanczos steps."""
    m = Lr.shape[0]
    need = eigsh_bytes(m, k, Lr.nnz)
    if need > EIGSH_MAX_BYTES:
        raise BandError(
            f"{k} modes of a {m}-vertex mesh by shift-invert Lanczos would need about "
            f"{need / 2**30:.1f} GB (limit {EIGSH_MAX_BYTES / 2**30:.0f} GB); large "
            "families that are midpoint subdivisions are mixed on their coarse level "
            "(route 'auto'), or ask for fewer modes",
            code="basis-too-large",
            estimated_bytes=need,
        )

    def step(done: int, expected: int) -> None:
        if progress:  # Lanczos steps done of those a solve like this takes
            progress(0.05 + 0.9 * min(0.99, done / expected), stage)

    return _solve_eigsh(Lr, mr, k, step)


def _dense_within_limits(
    Lr: sp.csr_matrix,
    mr: np.ndarray,
    k: int,
    stage: str,
    expect: float,
    progress: Progress | None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_solve_dense` unless the mesh is over :data:`DENSE_MAX_N` vertices
    (``basis-too-large``); progress ticks by the predicted time ``expect``."""
    m = Lr.shape[0]
    if m > DENSE_MAX_N:
        raise BandError(
            f"{k} modes of a {m}-vertex mesh would need a dense solve larger than "
            f"{DENSE_MAX_N} vertices; ask for fewer modes or use the fast route",
            code="basis-too-large",
        )
    with _ticking(progress, stage, expect, 0.05, 0.95):
        return _solve_dense(Lr, mr, k)


def solve_operator(
    op: Operator,
    k: int | None,
    *,
    eigensolver: Eigensolver = "auto",
    progress: Progress | None = None,
    solver: Eigensolver | None = None,
) -> tuple[np.ndarray, np.ndarray, str]:
    """Solve ``L e = lambda M e`` on the referenced vertices; return full-size vectors.

    Returns ``(eigenvalues (k,), eigenvectors (n, k), eigensolver used)``; ``solver``
    is the deprecated spelling of ``eigensolver``.
    """
    eigensolver = renamed("solve_operator", "solver", solver, "eigensolver", eigensolver,
                          "auto")
    ref = op.referenced
    idx = np.flatnonzero(ref)
    m = len(idx)
    if k is None:
        k = m
    if k < 1 or k > m:
        raise BandError(
            f"cannot compute {k} modes: the mesh has {m} referenced vertices, so the "
            f"spectrum has modes 0..{m - 1}",
            code="invalid-band",
        )
    Lr = op.L[idx][:, idx].tocsr() if m < op.n else op.L
    mr = op.mass[idx]
    used = choose_solver(k, m) if eigensolver == "auto" else eigensolver
    if used == "eigsh" and k >= m - 1:
        used = "dense"  # ARPACK needs k < n - 1
    expect = predict_seconds(m, k, used)
    stage = f"eigensolve ({used}, k={k}, n={m}, about {expect:.0f} s)" if expect >= 2 else (
        f"eigensolve ({used}, k={k}, n={m})")
    if progress:
        progress(0.05, stage)
    if used == "eigsh":
        vals, vecs = _eigsh_within_limits(Lr, mr, k, stage, progress)
    elif used == "dense":
        vals, vecs = _dense_within_limits(Lr, mr, k, stage, expect, progress)
    else:
        raise ValueError(f"unknown eigensolver {eigensolver!r}; use auto, eigsh or dense")
    vals = np.array(vals, dtype=np.float64)
    vecs = np.array(vecs, dtype=np.float64)
    vals, vecs = _fix_null_space(op.component_labels()[idx], mr, vals, vecs)
    n_zero = int(np.sum(vals == 0.0))
    vecs = _fix_signs(vecs, n_zero)
    if m < op.n:
        full = np.zeros((op.n, k))
        full[idx] = vecs
        vecs = full
    if progress:
        progress(1.0, "eigensolve done")
    return vals, vecs, used


def compute_basis(
    mesh: object,
    k: int | None,
    *,
    laplacian: str = "cotangent",
    mass: str = "voronoi",
    eigensolver: Eigensolver = "auto",
    progress: Progress | None = None,
    solver: Eigensolver | None = None,
) -> Basis:
    """Eigenbasis of the first ``k`` modes of ``mesh`` (all of them for ``k=None``).

    Parameters
    ----------
    mesh
        A :class:`lineup.meshio.Mesh`.
    k
        Number of modes (``1 <= k <=`` number of referenced vertices).
    laplacian, mass
        See :func:`lineup.spectral.laplacian.operator`.
    eigensolver
        ``auto`` (by k and n, see the module docstring), ``eigsh`` or ``dense``.
    progress
        ``progress(fraction, stage)``.
    solver
        The deprecated spelling of ``eigensolver`` (it warns).

    Raises
    ------
    BandError
        ``k`` outside ``[1, n_modes]``.
    """
    eigensolver = renamed("compute_basis", "solver", solver, "eigensolver", eigensolver,
                          "auto")
    if progress:
        progress(0.0, f"assembling {laplacian} Laplacian")
    op = operator(mesh, laplacian, mass)  # type: ignore[arg-type]
    t0 = time.perf_counter()
    vals, vecs, used = solve_operator(op, k, eigensolver=eigensolver, progress=progress)
    dt = time.perf_counter() - t0
    kk = vals.shape[0]
    return Basis(
        eigenvalues=vals,
        eigenvectors=vecs,
        mass=op.mass,
        laplacian=op.laplacian,
        mass_kind=op.mass_kind,
        key=basis_key(mesh, kk, laplacian, mass),
        n=op.n,
        n_modes=int(op.referenced.sum()),
        topology_id=mesh.topology_id,  # type: ignore[attr-defined]
        solver=used,
        seconds=dt,
    )
