"""Quality measures returned with every stylization.

``chamfer``, ``hausdorff``  between two surfaces, from ``n`` area-uniform samples per
    surface plus the vertices (seeded, so repeatable): with ``d(p, B)`` the distance of
    a point to the nearest sample of the other surface,
    ``chamfer = (mean_{a} d(a, B) + mean_{b} d(b, A)) / 2 / diag`` and
    ``hausdorff = max(max_a d(a, B), max_b d(b, A)) / diag``, ``diag`` the content's
    bounding-box diagonal.
``normal_l1``  area-weighted mean of ``|n|_1`` over the unit face normals: 1 when every
    face is axis-aligned, sqrt(3) at worst. This is the ``||R n||_1`` term of Liu &
    Jacobson, "Cubic Stylization" (SIGGRAPH Asia 2019) with ``R = I``;
    ``cubeness = (sqrt(3) - normal_l1) / (sqrt(3) - 1)`` maps it to [0, 1] (1 = cube).
``flipped_faces``  faces whose normal makes an angle above 90 degrees with the same
    face of the reference (same connectivity).
``triangle quality``  ``q = 4 sqrt(3) A / (l1^2 + l2^2 + l3^2)``: 1 for an equilateral
    triangle, 0 for a degenerate one; we report the minimum and the mean.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

SQRT3 = float(np.sqrt(3.0))


def _normals_areas(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    cr = np.cross(b - a, c - a)
    nrm = np.linalg.norm(cr, axis=1)
    return cr / np.maximum(nrm, 1e-300)[:, None], 0.5 * nrm


def sample_surface(V: np.ndarray, F: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``n`` points uniformly by area (seeded), plus all vertices."""
    _, areas = _normals_areas(V, F)
    rng = np.random.default_rng(seed)
    total = areas.sum()
    if total <= 0:
        return np.array(V, dtype=np.float64)
    fi = rng.choice(F.shape[0], size=n, p=areas / total)
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], 1)
    pts = (V[F[fi]] * w[:, :, None]).sum(axis=1)
    return np.vstack([pts, V])


def chamfer_hausdorff(
    VA: np.ndarray, FA: np.ndarray, VB: np.ndarray, FB: np.ndarray, *,
    n: int = 5000, diag: float | None = None, seed: int = 0,
) -> tuple[float, float]:
    """Symmetric mean (Chamfer) and max (Hausdorff) distance, divided by ``diag``."""
    pa = sample_surface(VA, FA, n, seed)
    pb = sample_surface(VB, FB, n, seed + 1)
    dab = cKDTree(pb).query(pa)[0]
    dba = cKDTree(pa).query(pb)[0]
    if diag is None:
        diag = float(np.linalg.norm(VB.max(0) - VB.min(0)))
    return float(0.5 * (dab.mean() + dba.mean()) / diag), float(max(dab.max(), dba.max()) / diag)


def normal_l1(V: np.ndarray, F: np.ndarray) -> float:
    """Area-weighted mean ``|n|_1`` of the unit face normals (Liu & Jacobson 2019)."""
    n, a = _normals_areas(V, F)
    return float((np.abs(n).sum(1) * a).sum() / max(a.sum(), 1e-300))


def cubeness(V: np.ndarray, F: np.ndarray) -> float:
    """``(sqrt(3) - normal_l1) / (sqrt(3) - 1)``: 1 for axis-aligned faces."""
    return (SQRT3 - normal_l1(V, F)) / (SQRT3 - 1.0)


def flipped_faces(V: np.ndarray, V_ref: np.ndarray, F: np.ndarray) -> int:
    """Faces whose normal reversed w.r.t. the reference positions (dot < 0)."""
    n, _ = _normals_areas(V, F)
    n0, _ = _normals_areas(V_ref, F)
    return int(((n * n0).sum(1) < 0).sum())


def triangle_quality(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Per-face ``4 sqrt(3) A / (l1^2 + l2^2 + l3^2)`` in [0, 1]."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    _, area = _normals_areas(V, F)
    s = ((b - a) ** 2).sum(1) + ((c - b) ** 2).sum(1) + ((a - c) ** 2).sum(1)
    return 4.0 * SQRT3 * area / np.maximum(s, 1e-300)


def quality_metrics(
    V: np.ndarray, V_content: np.ndarray, F: np.ndarray, *, n_samples: int = 5000
) -> dict[str, float | int]:
    """All geometric measures of a result ``V`` against the content ``V_content``.

    Both are on the same connectivity ``F`` (the working mesh), in the same frame.
    """
    diag = float(np.linalg.norm(V_content.max(0) - V_content.min(0)))
    ch, hd = chamfer_hausdorff(V, F, V_content, F, n=n_samples, diag=diag)
    q = triangle_quality(V, F)
    q0 = triangle_quality(V_content, F)
    return {
        "chamfer": ch,
        "hausdorff": hd,
        "max_vertex_displacement": float(np.linalg.norm(V - V_content, axis=1).max() / diag),
        "normal_l1": normal_l1(V, F),
        "normal_l1_content": normal_l1(V_content, F),
        "cubeness": cubeness(V, F),
        "cubeness_content": cubeness(V_content, F),
        "flipped_faces": flipped_faces(V, V_content, F),
        "min_triangle_quality": float(q.min()),
        "mean_triangle_quality": float(q.mean()),
        "min_triangle_quality_content": float(q0.min()),
    }
