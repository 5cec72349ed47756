"""Midpoint-subdivision hierarchies: large families mixed on a coarse level, prolongated.

A line-up with the paper's bands keeps only the modes below 3000 of every mesh
(content ``[0, 100)``, style ``[100, 3000)``). On a family of 10^5..10^6 vertices those
modes are smooth at the mesh scale -- mode 3000 of a 1.6M-vertex car has ~500
vertices per wavelength squared -- so they are resolved by a much coarser mesh of the
same surface, while every fine-level route is out of reach: 3000 eigenvectors of a
1.6M-vertex mesh are 38 GB, a polynomial filter at mode 3000 needs a degree that grows
like ``sqrt(lam_max / lam_3000)`` (~50x the car's), and shift-invert needs an LU of the
whole mesh.

So a family that is a midpoint subdivision of a coarser one (the built-in cars
subdivided 1, 2, 3, 4 times: 24k, 97k, 389k, 1.56M vertices) is mixed on its coarsest
level with at least ``COARSE_MIN_MODES_RATIO`` times the band's top index vertices, and
the result is *prolongated*: ``V_fine = P V_coarse`` with ``P`` the subdivision's
interpolation (a coarse vertex keeps its value, an edge midpoint takes the mean of its
two ends), the nested P1 finite-element spaces of Pinkall & Polthier's cotangent
Laplacian. This is the coarse-level solve of hierarchical eigensolvers (HSIM,
Nasikun & Hildebrandt 2018) without their fine-level refinement: the fine mesh's own
modes enter only through the coarse level's discretisation of the same surface.

The hierarchy is *detected* from the connectivity (:func:`coarsen`), so an uploaded
mesh written by :func:`subdivide` (or any mesh with the same face layout) is found
without extra metadata; the coarse mesh's positions are the fine mesh's positions at
the coarse vertices (injection), so a deformed style car keeps its own geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..mesh import Mesh

#: The coarse level must have at least this many vertices per mode of the bands' top
#: (2: the paper's 3000 on the 6k-vertex base of the built-in cars; docs/spectral.md
#: measures how much the result moves between that level and the next finer one).
COARSE_MIN_MODES_RATIO = 2
#: Meshes above this size are mixed on a detected coarse level: above the dense
#: solver's limit (20000) the exact route is out of reach, and the fine-level fast route
#: already costs 12-16 s at 24k vertices (rational filter, 22 ms per solve) against
#: ~2 s on the 6k base.
MULTILEVEL_MIN_N = 20_000


def band_top(weights: object, n_modes: int) -> int | None:
    """The highest mode index the bands keep, or ``None`` if one reaches the top.

    Only band-limited weights (both bands with finite upper ends, no explicit arrays
    with a non-zero tail) can be computed on a coarse level: a band to the top keeps
    the fine mesh's own detail.
    """
    wc, ws = weights.content(n_modes), weights.style(n_modes)  # type: ignore[attr-defined]
    if wc.tail != 0.0 or ws.tail != 0.0:
        return None
    return max(wc.k, ws.k)


def level_for(mesh: Mesh, weights: object, n_modes: int) -> Level | None:
    """The coarse level a large band-limited mix runs on, or ``None`` (mix as is)."""
    if mesh.n_vertices <= MULTILEVEL_MIN_N:
        return None
    top = band_top(weights, n_modes)
    if top is None:
        return None
    return coarse_level(mesh, COARSE_MIN_MODES_RATIO * top)


def unique_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(edges (e, 2) sorted rows, inverse (m, 3))``: edge ``j`` of face ``f`` is
    ``(F[f, j], F[f, (j + 1) % 3])`` and ``edges[inverse[f, j]]`` is it, sorted."""
    F = np.asarray(faces, dtype=np.int64)
    lo = np.minimum(F, np.roll(F, -1, axis=1)).ravel()
    hi = np.maximum(F, np.roll(F, -1, axis=1)).ravel()
    # one int64 key per edge: np.unique on it is ~10x faster than on (e, 2) rows
    base = np.int64(hi.max() + 1 if hi.size else 1)
    keys, inverse = np.unique(lo * base + hi, return_inverse=True)
    edges = np.stack([keys // base, keys % base], axis=1)
    return edges, inverse.reshape(F.shape)


def subdivide(mesh: Mesh, name: str | None = None) -> Mesh:
    """Midpoint 1-to-4 subdivision keeping the coarse vertices first, in their order.

    Vertex order: the ``n`` coarse vertices, then one midpoint per unique edge (edges
    sorted by their vertex ids). Face ``f = (a, b, c)`` becomes four faces in this
    order (``ab`` = midpoint of ``a b``): ``(a, ab, ca), (ab, b, bc), (ca, bc, c),
    (ab, bc, ca)`` -- orientation kept; :func:`coarsen` reads exactly this layout.
    """
    F = np.asarray(mesh.faces, dtype=np.int64)
    n = mesh.n_vertices
    edges, inv = unique_edges(F)
    mid = n + inv  # (m, 3): midpoint of edge (F[:, j], F[:, j+1])
    ab, bc, ca = mid[:, 0], mid[:, 1], mid[:, 2]
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    fine_faces = np.stack(
        [
            np.stack([a, ab, ca], axis=1),
            np.stack([ab, b, bc], axis=1),
            np.stack([ca, bc, c], axis=1),
            np.stack([ab, bc, ca], axis=1),
        ],
        axis=1,
    ).reshape(-1, 3)
    V0 = mesh.vertices
    V = np.concatenate([V0, 0.5 * (V0[edges[:, 0]] + V0[edges[:, 1]])])
    return Mesh(V, fine_faces, name or f"{mesh.name}-sub")


def prolongation(edges: np.ndarray, n_coarse: int) -> sp.csr_matrix:
    """``P`` ``(n_coarse + e, n_coarse)``: identity on the coarse vertices, then the mean
    of each edge's two ends (the nested P1 spaces of a midpoint subdivision)."""
    e = edges.shape[0]
    rows = np.concatenate([np.arange(n_coarse), np.repeat(np.arange(n_coarse, n_coarse + e), 2)])
    cols = np.concatenate([np.arange(n_coarse), edges.ravel()])
    vals = np.concatenate([np.ones(n_coarse), np.full(2 * e, 0.5)])
    return sp.csr_matrix((vals, (rows, cols)), shape=(n_coarse + e, n_coarse))


@dataclass(frozen=True, eq=False)
class Level:
    """A coarse level of a fine mesh: ``fine.vertices ~ P @ coarse.vertices``."""

    coarse: Mesh
    P: sp.csr_matrix
    levels: int

    def prolongate(self, X: np.ndarray) -> np.ndarray:
        return np.asarray(self.P @ X)

    def restrict(self, fine: Mesh, name: str | None = None) -> Mesh:
        """``fine``'s positions at the coarse vertices, on the coarse connectivity."""
        n = self.coarse.n_vertices
        return Mesh(fine.vertices[:n], self.coarse.faces, name or fine.name)


def coarsen(mesh: Mesh) -> Level | None:
    """Undo one :func:`subdivide` from the face layout alone, or ``None``.

    Checks every group of four faces for the layout ``(a, ab, ca), (ab, b, bc),
    (ca, bc, c), (ab, bc, ca)``, that the corners are exactly the vertices ``0..n-1``
    and the midpoints ``n..`` and that each midpoint belongs to one coarse edge, in
    the order :func:`subdivide` numbers them.
    """
    F = np.asarray(mesh.faces, dtype=np.int64)
    if F.shape[0] == 0 or F.shape[0] % 4:
        return None
    g = F.reshape(-1, 4, 3)
    a, ab, ca = g[:, 0, 0], g[:, 0, 1], g[:, 0, 2]
    b, bc, c = g[:, 1, 1], g[:, 1, 2], g[:, 2, 2]
    ok = (
        (g[:, 1, 0] == ab) & (g[:, 2, 0] == ca) & (g[:, 2, 1] == bc)
        & (g[:, 3, 0] == ab) & (g[:, 3, 1] == bc) & (g[:, 3, 2] == ca)
    )
    if not ok.all():
        return None
    coarse_faces = np.stack([a, b, c], axis=1)
    n = int(coarse_faces.max()) + 1
    corners = np.unique(coarse_faces)
    if corners.shape[0] != n or np.stack([ab, bc, ca]).min() < n:
        return None
    edges, inv = unique_edges(coarse_faces)
    if n + edges.shape[0] != mesh.n_vertices:
        return None
    if not np.array_equal(n + inv, np.stack([ab, bc, ca], axis=1)):
        return None
    coarse = Mesh(mesh.vertices[:n], coarse_faces, f"{mesh.name}-coarse")
    return Level(coarse, prolongation(edges, n), 1)


def coarse_level(mesh: Mesh, min_vertices: int) -> Level | None:
    """The coarsest detected level with ``>= min_vertices`` vertices (``None``: none)."""
    found: Level | None = None
    current = mesh
    while True:
        lvl = coarsen(current)
        if lvl is None or lvl.coarse.n_vertices < min_vertices:
            return found
        if found is None:
            found = lvl
        else:
            found = Level(lvl.coarse, (found.P @ lvl.P).tocsr(), found.levels + 1)
        current = lvl.coarse
