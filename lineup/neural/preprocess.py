"""Bring a mesh to the stylization's working form, and back.

The paper (Sec. 4.1) "pre-process[es] the mesh model by sampling it to 2000 faces,
moving it to the geometric center, and normalizing it to a unit sphere". We do:

1. **resample** to about ``target_faces`` triangles: larger meshes are decimated by
   quadric edge collapse (``fast-simplification``, MIT), smaller ones are first
   midpoint-subdivided (which keeps the shape exactly) until they have at least
   ``target_faces`` -- a 12-face cube becomes 3072 faces -- then decimated;
2. **centre**: subtract the bounding-box centre ``c = (min + max) / 2`` (as the
   MeshNet reference does);
3. **unit sphere**: divide by ``s = max_i |v_i - c|``.

:class:`Normalization` keeps ``(c, s)`` so a result ``V'`` maps back to the user's
scale as ``V' * s + c``. The result lives on the *resampled* connectivity: the
optimisation moves the vertices of the ~2000-face mesh, it cannot move the user's
original vertices (a different, finer vertex set).
"""

from __future__ import annotations

from dataclasses import dataclass

import fast_simplification
import numpy as np
import trimesh

from ..errors import MeshError
from ..mesh import Mesh


@dataclass(frozen=True)
class Normalization:
    """``normalized = (original - center) / scale``."""

    center: np.ndarray
    scale: float

    def apply(self, vertices: np.ndarray) -> np.ndarray:
        return (np.asarray(vertices, dtype=np.float64) - self.center) / self.scale

    def invert(self, vertices: np.ndarray) -> np.ndarray:
        return np.asarray(vertices, dtype=np.float64) * self.scale + self.center


def normalization(vertices: np.ndarray) -> Normalization:
    """Bounding-box centre and the radius of the enclosing centred sphere."""
    v = np.asarray(vertices, dtype=np.float64)
    center = 0.5 * (v.min(axis=0) + v.max(axis=0))
    scale = float(np.sqrt(((v - center) ** 2).sum(axis=1).max()))
    if not np.isfinite(scale) or scale <= 0:
        raise MeshError("the mesh has zero extent", code="degenerate-faces")
    return Normalization(center, scale)


def drop_unreferenced(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop unreferenced vertices (decimation leaves none, but inputs may)."""
    used = np.unique(f)
    if used.shape[0] == v.shape[0]:
        return v, f
    remap = -np.ones(v.shape[0], dtype=np.int64)
    remap[used] = np.arange(used.shape[0])
    return v[used], remap[f]


def resample(
    vertices: np.ndarray,
    faces: np.ndarray,
    target_faces: int,
    *,
    agg: float = 7.0,
    slack: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    """Subdivide and/or decimate to roughly ``target_faces`` triangles.

    Decimation stops at ``target_faces`` or a little below (quadric collapse removes
    two faces per collapse on manifold parts); meshes already within ``slack``
    (10 %) above the target are left alone.
    """
    # writable contiguous copies: Mesh arrays are read-only, which the C++ binding rejects
    v = np.array(vertices, dtype=np.float64, order="C")
    f = np.array(faces, dtype=np.int64, order="C")
    if target_faces < 4:
        raise MeshError(f"target face count must be >= 4, got {target_faces}")
    while f.shape[0] < target_faces:
        v, f = trimesh.remesh.subdivide(v, f)
    if f.shape[0] > target_faces * (1 + slack):
        v, f = fast_simplification.simplify(v, f.astype(np.int32), target_count=target_faces,
                                            agg=agg)
        f = np.asarray(f, dtype=np.int64)
    v, f = drop_unreferenced(np.asarray(v, dtype=np.float64), f)
    return v, f


@dataclass(frozen=True)
class Prepared:
    """A mesh in the stylization's working form.

    Attributes
    ----------
    vertices, faces
        The resampled mesh, normalised to the unit sphere.
    norm
        The map back to the user's scale.
    source_faces
        Face count of the user's mesh before resampling.
    """

    vertices: np.ndarray
    faces: np.ndarray
    norm: Normalization
    source_faces: int

    def to_user_mesh(self, vertices: np.ndarray, name: str) -> Mesh:
        """``vertices`` (normalised, on the resampled connectivity) in user scale."""
        return Mesh(self.norm.invert(vertices), self.faces, name)


def prepare(mesh: Mesh, target_faces: int = 2000) -> Prepared:
    """Resample to ``target_faces``, centre and scale into the unit sphere.

    The normalisation is computed on the *resampled* vertices so the working mesh
    touches the unit sphere exactly; mapping back uses the same ``(c, s)``.
    """
    v, f = resample(mesh.vertices, mesh.faces, target_faces)
    norm = normalization(v)
    return Prepared(norm.apply(v), f, norm, mesh.n_faces)
