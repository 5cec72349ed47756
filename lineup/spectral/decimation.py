"""Decimation and barycentric transfer for coarse levels of non-nested meshes.

A large family that is not a midpoint subdivision (:mod:`.multilevel`) is mixed on a
*decimated* copy of one member's surface. This module holds the geometry that needs:

* :func:`decimate`: shortest-edge collapse to the edge midpoint (libigl's
  ``igl.decimate``, which only collapses edges that keep the surface a manifold of
  the same topology), deterministic. It coarsens *isotropically*: the coarse
  triangles have about equal size everywhere, which is what resolving the bands'
  modes needs (mode 3000 oscillates with the same wavelength on a flat door as on a
  curved fender), and they stay well shaped (smallest angle 5-13 degrees on the
  subdivided cars). Quadric collapse (Garland & Heckbert, ``fast_simplification``)
  was measured and rejected: it has zero cost along flat regions and creases, so on
  the subdivided cars it left ~450 triangles below 1 degree (down to 1e-12 degrees;
  the cotangent Laplacian only clamps those, ``laplacian.COT_SUM_MAX``), and a
  flip/collapse repair pass did not remove them; it fits the surface more closely
  (fine-to-coarse RMS 9e-5 against 9e-4 of the diagonal) by spending few vertices on
  flat areas -- the opposite of what the modes need.
* :func:`closest_barycentric`: for points, the closest point on a triangle mesh
  (libigl's AABB tree, exact point-triangle distance) and its barycentric
  coordinates -- rows of the prolongation (fine vertex in a coarse triangle) and of
  the restriction (coarse vertex on the fine surface).

Only numpy, libigl (and ``fast_simplification`` for non-manifold input):
``lineup.fit`` has its own decimation for fitting and is not imported by the
spectral engine.
"""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)


def triangle_angles(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Corner angles ``(m, 3)`` in degrees (``atan2(|u x v|, u . v)``: exact near 0 and 180)."""
    p = [V[F[:, i]] for i in range(3)]
    out = np.empty(F.shape, dtype=np.float64)
    for i in range(3):
        u, v = p[(i + 1) % 3] - p[i], p[(i + 2) % 3] - p[i]
        out[:, i] = np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v), axis=1),
                                          np.einsum("ij,ij->i", u, v)))
    return out


def edge_manifold(F: np.ndarray) -> bool:
    """Every edge in at most two faces, traversed once each way (consistently oriented)
    -- what ``igl.decimate`` assumes (on other input it returns nothing)."""
    F = np.asarray(F, dtype=np.int64)
    a, b = F.ravel(), np.roll(F, -1, axis=1).ravel()
    base = np.int64(F.max() + 1 if F.size else 1)
    directed = a * base + b
    if np.unique(directed).shape[0] != directed.shape[0]:
        return False
    undirected = np.minimum(a, b) * base + np.maximum(a, b)
    return bool(np.unique(undirected, return_counts=True)[1].max(initial=0) <= 2)


def _compact(Vd: np.ndarray, Fd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop faces with a repeated index and unreferenced vertices."""
    Fd = Fd[(Fd[:, 0] != Fd[:, 1]) & (Fd[:, 1] != Fd[:, 2]) & (Fd[:, 0] != Fd[:, 2])]
    used = np.unique(Fd)
    remap = np.full(len(Vd), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return Vd[used], remap[Fd]


def decimate(V: np.ndarray, F: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """``(V, F)`` decimated to about ``n_vertices`` vertices by shortest-edge collapse.

    The face target keeps the input's face/vertex ratio (2 on a closed surface:
    Euler's formula), so the vertex count lands near ``n_vertices``. Faces with a
    repeated index and unreferenced vertices are dropped. A mesh that is not edge-
    manifold (a scan with fins or flipped patches) cannot take ``igl.decimate``; it
    falls back to quadric collapse (``fast_simplification``, any triangle soup), whose
    slivers the cotangent Laplacian's clamp then has to absorb (logged).
    """
    target = int(round(n_vertices * F.shape[0] / max(1, V.shape[0])))
    target = min(target, F.shape[0])
    if edge_manifold(F):
        import igl  # libigl, also used for the closest-point queries

        out = igl.decimate(np.asfortranarray(V, dtype=np.float64),
                           np.asfortranarray(F, dtype=np.int32), target)
        Vd, Fd = _compact(np.ascontiguousarray(out[0], dtype=np.float64),
                          np.ascontiguousarray(out[1], dtype=np.int64))
        if Fd.shape[0] >= 4:
            return Vd, Fd
    import fast_simplification  # the fallback only

    log.warning("decimate: mesh is not edge-manifold; quadric collapse instead "
                "(expect slivers)")
    Vd, Fd = fast_simplification.simplify(np.ascontiguousarray(V, dtype=np.float64),
                                          np.ascontiguousarray(F, dtype=np.int32),
                                          target_count=max(1, target - 1))
    return _compact(np.asarray(Vd, dtype=np.float64), np.asarray(Fd, dtype=np.int64))


def barycentric(X: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Barycentric coordinates ``(k, 3)`` of points ``X`` in triangles ``(A, B, C)``.

    The Gram-matrix solve of ``X - A = v (B - A) + w (C - A)``; a point from a
    closest-point query lies in its triangle, so the coordinates are clipped to
    ``[0, 1]`` (rounding) and renormalised to sum to exactly 1. A triangle with no
    area (all rows of the Gram matrix parallel) gives the nearest corner weight 1.
    """
    v0, v1, v2 = B - A, C - A, X - A
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    ok = den > 1e-30 * np.maximum(d00 * d11, 1e-300)
    safe = np.where(ok, den, 1.0)
    v = (d11 * d20 - d01 * d21) / safe
    w = (d00 * d21 - d01 * d20) / safe
    out = np.stack([1.0 - v - w, v, w], axis=1)
    if not ok.all():
        bad = ~ok
        dist = np.stack([np.linalg.norm(X[bad] - P[bad], axis=1) for P in (A, B, C)], axis=1)
        out[bad] = 0.0
        out[np.flatnonzero(bad), np.argmin(dist, axis=1)] = 1.0
    out = np.clip(out, 0.0, 1.0)
    return out / out.sum(axis=1, keepdims=True)


def closest_barycentric(V: np.ndarray, F: np.ndarray, X: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points of ``X`` on the mesh ``(V, F)``: ``(vertex ids (k, 3), weights
    (k, 3), distances (k,))`` -- ``weights @ V[ids]`` is the closest point."""
    import igl  # libigl: exact point-triangle distances through an AABB tree

    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    X = np.ascontiguousarray(X, dtype=np.float64)
    tree = igl.AABB()
    tree.init(V, F)
    d2, face, C = tree.squared_distance(V, F, X)
    ids = F[face]
    W = barycentric(C, V[ids[:, 0]], V[ids[:, 1]], V[ids[:, 2]])
    return ids, W, np.sqrt(np.maximum(d2, 0.0))
