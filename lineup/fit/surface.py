"""The input surface as the fit sees it: closest-point queries, samples, decimation.

Every stage of the fit asks the same two questions of the user's surface: *where is the
closest surface point to this template vertex* (libigl's AABB tree: exact point-to-
triangle distances, not vertex-to-vertex) and *which surface points have we not yet
covered* (area-weighted random samples with their face normals). Both work on any
triangle soup: several components, holes, non-manifold edges and unreferenced vertices
change nothing, which is why the fit is written against this module and not against a
half-edge structure.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import igl
import numpy as np

from ..mesh import vertex_normals

__all__ = ["Surface", "decimated", "face_normals", "sample_surface", "used_part",
           "vertex_normals"]

#: A copy for fitting is decimated to at most this many faces (the final projection
#: still uses the full surface); the template has ~12k faces, so 60k keeps every
#: detail the template can carry.
FIT_MAX_FACES = 60_000


def face_normals(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals ``(m, 3)`` and areas ``(m,)``; zero-area faces get normal 0."""
    cross = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    norm = np.linalg.norm(cross, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.where(norm[:, None] > 0, cross / norm[:, None], 0.0)
    return n, 0.5 * norm


def sample_surface(
    V: np.ndarray, F: np.ndarray, count: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area-weighted uniform samples: points ``(count, 3)``, normals, face indices.

    Uniform in each triangle by the square-root trick (Osada et al. 2002):
    ``p = (1 - sqrt(r1)) a + sqrt(r1) (1 - r2) b + sqrt(r1) r2 c``.
    """
    n, area = face_normals(V, F)
    rng = np.random.default_rng(seed)
    total = area.sum()
    if total <= 0:
        raise ValueError("the surface has zero area")
    face = rng.choice(len(F), size=count, p=area / total)
    r1, r2 = np.sqrt(rng.random(count)), rng.random(count)
    a, b, c = (V[F[face, i]] for i in range(3))
    P = (1 - r1)[:, None] * a + (r1 * (1 - r2))[:, None] * b + (r1 * r2)[:, None] * c
    return P, n[face], face


@dataclass
class Surface:
    """A triangle surface with an AABB tree for exact closest-point queries."""

    vertices: np.ndarray
    faces: np.ndarray
    _tree: igl.AABB | None = field(default=None, repr=False)
    _winding: igl.FastWindingNumberBVH | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        self.normals, self.areas = face_normals(self.vertices, self.faces)

    @property
    def tree(self) -> igl.AABB:
        if self._tree is None:
            self._tree = igl.AABB()
            self._tree.init(self.vertices, self.faces)
        return self._tree

    @property
    def diagonal(self) -> float:
        return float(np.linalg.norm(self.vertices.max(0) - self.vertices.min(0)))

    def closest(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest surface points of ``P``: ``(distance, point, face normal)``."""
        P = np.ascontiguousarray(P, dtype=np.float64)
        d2, face, C = self.tree.squared_distance(self.vertices, self.faces, P)
        return np.sqrt(np.maximum(d2, 0.0)), C, self.normals[face]

    def signed_distance(self, P: np.ndarray) -> np.ndarray:
        """Signed distances of ``P`` (negative inside), signed by libigl's angle-weighted
        pseudonormal (Baerentzen & Aanaes 2005): the sign is right on any side of an edge
        or a vertex of a closed surface, where a face normal's is not."""
        P = np.ascontiguousarray(P, dtype=np.float64)
        return igl.signed_distance(
            P, self.vertices, self.faces, sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL
        )[0]

    def winding_number(self, P: np.ndarray) -> np.ndarray:
        """The generalized winding number at ``P`` (Jacobson et al. 2013; libigl's fast
        Barnes-Hut evaluation, Barill et al. 2018, its hierarchy built once per surface):
        1 inside a closed surface, 0 outside, and in between a smooth closing of holes
        and gaps -- so ``> 1/2`` is an inside that a soup or a panelled car has too.
        Within rounding of a mesh vertex it is near 1/2 on both sides."""
        if self._winding is None:
            self._winding = igl.FastWindingNumberBVH()
            self._winding.init(self.vertices, self.faces)
        return self._winding.winding_number(np.ascontiguousarray(P, dtype=np.float64))

    def first_hits(self, origin: np.ndarray, direction: np.ndarray, reach: np.ndarray
                   ) -> np.ndarray:
        """The distance along each ray ``origin + s direction`` (unit directions) to the
        first triangle it meets within ``reach``, ``nan`` where it meets none (exact
        ray-triangle tests on the AABB tree)."""
        o = np.ascontiguousarray(origin, dtype=np.float64)
        d = np.ascontiguousarray(direction, dtype=np.float64)
        face, s, _ = self.tree.intersect_ray_first(self.vertices, self.faces, o, d)
        return np.where((face >= 0) & (s <= reach), s, np.nan)

    def sample(self, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        P, N, _ = sample_surface(self.vertices, self.faces, count, seed)
        return P, N


def used_part(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop unreferenced vertices and faces with a repeated index (they carry no area)."""
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])]
    used = np.unique(F)
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def decimated(V: np.ndarray, F: np.ndarray, max_faces: int = FIT_MAX_FACES) -> Surface:
    """A copy with at most ``max_faces`` faces (quadric decimation, fast_simplification)."""
    if len(F) <= max_faces:
        return Surface(V, F)
    import fast_simplification  # only large inputs need it

    Vd, Fd = fast_simplification.simplify(
        np.asarray(V, dtype=np.float32), np.asarray(F, dtype=np.int32),
        target_reduction=1.0 - max_faces / len(F),
    )
    Vd, Fd = used_part(np.asarray(Vd, dtype=np.float64), np.asarray(Fd, dtype=np.int64))
    return Surface(Vd, Fd)
