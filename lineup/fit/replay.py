"""The family's own construction replayed on the input: a subdivided cube cast onto the car.

Observed on the six Umetani cars (docs/fit.md, *The family's construction, replayed*),
and checked on every member before it is used, never assumed:

* **the hierarchy**: the 6 146 vertices are a cube's 8 corners subdivided five times --
  every quad into four, by its edge midpoints and its centre -- numbered level by level:
  levels end at ``6 * 4^l + 2`` vertices (8, 26, 98, 386, 1538, 6146); a vertex of
  level ``l`` has as *parents* the two ends of the level ``l - 1`` edge it splits, or the
  four corners of the level ``l - 1`` quad it centres;
* **one direction per vertex**: each member's vertex minus its parents' mean,
  ``d_v = x_v - mean(x_parents)``, is parallel on every member to one direction ``u_v``
  of its own (the six cars: to 2e-6 of the car's size, the files' 6-decimal rounding,
  while ``|d_v|`` runs from 1e-6 to 0.3 of it);
* **the crossing nearest the parents**: ``x_v = mean(x_parents) + t_v u_v`` with
  ``t_v`` the crossing of that line with the car nearest ``t = 0`` (on each car's own
  surface, 98.8 % of the vertices; the rest are crossings of a line with the wrap that
  the original car, not the wrap, decided).

That is the construction of Umetani's autoencoder data set (Umetani 2017, *Exploring
generative 3D shapes using autoencoder networks*: a cube refined by subdivision, each
new vertex cast from its parents onto the car), and it is the family's correspondence:
vertex ``v`` *is* where that line meets the car. So, where it holds, the input's
vertices follow from its 8 corners -- the support points along the cube diagonals, read
off as for the cage (:func:`.cage.support_points`) -- and its surface alone, level by
level, with no prior shape and no correspondence: on the bench's re-meshed held-out
cars the fit ends 0.007-0.048 % of the diagonal (mean per car) from their own vertices,
where the line step ended at 0.34-0.63 %.

:meth:`SubdivisionModel.from_members` finds the hierarchy in the template's connectivity
and vertex order and checks the directions on the members; it returns ``None`` for any
family made some other way (the built-in one, or the Umetani cars re-numbered), and the
fit then does what it did before.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..mesh import vertex_normals
from .surface import Surface

__all__ = ["SubdivisionLevel", "SubdivisionModel", "nearest_crossings", "replay"]

#: A member's displacement from its parents' mean may leave the vertex's direction by
#: at most this fraction of the member's size (the Umetani files: 2e-6, their rounding;
#: the direction rule that is *not* theirs, the parents' directions summed, leaves 0.1-3 %)
PARALLEL_RTOL = 1e-4
#: Shorter displacements (fraction of the size) on every member give no direction of
#: their own: the vertex is cast along the members' mean surface normal instead
DIRECTION_MIN = 1e-5
#: The search span along a line: this many times the longest displacement any member has
#: at the vertex, plus ``SPAN_MIN`` of the input's diagonal, at most ``SPAN_MAX`` of it
SPAN_FACTOR = 2.0
SPAN_MIN = 0.05
SPAN_MAX = 0.6
#: Samples of the winding number on each side of the parents' mean (a crossing pair
#: closer than one step -- a part thinner than ``span / SAMPLES`` -- is not seen)
SAMPLES = 32
#: A crossing farther than this (fraction of the diagonal) from the fit before the
#: replay is not taken: a line through a hole or a gap between panels that meets the
#: car's far side lands a car's width away (the line step's own error on the bench:
#: p95 <= 1.8 %, at most 5.4 %)
GUARD = 0.05


@dataclass(frozen=True)
class SubdivisionLevel:
    """The vertices of one level ``(m,)`` and their parents ``(m, 4)``: an edge
    vertex's two ends twice (the same mean), a face vertex's four corners."""

    vertices: np.ndarray
    parents: np.ndarray


@dataclass(frozen=True)
class SubdivisionModel:
    """The family's hierarchy (level 0: the cube's corners ``(8,)``), each vertex's
    direction ``(n, 3)`` (unit) and ``reach (n,)``: the longest displacement along it
    on any member, as a fraction of that member's size."""

    corners: np.ndarray
    levels: tuple[SubdivisionLevel, ...]
    direction: np.ndarray
    reach: np.ndarray

    @classmethod
    def from_members(
        cls, members: Sequence[np.ndarray], faces: np.ndarray
    ) -> SubdivisionModel | None:
        """The model, or ``None`` where the members are not such a subdivision (fewer
        than two members, another vertex count or order, a displacement off its
        direction on any member)."""
        A = np.stack([np.asarray(m, dtype=np.float64) for m in members])
        n = A.shape[1]
        bounds = _level_bounds(n)
        if len(A) < 2 or bounds is None:
            return None
        size = np.linalg.norm(np.ptp(A, axis=1), axis=1)  # (members,)
        # the finest level's graph is the template's; each coarser level's is made of
        # the edges the finer level split (an edge vertex's two parents)
        graph = _adjacency(np.asarray(faces, dtype=np.int64), n)
        parents = np.full((n, 4), -1, dtype=np.int64)
        for lo, hi in reversed(list(zip(bounds[:-1], bounds[1:], strict=True))):
            if not _classify_level(graph, A, size, parents, lo, hi):
                return None
            split = parents[lo:hi][parents[lo:hi, 0] == parents[lo:hi, 2]]
            graph = _graph(split[:, 0], split[:, 1], n)
        direction, reach = _directions(A, size, parents, np.asarray(faces, dtype=np.int64))
        levels = tuple(
            SubdivisionLevel(np.arange(lo, hi), parents[lo:hi])
            for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)
        )
        return cls(np.arange(8), levels, direction, reach)


def _level_bounds(n: int) -> list[int] | None:
    """``[8, 26, 98, ...]`` up to ``n`` where ``n = 6 * 4^L + 2`` with ``L >= 1``."""
    bounds = [8]
    while bounds[-1] < n:
        bounds.append(6 * 4 ** len(bounds) + 2)
    return bounds if bounds[-1] == n and len(bounds) > 1 else None


def _adjacency(F: np.ndarray, n: int) -> sp.csr_matrix:
    """The vertex graph of the triangles ``F`` (a quad's diagonal is an edge too)."""
    return _graph(np.concatenate([F[:, 0], F[:, 1], F[:, 2]]),
                  np.concatenate([F[:, 1], F[:, 2], F[:, 0]]), n)


def _graph(i: np.ndarray, j: np.ndarray, n: int) -> sp.csr_matrix:
    """The undirected graph of the edges ``(i, j)`` on ``n`` vertices."""
    G = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()
    return (G + G.T).tocsr()


def _parallel(A: np.ndarray, size: np.ndarray, v: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Whether, for each vertex ``v[i]`` with parents ``P[i]``, every member's
    displacement from the parents' mean is parallel to one direction (to
    ``PARALLEL_RTOL`` of the member's size)."""
    D = (A[:, v] - A[:, P].mean(axis=2)) / size[:, None, None]  # (members, m, 3)
    S = np.einsum("kmi,kmj->mij", D, D)
    u = np.linalg.eigh(S)[1][:, :, -1]  # the leading direction of the members' spread
    off = D - np.einsum("kmi,mi->km", D, u)[:, :, None] * u[None]
    return np.linalg.norm(off, axis=2).max(axis=0) <= PARALLEL_RTOL


def _classify_level(
    G: sp.csr_matrix, A: np.ndarray, size: np.ndarray, parents: np.ndarray, lo: int, hi: int
) -> bool:
    """Fill ``parents[lo:hi]`` for one level; ``False`` where the level is not one.

    Which vertices are quad centres follows from the graph (:func:`_quad_centres`), for
    any triangulation of the quads; an edge vertex's parents are its two lower
    neighbours, a quad centre's the parents of the four edge vertices around it. The
    members' displacements must then be parallel at every vertex (:func:`_parallel`).
    """
    nbrs = [G.indices[G.indptr[v]:G.indptr[v + 1]] for v in range(lo, hi)]
    low = [nb[nb < lo] for nb in nbrs]
    same = [nb[(nb >= lo) & (nb < hi)] - lo for nb in nbrs]
    for face in _quad_centres(low, same):
        P = np.full((hi - lo, 4), -1, dtype=np.int64)
        edges = np.flatnonzero(~face)
        two = np.stack([low[i] for i in edges])
        P[edges] = np.concatenate([two, two], axis=1)
        quads = [np.unique(P[same[i], :2]) for i in np.flatnonzero(face)]
        if any(len(q) != 4 for q in quads):
            continue
        P[np.flatnonzero(face)] = np.stack(quads)
        if _parallel(A, size, np.arange(lo, hi), P).all():
            parents[lo:hi] = P
            return True
    return False


def _quad_centres(low: list[np.ndarray], same: list[np.ndarray]) -> list[np.ndarray]:
    """The reading of a level's graph as quad centres (a mask, in a list; empty where
    the level is not a subdivision's or the graph does not settle it).

    In the triangulated level a quad centre is joined to the four edge vertices around
    it and to none or some of the quad's corners (the diagonals it carries); an edge
    vertex to exactly its two parents among the lower vertices, to the two quad centres
    beside it and to none to four other edge vertices (the other diagonals). So a vertex
    with other than two lower neighbours is a centre, one with other than four of its
    own level an edge vertex, a centre's neighbours of its level are edge vertices, and
    an edge vertex has exactly two centres among them; a third of a level are centres.
    The quads cut along one diagonal throughout (either one) or along random ones settle
    every vertex; cut so that every vertex has two lower and four own-level neighbours
    (every other quad the other way) nothing seeds the rules, and the family is not used.
    """
    state = np.zeros(len(low), dtype=np.int8)  # 1 centre, -1 edge vertex, 0 not known
    state[[len(lw) != 2 for lw in low]] = 1
    state[(state == 0) & np.array([len(s) != 4 for s in same])] = -1
    settled = _propagate(state, same)
    if settled is None or (settled == 0).any() or 3 * int((settled == 1).sum()) != len(low):
        return []
    return [settled == 1]


def _propagate(state: np.ndarray, same: list[np.ndarray]) -> np.ndarray | None:
    """``state`` with the rules applied until nothing changes; ``None`` on a
    contradiction (two centres joined, an edge vertex without two centres)."""
    changed = True
    while changed:
        changed = False
        for i in np.flatnonzero(state != 0):
            nb = same[i]
            if state[i] == 1:
                if (state[nb] == 1).any():
                    return None
                new, value = nb[state[nb] == 0], -1
            else:
                centres, open_ = int((state[nb] == 1).sum()), nb[state[nb] == 0]
                if centres > 2 or centres + len(open_) < 2:
                    return None
                new = open_ if centres == 2 or centres + len(open_) == 2 else open_[:0]
                value = -1 if centres == 2 else 1
            state[new] = value
            changed |= len(new) > 0
    return state


def _directions(
    A: np.ndarray, size: np.ndarray, parents: np.ndarray, F: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each vertex's unit direction (the leading direction of the members'
    displacements; the mean member's surface normal where every displacement is shorter
    than ``DIRECTION_MIN``) and its reach; the corners get 0 and 0."""
    n = A.shape[1]
    v = np.arange(8, n)
    D = (A[:, v] - A[:, parents[v]].mean(axis=2)) / size[:, None, None]
    S = np.einsum("kmi,kmj->mij", D, D)
    u = np.linalg.eigh(S)[1][:, :, -1]
    t = np.einsum("kmi,mi->km", D, u)
    flat = np.abs(t).max(axis=0) < DIRECTION_MIN
    u[flat] = vertex_normals(A.mean(axis=0), F)[v[flat]]
    direction = np.zeros((n, 3))
    reach = np.zeros(n)
    direction[v], reach[v] = u, np.abs(t).max(axis=0)
    return direction, reach


def nearest_crossings(
    surface: Surface, origin: np.ndarray, direction: np.ndarray, span: np.ndarray,
    samples: int = SAMPLES, bisections: int = 30,
) -> tuple[np.ndarray, np.ndarray]:
    """For each line ``origin_i + t direction_i`` (unit directions), ``|t| <= span_i``,
    the crossing with ``surface`` nearest ``t = 0``: ``(t (m,), found (m,))``.

    The generalized winding number (:meth:`.surface.Surface.winding_number`) is sampled
    at ``samples`` points on each side; on each side the change of inside (``> 1/2``)
    nearest the origin brackets the crossing, which is then found exactly: the first
    triangle the line meets from the bracket's near end within the bracket (a ray test).
    Where the bracket holds no triangle, the winding number changed across a hole or a
    gap between panels, which it closes smoothly: the crossing is that closing's,
    bisected ``bisections`` times. Of the two sides the nearer crossing is taken. Where
    the inside does not change within the span, ``found`` is false and ``t`` is 0. A
    crossing pair closer than one sample step (a part thinner than ``span / samples``)
    is not seen.
    """
    m = len(origin)
    grid = np.arange(samples + 1) / samples
    r = np.arange(m)
    best = np.full(m, np.inf)
    for side in (1.0, -1.0):
        T = side * span[:, None] * grid[None, :]  # (m, samples + 1), outwards from t = 0
        P = origin[:, None, :] + T[:, :, None] * direction[:, None, :]
        inside = surface.winding_number(P.reshape(-1, 3)).reshape(T.shape) > 0.5
        change = inside[:, 1:] != inside[:, :-1]
        k = np.argmax(change, axis=1)
        has = change[r, k]
        near, far = T[r, k], T[r, k + 1]
        hit = surface.first_hits(origin + near[:, None] * direction, side * direction,
                                 np.abs(far - near) * (1 + 1e-9))
        t = np.where(np.isfinite(hit), near + side * hit, np.nan)
        closing = has & ~np.isfinite(hit)
        if closing.any():
            t[closing] = _bisect_closing(surface, origin[closing], direction[closing],
                                         near[closing], far[closing], bisections)
        t = np.where(has, t, np.inf)
        best = np.where(np.abs(t) < np.abs(best), t, best)
    found = np.isfinite(best)
    return np.where(found, best, 0.0), found


def _bisect_closing(surface: Surface, origin: np.ndarray, direction: np.ndarray,
                    near: np.ndarray, far: np.ndarray, steps: int) -> np.ndarray:
    """Where the winding number crosses 1/2 between ``near`` and ``far`` on each line
    (bisection: the interval halves each step)."""
    lo, hi = near.copy(), far.copy()
    inside_lo = surface.winding_number(origin + lo[:, None] * direction) > 0.5
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        inside = surface.winding_number(origin + mid[:, None] * direction) > 0.5
        same = inside == inside_lo
        lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
    return 0.5 * (lo + hi)


def replay(
    model: SubdivisionModel,
    corners: np.ndarray,
    surface: Surface,
    fallback: np.ndarray,
    keep: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The family's construction on ``surface`` from the cube's ``corners (8, 3)``
    (in the order of ``model.corners``): ``(vertices (n, 3), placed (n,))``.

    Level by level, each vertex is cast from its parents' mean (as placed so far) along
    its direction to the crossing nearest that mean (:func:`nearest_crossings`). Where no
    crossing lies within the span, where the crossing is more than ``GUARD`` of the
    diagonal from ``fallback`` (the fit before the replay: a line through a hole), and
    at the vertices ``keep`` (the user's landmarks), the vertex keeps its ``fallback``
    place and ``placed`` is false; its children are cast from there.
    """
    X = np.array(fallback, dtype=np.float64)
    kept = np.zeros(len(X), dtype=bool)
    if keep is not None:
        kept[keep] = True
    placed = np.zeros(len(X), dtype=bool)
    c = model.corners[~kept[model.corners]]
    X[c], placed[c] = np.asarray(corners)[~kept[model.corners]], True
    size = surface.diagonal
    for level in model.levels:
        v = level.vertices
        origin = X[level.parents].mean(axis=1)
        u = model.direction[v]
        span = np.minimum(SPAN_FACTOR * model.reach[v] + SPAN_MIN, SPAN_MAX) * size
        t, found = nearest_crossings(surface, origin, u, span)
        cast = origin + t[:, None] * u
        ok = found & ~kept[v] & (np.linalg.norm(cast - X[v], axis=1) <= GUARD * size)
        X[v] = np.where(ok[:, None], cast, X[v])
        placed[v] = ok
    return X, placed
