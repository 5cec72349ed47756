"""Cubic stylization (Liu & Jacobson, "Cubic Stylization", SIGGRAPH Asia 2019).

A deterministic, geometric cube style on the user's own mesh (same vertices, order
and faces), the reference the neural stylization is measured against. The energy::

    E(V', {R_i}) = sum_i sum_{(j,k) in N(i)} w_jk / 2 |R_i d_jk - d'_jk|^2      (ARAP)
                 + lambda sum_i a_i |R_i n_i|_1                                 (cubeness)

``d_jk = v_k - v_j`` at rest, ``d'_jk`` deformed; ``N(i)`` the *spokes and rims* of
vertex ``i`` (every edge of every face around ``i``) with the per-face cotangent weight
``w_jk = cot(theta_jk) / 2`` of the angle opposite the edge (Chao et al. 2010); ``n_i``
the unit area-weighted vertex normal and ``a_i`` the barycentric area at rest. The L1
norm of the rotated normal is smallest when ``R_i n_i`` is an axis direction, so
surfaces turn into axis-aligned facets while ARAP keeps them locally rigid.

Local-global alternation (Sorkine & Alexa 2007):

* **local**, per vertex: ``min_R sum w/2 |R d - d'|^2 + lambda a |R n|_1`` over
  rotations, by ADMM on ``z = R n`` (Boyd et al. 2011, Sec. 3, with the residual
  balancing of Sec. 3.4.1 -- ``mu = 10``, ``tau = 2`` -- and the paper's
  ``rho_0 = 1e-4``, ``eps_abs = 1e-5``, ``eps_rel = 1e-3``)::

      R   <- argmax_R tr(R S),  S = sum w d d'^T + rho n (z - u)^T   (Procrustes, SVD)
      z   <- shrink(R n + u, lambda a / rho)                          (soft threshold)
      u   <- u + R n - z

  vectorised over all vertices at once (batched 3x3 SVDs); ``z``, ``u``, ``rho``
  carry over between outer iterations (warm start, as the authors' code does);
* **global**: ``3 L V' = b`` with ``L`` the cotangent stiffness (each spokes-and-rims
  edge is counted once per corner of its face, hence the 3) and
  ``b_k = -b_j = sum_f w (R_a + R_b + R_c) d_jk``; ``L`` is factorised once, one vertex
  per connected component is held (ARAP is translation invariant) and each component
  is moved back to its rest centroid afterwards, so the result stays in the user's frame.

``lambda`` is scale-free (both terms scale as length squared); the mesh is scaled to
unit surface area for the solve only so that the ADMM tolerances mean the same on
every mesh, then scaled back. ``lambda = 0`` gives ARAP with the rest pose as the
start, whose energy is 0: the input comes back exactly.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from pydantic import BaseModel, ConfigDict, Field, model_validator
from scipy.sparse.csgraph import connected_components

from .deprecation import renamed
from .mesh import Mesh
from .meshio.repair import repair_with_map
from .progress import DetailedProgress
from .spectral.laplacian import cotangent_stiffness, cotangents, mass_matrix


class CubicParams(BaseModel):
    """Settings of :func:`cubic_stylize`; defaults are the authors' (their code's)."""

    model_config = ConfigDict(extra="forbid")

    cubeness: float = Field(0.2, ge=0, le=10, description="lambda: weight of the L1 "
                            "term (0 = ARAP only = the input back; the paper uses 0.2)")
    iterations: int = Field(100, ge=1, le=1000, description="local-global iterations (max)")
    convergence_tolerance: float = Field(
        1e-4, ge=0, description="stop when no vertex moved more than this fraction of "
        "the bounding-box diagonal in one iteration")
    # a field, not only an alias: old job params and dicts still validate, and the
    # field lists (``model_fields``) that callers filter stored params by still name it
    tolerance: float | None = Field(
        None, ge=0, exclude=True, deprecated="use convergence_tolerance",
        description="Deprecated (one release): the old name of convergence_tolerance.")
    admm_iterations: int = Field(100, ge=1, le=1000, description="ADMM steps per local step")
    rho: float = Field(1e-4, gt=0, description="initial ADMM penalty")
    abs_tol: float = Field(1e-5, gt=0, description="ADMM absolute tolerance")
    rel_tol: float = Field(1e-3, gt=0, description="ADMM relative tolerance")

    @model_validator(mode="after")
    def _old_tolerance_key(self) -> CubicParams:
        old = self.__dict__["tolerance"]  # not the attribute: reading it warns
        if old is not None and "tolerance" in self.model_fields_set:
            self.convergence_tolerance = renamed(
                "CubicParams", "tolerance", old, "convergence_tolerance",
                self.convergence_tolerance, 1e-4)
        # both names read the same value for one release
        self.__dict__["tolerance"] = self.convergence_tolerance
        return self


@dataclass
class CubicResult:
    """Output of :func:`cubic_stylize`.

    Attributes
    ----------
    mesh
        The stylized mesh: the user's vertices (count, order) and faces, user frame.
    energies
        Per iteration ``{"iteration", "arap", "l1", "total", "moved", "admm_steps"}``
        (``arap`` and ``l1`` at the unit-area scale, ``l1`` unweighted).
    metrics
        :func:`lineup.neural.metrics.quality_metrics` against the input, plus timings.
    """

    mesh: Mesh
    energies: list[dict[str, float]]
    metrics: dict[str, Any] = field(default_factory=dict)


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals (the sum of the incident face cross products)."""
    cr = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n = np.zeros_like(V)
    for c in range(3):
        np.add.at(n, F[:, c], cr)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)


@dataclass(frozen=True)
class _Setup:
    """Everything of the rest pose the iterations reuse."""

    F: np.ndarray
    edges: np.ndarray        # (m, 3, 2): edge e of face f goes F[f, edges[.., 0]] -> [.., 1]
    weights: np.ndarray      # (m, 3) cot(opposite) / 2
    rest_d: np.ndarray       # (m, 3, 3) rest edge vectors
    incidence: sp.csr_matrix  # (n, m) vertex-face
    scatter: sp.csr_matrix   # (n, 3m): +1 at each edge's head, -1 at its tail
    normals: np.ndarray      # (n, 3)
    areas: np.ndarray        # (n,)
    solve: Callable[[np.ndarray], np.ndarray]
    pull: sp.csr_matrix      # 3 L[free, held]: the held vertices' pull on the free ones
    free: np.ndarray         # vertices the global step solves for
    held: np.ndarray         # one per component (and unreferenced vertices)
    labels: np.ndarray       # component of each vertex


#: corner opposite each edge: edge (1, 2) is opposite corner 0, ...
_EDGE_CORNERS = np.array([[1, 2], [2, 0], [0, 1]])


def _setup(V: np.ndarray, F: np.ndarray) -> _Setup:
    n, m = V.shape[0], F.shape[0]
    cot = cotangents(V, F)
    ej = F[:, _EDGE_CORNERS[:, 0]]
    ek = F[:, _EDGE_CORNERS[:, 1]]
    rest_d = V[ek] - V[ej]
    inc = sp.csr_matrix((np.ones(3 * m), (F.ravel(), np.repeat(np.arange(m), 3))), shape=(n, m))
    inc.data[:] = 1.0  # a degenerate face listing a vertex twice still counts once
    e_idx = np.arange(3 * m)
    scatter = sp.csr_matrix((np.r_[np.ones(3 * m), -np.ones(3 * m)],
                             (np.r_[ek.ravel(), ej.ravel()], np.r_[e_idx, e_idx])),
                            shape=(n, 3 * m))
    L = cotangent_stiffness(V, F)
    adj = sp.coo_matrix((np.ones(F.size), (F.ravel(), F[:, [1, 2, 0]].ravel())), shape=(n, n))
    _, labels = connected_components(adj, directed=False)
    referenced = np.zeros(n, dtype=bool)
    referenced[F.ravel()] = True
    held_mask = ~referenced
    # hold the first referenced vertex of every component
    ref_idx = np.flatnonzero(referenced)
    _, first = np.unique(labels[ref_idx], return_index=True)
    held_mask[ref_idx[first]] = True
    held = np.flatnonzero(held_mask)
    free = np.flatnonzero(~held_mask)
    A = sp.csc_matrix(3.0 * L[free][:, free])
    solve = spla.factorized(A) if free.size else (lambda b: b)
    return _Setup(F=F, edges=np.stack([ej, ek], -1), weights=0.5 * cot, rest_d=rest_d,
                  incidence=inc, scatter=scatter, normals=vertex_normals(V, F),
                  areas=mass_matrix(V, F, "barycentric"), solve=solve,
                  pull=sp.csr_matrix(3.0 * L[free][:, held]), free=free, held=held,
                  labels=labels)


def _best_rotations(S: np.ndarray) -> np.ndarray:
    """``argmax_{R in SO(3)} tr(R S)`` for each ``(3, 3)`` ``S``: ``R = V U^T``, det fixed."""
    U, _, Vt = np.linalg.svd(S)
    R = np.einsum("nji,nkj->nik", Vt, U)  # V @ U^T
    neg = np.linalg.det(R) < 0
    if neg.any():
        U = U.copy()
        U[neg, :, 2] *= -1
        R[neg] = np.einsum("nji,nkj->nik", Vt[neg], U[neg])
    return R


def _shrink(x: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Soft thresholding, the proximal map of ``k |x|_1`` (row-wise ``k``)."""
    return np.sign(x) * np.maximum(np.abs(x) - k[:, None], 0.0)


def _face_covariances(s: _Setup, U: np.ndarray) -> np.ndarray:
    """``sum_e w d d'^T`` per face ``(m, 3, 3)``, ``d'`` the deformed edge vectors."""
    d_new = U[s.edges[..., 1]] - U[s.edges[..., 0]]
    # (w d)^T d' as a batched matmul (3-operand einsum is several times slower)
    return np.matmul((s.weights[..., None] * s.rest_d).transpose(0, 2, 1), d_new)


def _energies(s: _Setup, U: np.ndarray, R: np.ndarray) -> tuple[float, float]:
    """ARAP (spokes and rims) and the unweighted area-weighted L1 term."""
    d_new = U[s.edges[..., 1]] - U[s.edges[..., 0]]
    arap = 0.0
    for c in range(3):  # each corner's rotation acts on all three edges of the face
        Rd = np.einsum("fij,fej->fei", R[s.F[:, c]], s.rest_d)
        arap += float((0.5 * s.weights * ((Rd - d_new) ** 2).sum(-1)).sum())
    l1 = float((s.areas * np.abs(np.einsum("nij,nj->ni", R, s.normals)).sum(1)).sum())
    return arap, l1


def _energies_fast(s: _Setup, U: np.ndarray, R: np.ndarray, r: np.ndarray
                   ) -> tuple[float, float]:
    """:func:`_energies` from the global step's ``r = w (R_a + R_b + R_c) d``.

    ``|R d|^2 = |d|^2``, so summing ``w/2 |R_c d - d'|^2`` over a face's three corners
    gives ``3/2 w (|d|^2 + |d'|^2) - d' . r``: no per-corner rotation products.
    """
    d_new = U[s.edges[..., 1]] - U[s.edges[..., 0]]
    sq = (s.rest_d**2).sum(-1) + (d_new**2).sum(-1)
    arap = float(1.5 * (s.weights * sq).sum() - (d_new * r).sum())
    l1 = float((s.areas * np.abs(np.einsum("nij,nj->ni", R, s.normals)).sum(1)).sum())
    return arap, l1


class _Admm:
    """Per-vertex ADMM state, warm-started across outer iterations."""

    def __init__(self, s: _Setup, p: CubicParams) -> None:
        n = s.normals.shape[0]
        self.z = s.normals.copy()
        self.u = np.zeros((n, 3))
        self.rho = np.full(n, p.rho)
        self.p = p

    def local_step(self, s: _Setup, S_arap: np.ndarray, lam: float) -> tuple[np.ndarray, int]:
        p, nrm = self.p, s.normals
        k = lam * s.areas
        mu, tau = 10.0, 2.0
        R = _best_rotations(S_arap)
        if lam == 0:
            return R, 0
        active = np.ones(nrm.shape[0], dtype=bool)
        steps = 0
        for _ in range(p.admm_iterations):
            steps += 1
            a = np.flatnonzero(active)
            z, u, rho, n_a = self.z[a], self.u[a], self.rho[a], nrm[a]
            S = S_arap[a] + rho[:, None, None] * n_a[:, :, None] * (z - u)[:, None, :]
            Ra = _best_rotations(S)
            Rn = np.einsum("nij,nj->ni", Ra, n_a)
            z_old = z
            z = _shrink(Rn + u, k[a] / rho)
            u = u + Rn - z
            r = np.linalg.norm(z - Rn, axis=1)
            sd = np.linalg.norm(rho[:, None] * (z - z_old), axis=1)
            eps_pri = np.sqrt(6.0) * p.abs_tol + p.rel_tol * np.maximum(
                np.linalg.norm(Rn, axis=1), np.linalg.norm(z, axis=1))
            eps_dual = np.sqrt(3.0) * p.abs_tol + p.rel_tol * np.linalg.norm(rho[:, None] * u,
                                                                             axis=1)
            up, down = r > mu * sd, sd > mu * r
            rho = np.where(up, rho * tau, np.where(down, rho / tau, rho))
            u = np.where(up[:, None], u / tau, np.where(down[:, None], u * tau, u))
            self.z[a], self.u[a], self.rho[a] = z, u, rho
            R[a] = Ra
            done = (r < eps_pri) & (sd < eps_dual)
            active[a[done]] = False
            if not active.any():
                break
        return R, steps


def cubic_stylize(
    mesh: Mesh,
    params: CubicParams | None = None,
    progress: DetailedProgress | None = None,
) -> CubicResult:
    """Cubic stylization of ``mesh`` on its own vertices and faces (deterministic).

    Parameters
    ----------
    mesh
        Any triangle mesh; boundaries, several components and unreferenced vertices
        are allowed (the latter stay where they are).
    params
        :class:`CubicParams`.
    progress
        ``progress(fraction, stage, info)``: stages ``prepare``, ``optimize`` (once per
        iteration, ``info`` = that iteration's energies) and ``done``.

    Returns
    -------
    CubicResult
    """
    from .neural.metrics import quality_metrics  # numpy/scipy only; no torch

    p = params or CubicParams()
    report = progress or (lambda f, s, i: None)
    t0 = time.perf_counter()
    report(0.0, "prepare", {})
    # the input stage (lineup.meshio.repair) on a copy; carried back onto the user's own
    # vertices at the end (a soup's corners all move with their welded vertex)
    user = mesh
    mesh, repair, vmap = repair_with_map(user)
    V0 = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64)
    centre = V0.mean(axis=0)
    area = float(mass_matrix(V0, F, "barycentric").sum())
    scale = np.sqrt(area) if area > 0 else 1.0
    V = (V0 - centre) / scale
    s = _setup(V, F)
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    admm = _Admm(s, p)
    U = V.copy()
    energies: list[dict[str, float]] = []
    for it in range(p.iterations):
        S_arap = s.incidence @ _face_covariances(s, U).reshape(-1, 9)
        R, steps = admm.local_step(s, S_arap.reshape(-1, 3, 3), p.cubeness)
        # global step: b_k += w (R_a + R_b + R_c) d, b_j -= the same
        Rsum = R[F[:, 0]] + R[F[:, 1]] + R[F[:, 2]]
        r = s.weights[..., None] * np.matmul(s.rest_d, Rsum.transpose(0, 2, 1))
        b = s.scatter @ r.reshape(-1, 3)
        U_new = U.copy()
        if s.free.size:
            rhs = b[s.free] - s.pull @ U[s.held]
            U_new[s.free] = np.column_stack([s.solve(rhs[:, c]) for c in range(3)])
        moved = float(np.linalg.norm(U_new - U, axis=1).max() / max(diag, 1e-300))
        U = U_new
        arap, l1 = _energies_fast(s, U, R, r)
        row = {"iteration": it, "arap": arap, "l1": l1, "total": arap + p.cubeness * l1,
               "moved": moved, "admm_steps": steps}
        energies.append(row)
        report((it + 1) / p.iterations, "optimize", row)
        if moved < p.convergence_tolerance:
            break
    U = _recentre(U, V, s)
    out = mesh.with_vertices(U * scale + centre, f"{mesh.name}-cubic")
    metrics: dict[str, Any] = quality_metrics(out.vertices, V0, F)
    metrics.update({"method": "cubic", "style": "cube", "cubeness_weight": p.cubeness,
                    "iterations": len(energies), "output_vertices": out.n_vertices,
                    "output_faces": out.n_faces, "source_faces": user.n_faces,
                    "repair": repair.model_dump()})
    if mesh is not user:
        Vu = np.array(user.vertices)
        kept = vmap >= 0
        Vu[kept] = out.vertices[vmap[kept]]
        out = user.with_vertices(Vu, out.name)
        metrics.update(output_vertices=out.n_vertices, output_faces=out.n_faces)
    metrics["seconds"] = time.perf_counter() - t0
    report(1.0, "done", {"seconds": metrics["seconds"]})
    return CubicResult(mesh=out, energies=energies, metrics=metrics)


def _recentre(U: np.ndarray, V: np.ndarray, s: _Setup) -> np.ndarray:
    """Move each component so its area-weighted centroid is its rest centroid."""
    k = int(s.labels.max()) + 1
    wsum = np.bincount(s.labels, weights=s.areas, minlength=k)
    shift = np.column_stack([
        np.bincount(s.labels, weights=s.areas * (V[:, c] - U[:, c]), minlength=k)
        for c in range(3)])
    shift = np.divide(shift, wsum[:, None], out=np.zeros_like(shift), where=wsum[:, None] > 0)
    return U + shift[s.labels]
