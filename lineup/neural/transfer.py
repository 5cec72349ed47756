"""Carry a deformation of a working mesh to every vertex of the user's mesh.

The stylization optimises a resampled working mesh ``W`` (~2000 faces, fast) but the
user needs the result on *their* mesh ``V, F`` (same vertices, same order, same faces).
The working mesh was made from the user's surface (decimation / subdivision), so
every working vertex ``w_j`` lies on or near it; its closest point on the user's mesh
is ``p_j = sum_k b_jk v_{f_j k}`` (face ``f_j``, barycentric ``b_j``). With the working
displacements ``D_j = w'_j - w_j`` we solve for the user-mesh displacement ``X``
(``n x 3``) of least bending that meets them in the least-squares sense::

    min_X  tr(X^T L M^-1 L X) + alpha sum_j a_j |B_j X - D_j|^2 + eps tr(X^T M X)

``L`` is the cotangent stiffness and ``M`` the lumped Voronoi mass of the user's mesh,
so the first term is the discrete biharmonic (thin-plate) energy ``int |Delta X|^2`` of
the displacement field (Botsch & Sorkine 2008, "On linear variational surface
deformation methods", Sec. 3); ``B`` holds the barycentric rows, ``a_j`` the working
vertex areas (the constraint term approximates ``int |X - D|^2`` over the surface).
The normal equations are one sparse SPD system for all three coordinates::

    (L M^-1 L + alpha B^T A B + eps M) X = alpha B^T A D

factorised once (SuperLU). ``alpha = stiffness / h^4`` with ``h`` the working mesh's
mean edge length makes the balance scale-free: bending over one working edge costs
about ``|X|^2 / h^4`` per area, so ``stiffness >> 1`` interpolates the constraints and
``stiffness << 1`` smooths them away. ``eps`` (1e-8 of the constraint scale) only
makes the system definite on parts no constraint reaches (separate components).

Two fits, and which is the default (measured in docs/neural.md, "Result on the
user's mesh"). :func:`facet_transfer` interpolates ``D`` barycentrically at each user
vertex's closest point on the working content: the displacement is affine on every
working face, so the working result's flat facets stay flat on the user's mesh, which
is where a style such as the cube's lives (Spot, cube style: mean ``|n|_1`` 1.339,
against 1.371 for the thin-plate fit of the same working result; the working mesh
itself 1.323). Its price is a kink along the working edges: the user's triangles that
straddle one can turn over. The thin-plate fit is smooth (C1 away from the
constraints) and, where the working result has no flips and the displacement gradient
stays below one, keeps the user's triangles oriented, but it rounds the facets off.
So the default takes the facet fit and blends a thin-plate solve in around the faces
it would flip (:func:`blend_flip_free`); ``mode="thin-plate"`` in
:func:`lineup.neural.stylize.to_user_mesh` is the stiff thin-plate fit with the same
blend (the default before).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..spectral.laplacian import cotangent_stiffness, mass_matrix


def closest_points_on_triangles(
    P: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Closest point of each ``P[i]`` on triangle ``(A[i], B[i], C[i])``.

    Ericson, "Real-Time Collision Detection" (2005), Sec. 5.1.5, vectorised: the
    Voronoi regions of the three vertices, the three edges and the face are tested in
    order, each row takes the first region that contains it.

    Args:
        P, A, B, C: ``(k, 3)`` points and triangle corners.

    Returns:
        ``(Q, bary)``: closest points ``(k, 3)`` and their barycentric coordinates
        ``(k, 3)`` (non-negative, rows sum to 1) with ``Q = bary @ [A, B, C]``.
    """
    ab, ac, ap = B - A, C - A, P - A
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = P - B
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = P - C
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    k = P.shape[0]
    bary = np.full((k, 3), np.nan)
    todo = np.ones(k, dtype=bool)

    def take(mask: np.ndarray, u: np.ndarray, v: np.ndarray, w: np.ndarray) -> None:
        m = mask & todo
        bary[m] = np.stack([u, v, w], 1)[m]
        todo[m] = False

    one, zero = np.ones(k), np.zeros(k)
    with np.errstate(divide="ignore", invalid="ignore"):
        take((d1 <= 0) & (d2 <= 0), one, zero, zero)                       # vertex A
        take((d3 >= 0) & (d4 <= d3), zero, one, zero)                      # vertex B
        take((d6 >= 0) & (d5 <= d6), zero, zero, one)                      # vertex C
        t = d1 / (d1 - d3)
        take((vc <= 0) & (d1 >= 0) & (d3 <= 0), 1 - t, t, zero)            # edge AB
        t = d2 / (d2 - d6)
        take((vb <= 0) & (d2 >= 0) & (d6 <= 0), 1 - t, zero, t)            # edge AC
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        take((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), zero, 1 - t, t)  # edge BC
        den = va + vb + vc
        v, w = vb / den, vc / den
        take(np.ones(k, dtype=bool), 1 - v - w, v, w)                      # interior
    # degenerate triangles (zero area) can leave NaNs: fall back to the nearest corner
    bad = ~np.isfinite(bary).all(axis=1)
    if bad.any():
        d = np.stack([((P - X) ** 2).sum(1) for X in (A, B, C)], 1)[bad]
        bary[bad] = np.eye(3)[d.argmin(1)]
    Q = bary[:, :1] * A + bary[:, 1:2] * B + bary[:, 2:] * C
    return Q, bary


def _vertex_faces(F: np.ndarray, n: int) -> sp.csr_matrix:
    """``(n, m)`` vertex-face incidence (1 where vertex i is a corner of face f)."""
    m = F.shape[0]
    return sp.csr_matrix((np.ones(3 * m), (F.ravel(), np.repeat(np.arange(m), 3))),
                         shape=(n, m))


def project_to_mesh(
    P: np.ndarray, V: np.ndarray, F: np.ndarray, *, k: int = 8
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points of ``P`` on the mesh ``(V, F)``, searched near the nearest vertices.

    The candidate faces of a point are those incident to its ``k`` nearest mesh
    vertices (a kd-tree query); this is exact whenever the closest face has a corner
    among them, which holds for the points this module projects (vertices of a
    resampling of the same surface) unless the mesh has long slivers. A test compares
    with libigl's exact ``point_mesh_squared_distance``.

    Returns:
        ``(face, bary, distance)``: ``(p,)`` face indices, ``(p, 3)`` barycentric
        coordinates, ``(p,)`` distances.
    """
    P = np.asarray(P, dtype=np.float64)
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    k = min(k, V.shape[0])
    _, near = cKDTree(V).query(P, k=k)
    near = np.asarray(near).reshape(P.shape[0], k)
    vf = _vertex_faces(F, V.shape[0])
    # candidate (point, face) pairs: every face of every near vertex (duplicates harmless)
    counts = np.diff(vf.indptr)[near.ravel()]
    point_of = np.repeat(np.repeat(np.arange(P.shape[0]), k), counts)
    starts = vf.indptr[near.ravel()]
    offs = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    face_of = vf.indices[np.repeat(starts, counts) + offs]
    tri = F[face_of]
    Q, bary = closest_points_on_triangles(P[point_of], V[tri[:, 0]], V[tri[:, 1]],
                                          V[tri[:, 2]])
    d2 = ((Q - P[point_of]) ** 2).sum(1)
    # per point, the candidate with the smallest distance
    order = np.lexsort((d2, point_of))
    first = order[np.r_[0, np.flatnonzero(np.diff(point_of[order])) + 1]]
    out_face = np.full(P.shape[0], -1, dtype=np.int64)
    out_bary = np.zeros((P.shape[0], 3))
    out_d = np.full(P.shape[0], np.inf)
    out_face[point_of[first]] = face_of[first]
    out_bary[point_of[first]] = bary[first]
    out_d[point_of[first]] = np.sqrt(d2[first])
    return out_face, out_bary, out_d


def facet_transfer(V: np.ndarray, W: np.ndarray, FW: np.ndarray, D: np.ndarray) -> np.ndarray:
    """User-mesh displacements that follow the working facets: ``X_i = sum_k b_ik D_{g_i k}``.

    Each user vertex ``v_i`` is projected onto the working content ``(W, FW)`` (closest
    point on face ``g_i``, barycentric ``b_i``) and takes the barycentric mix of that
    face's working displacements ``D``. The displacement is then affine on each working
    face, so user vertices on one flat working facet stay on one plane after the
    deformation: the style's facets (where a cube style's axis-aligned normals are)
    survive on the user's finer mesh. The thin-plate fit smooths them across the
    working edges instead (measured on Spot, cube style, default preset: mean ``|n|_1``
    1.302 here vs 1.331, docs/neural.md). The price is a kink along working edges,
    which can turn a user triangle that straddles one over: :func:`blend_flip_free` removes those.

    Args:
        V: ``(n, 3)`` user vertices, in the working frame.
        W, FW: the working content (a resampling of the same surface).
        D: ``(k, 3)`` working displacements.

    Returns:
        ``(n, 3)`` user displacements. Exact for displacements affine in space
        (``D = W A^T + c`` gives ``X = P A^T + c``, ``P`` the closest points).
    """
    face, bary, _ = project_to_mesh(np.asarray(V, dtype=np.float64), W, FW)
    return np.einsum("pk,pkc->pc", bary, np.asarray(D, dtype=np.float64)[np.asarray(FW)[face]])


@dataclass(frozen=True)
class Transfer:
    """A prefactored working-mesh -> user-mesh displacement transfer.

    Attributes
    ----------
    n
        User-mesh vertex count.
    rows
        ``(k, n)`` sparse barycentric rows ``B`` (one per working vertex).
    residual_scale
        Mean working edge length ``h`` (the unit of the constraint residuals).
    """

    n: int
    rows: sp.csr_matrix
    weights: np.ndarray
    alpha: float
    residual_scale: float
    _solve: object
    unreached: np.ndarray
    donors: np.ndarray

    def apply(self, D: np.ndarray) -> np.ndarray:
        """User-mesh displacements ``X`` ``(n, 3)`` for working displacements ``D``."""
        rhs = self.rows.T @ (self.alpha * self.weights[:, None] * np.asarray(D, float))
        X = np.column_stack([self._solve(rhs[:, c]) for c in range(3)])  # type: ignore[operator]
        # parts no constraint reaches move with their nearest reached vertex
        X[self.unreached] = X[self.donors]
        return X


def displacement_transfer(
    V: np.ndarray,
    F: np.ndarray,
    W: np.ndarray,
    FW: np.ndarray,
    *,
    stiffness: float = 100.0,
) -> Transfer:
    """Prefactor the thin-plate transfer from the working mesh ``(W, FW)`` to ``(V, F)``.

    Both meshes in the same frame. See the module docstring for the energy.

    Args:
        V, F: the user's mesh.
        W, FW: the working mesh (a resampling of the same surface).
        stiffness: ``alpha h^4``; 100 interpolates the working displacements to a few
            per cent while keeping them smooth at the scale of a working edge.

    Returns:
        :class:`Transfer`; ``.apply(D)`` maps working displacements to user ones.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    W = np.asarray(W, dtype=np.float64)
    FW = np.asarray(FW, dtype=np.int64)
    n = V.shape[0]
    face, bary, _ = project_to_mesh(W, V, F)
    k = W.shape[0]
    B = sp.csr_matrix((bary.ravel(), (np.repeat(np.arange(k), 3), F[face].ravel())),
                      shape=(k, n))
    e = np.sort(FW[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    h = float(np.linalg.norm(W[e[:, 0]] - W[e[:, 1]], axis=1).mean())
    aw = mass_matrix(W, FW, "barycentric")
    L = cotangent_stiffness(V, F)
    mass = mass_matrix(V, F, "voronoi")
    # unreferenced vertices have no mass: a floor keeps M^-1 finite (their L rows are 0)
    floor = max(float(mass.mean()), 1e-300) * 1e-6
    mass = np.maximum(mass, floor)
    alpha = stiffness / h**4
    K = (L @ sp.diags(1.0 / mass) @ L + alpha * (B.T @ sp.diags(aw) @ B)
         + 1e-8 * alpha * sp.diags(mass))
    solve = spla.factorized(sp.csc_matrix(K))
    unreached, donors = _unreached(V, F, np.unique(F[face]))
    return Transfer(n=n, rows=B, weights=aw, alpha=alpha, residual_scale=h, _solve=solve,
                    unreached=unreached, donors=donors)


def _unreached(V: np.ndarray, F: np.ndarray, constrained: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Vertices of components without a constrained vertex (and unreferenced ones),
    with the nearest vertex of a constrained component as each one's donor.

    Small floating pieces and stray vertices (the Stanford bunny has 1113 unreferenced
    vertices) get no working vertex; the thin-plate solve leaves them at ``X = 0``,
    which would tear them off the surface they sit on.
    """
    n = V.shape[0]
    adj = sp.coo_matrix((np.ones(F.size), (F.ravel(), F[:, [1, 2, 0]].ravel())),
                        shape=(n, n))
    _, label = connected_components(adj, directed=False)
    reached = np.isin(label, np.unique(label[constrained]))
    reached[np.setdiff1d(np.arange(n), np.unique(F))] = False
    unreached = np.flatnonzero(~reached)
    if unreached.size == 0:
        return unreached, unreached
    pool = np.flatnonzero(reached)
    _, j = cKDTree(V[pool]).query(V[unreached])
    return unreached, pool[np.asarray(j)]


def blend_flip_free(
    V: np.ndarray,
    F: np.ndarray,
    X_fit: np.ndarray,
    X_smooth: np.ndarray,
    *,
    ramp: int = 2,
    max_rounds: int = 20,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex blend ``t X_fit + (1 - t) X_smooth`` without flipped faces.

    ``X_fit`` follows the working result closely (a stiff transfer) but may turn a few
    user faces over; ``X_smooth`` is a smoother transfer without flips. ``t`` starts
    at 1; every vertex of a flipped face gets ``t = 0``, and ``ramp`` rounds of
    "minimum with the neighbours' mean" make ``t`` rise back to 1 over a few rings, so
    the two fields meet without a seam. This repeats until no face is flipped (w.r.t.
    ``V``); at worst ``t = 0`` everywhere, which is ``X_smooth``.

    Returns:
        ``(X, t)``: the blended displacements and the blend weights ``(n,)``.
    """
    from .metrics import _normals_areas  # numpy only

    n = V.shape[0]
    adj = sp.coo_matrix((np.ones(2 * F.size), (np.r_[F.ravel(), F[:, [1, 2, 0]].ravel()],
                                                np.r_[F[:, [1, 2, 0]].ravel(), F.ravel()])),
                        shape=(n, n)).tocsr()
    adj.data[:] = 1.0
    deg = np.maximum(np.asarray(adj.sum(axis=1)).ravel(), 1.0)
    n0, _ = _normals_areas(V, F)
    allowed = np.ones(n)
    t = allowed
    X = X_fit
    for _ in range(max_rounds):
        t = allowed.copy()
        for _ in range(ramp):
            # (A t) / deg, not (D^-1 A) t: the sum of ones is exact, so t stays 1 far away
            t = np.minimum(t, (adj @ t) / deg)
        X = t[:, None] * X_fit + (1.0 - t[:, None]) * X_smooth
        nrm, _ = _normals_areas(V + X, F)
        bad = (nrm * n0).sum(1) < 0
        if not bad.any():
            return X, t
        allowed[F[bad].ravel()] = 0.0
    return X_smooth, np.zeros(n)
