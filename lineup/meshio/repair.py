"""Repair on the way in: weld, drop what carries no surface, orient -- and say so.

Meshes as other tools hand them over are rarely clean: an STL is a triangle soup
(three vertices per triangle, every component a single face), a decimator leaves
clusters of nearly coincident vertices and zero-area triangles, a per-panel export
has panels facing inwards. :func:`repair_mesh` is the one input stage that every
repairing use (fit, stylization) runs, in this order:

1. **weld**: vertices closer than ``tolerance_rel`` x the bounding-box diagonal are
   one vertex (exact duplicates by ``np.unique`` first, then a k-d tree's pairs within
   the tolerance, joined transitively: connected components). Each cluster keeps its
   *first* vertex (position and order of first appearance), so a mesh without
   coincident vertices comes back with its vertex array unchanged.
2. **drop faces**: *degenerate* -- a repeated vertex index (after welding) or an area
   at most :data:`~lineup.meshio.validation.ZERO_AREA_RELATIVE` x diagonal^2 --;
   *slivers* -- a triangle whose height over its longest edge (``2 A / l_max``) is
   below the weld tolerance: its apex lies within the distance at which two points
   count as one of the opposite edge, so at that resolution it is a segment, its
   normal is rounding noise --; *duplicates* -- the same vertex set as an earlier
   face, whichever its orientation (a double-sided pair keeps its first side).
3. **drop unreferenced vertices**, keeping the others' relative order.
4. **orient** every component consistently (a breadth-first walk over the faces
   across manifold edges: two faces sharing an edge must traverse it in opposite
   directions), then as a whole: **outward** where the component is closed (positive
   signed volume), else whichever orientation keeps the most faces as they came.

Tolerance: ``DEFAULT_TOLERANCE_REL = 1e-6`` of the diagonal is 4.5 micrometres on a
4.5 m car: about 30 x float32 rounding (2^-24 of a coordinate, ~3e-8 of the diagonal:
decimators and many exporters write float32) and a thousand times below the CAD
tessellation's chordal tolerance (1e-3), so it joins what a writer meant to be one
vertex and nothing a modeller drew apart. Measured on a twice-subdivided car
decimated 45-60 % with ``fast_simplification``: the corners of its zero-area
triangles lie 3e-13 to 3.7e-7 of the diagonal apart.

``keep_order=True`` is for meshes whose vertex order *is* the correspondence (the
members of a prototype set, a style used with ``fit: never``): nothing is changed,
the mesh comes back as it came and the report lists what a repair would have done
(``applied: false``). A mesh with no face left after the repair cannot be used
either way and is refused (``degenerate-faces``).
"""

from __future__ import annotations

import time

import numpy as np
from pydantic import BaseModel, Field

from ..errors import MeshError
from ..mesh import Mesh
from .validation import ZERO_AREA_RELATIVE

__all__ = ["DEFAULT_TOLERANCE_REL", "RepairReport", "repair_mesh", "repair_summary",
           "repair_with_map", "repair_with_maps"]

#: Weld tolerance as a fraction of the bounding-box diagonal (see the module docstring).
DEFAULT_TOLERANCE_REL = 1e-6

#: Rounds of :func:`flip_slivers` at most.
SLIVER_ROUNDS = 4


class RepairReport(BaseModel):
    """What the input stage did to a mesh (or, with ``applied`` false, would do)."""

    applied: bool = Field(description="True: the counts were repaired; false: the mesh "
                          "was kept as it came (vertex order matters) and the counts are "
                          "the problems found.")
    tolerance: float = Field(description="Weld distance, in the mesh's units.")
    tolerance_relative: float = Field(description="Weld distance / bounding-box diagonal.")
    vertices_before: int
    vertices_after: int
    faces_before: int
    faces_after: int
    welded_vertices: int = Field(description="Vertices joined into another one.")
    degenerate_faces: int = Field(description="Faces with a repeated vertex or zero area.")
    sliver_faces: int = Field(description="Faces whose height is below the weld tolerance.")
    sliver_edge_flips: int = Field(
        0, description="Of those, how many were resolved by flipping their longest edge "
        "with the neighbour across it (the same surface, no face dropped); the others "
        "were dropped.")
    dropped_sliver_faces: int = Field(0, description="Slivers dropped (no flip resolved "
                                      "them).")
    duplicate_faces: int = Field(description="Faces repeating an earlier face's vertices.")
    unreferenced_vertices: int = Field(description="Vertices no face uses.")
    flipped_faces: int = Field(description="Faces turned to orient their component.")
    components_before: int
    components_after: int
    watertight_before: bool
    watertight_after: bool
    seconds: float = 0.0
    summary: str = ""

    @property
    def changed(self) -> bool:
        """Whether the repair changes (or would change) anything."""
        return any((self.welded_vertices, self.degenerate_faces, self.sliver_faces,
                    self.duplicate_faces, self.unreferenced_vertices, self.flipped_faces))


# --------------------------------------------------------------------------- steps


def weld_map(V: np.ndarray, tol: float) -> np.ndarray:
    """``(n,)`` new index of every vertex: clusters of points within ``tol`` (joined
    transitively) get one index, numbered in order of their first vertex."""
    from scipy.sparse import coo_matrix  # lazy: scipy.sparse, only when repairing
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(V)
    # exact duplicates first (an STL soup: 6 copies of each vertex), then the k-d tree
    # over the distinct points only
    uniq, first, inverse = np.unique(V, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    label = np.arange(len(uniq))
    if tol > 0 and len(uniq) > 1:
        pairs = cKDTree(uniq).query_pairs(tol, output_type="ndarray")
        if len(pairs):
            m = len(uniq)
            adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
            _, label = connected_components(adj, directed=False)
    cluster = label[inverse]  # cluster of every original vertex
    # number clusters by their first vertex: np.minimum.at of original indices
    k = int(cluster.max()) + 1
    lowest = np.full(k, n, dtype=np.int64)
    np.minimum.at(lowest, cluster, np.arange(n))
    rank = np.empty(k, dtype=np.int64)
    rank[np.argsort(lowest, kind="stable")] = np.arange(k)
    del first
    return rank[cluster]


def representatives(new_index: np.ndarray) -> np.ndarray:
    """The first original vertex of every new index (``(k,)``)."""
    k = int(new_index.max()) + 1
    rep = np.full(k, len(new_index), dtype=np.int64)
    np.minimum.at(rep, new_index, np.arange(len(new_index)))
    return rep


def face_geometry(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Areas and longest edge lengths of the faces."""
    a, b, c = (V[F[:, i]] for i in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    longest = np.sqrt(np.max(np.stack([((b - a) ** 2).sum(1), ((c - b) ** 2).sum(1),
                                       ((a - c) ** 2).sum(1)]), axis=0))
    return area, longest


def classify_faces(V: np.ndarray, F: np.ndarray, tol: float, diag: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Masks ``(degenerate, sliver, duplicate)``, disjoint, in that order of priority."""
    repeated = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    area, longest = face_geometry(V, F)
    degenerate = repeated | (area <= ZERO_AREA_RELATIVE * diag * diag)
    sliver = ~degenerate & (2.0 * area < tol * longest)
    keep = ~(degenerate | sliver)
    duplicate = np.zeros(len(F), dtype=bool)
    idx = np.flatnonzero(keep)
    if len(idx) > 1:
        s = np.sort(F[idx], axis=1)
        order = np.lexsort(s.T[::-1])  # stable: equal rows keep their original order
        rows = s[order]
        same = np.all(rows[1:] == rows[:-1], axis=1)
        duplicate[idx[order[1:][same]]] = True
    return degenerate, sliver, duplicate


def edge_keys(F: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Undirected key of every face's three edges ``(3m,)`` (face-major: edge ``j`` of
    face ``i`` at ``3 i + j``, from corner ``j`` to ``j + 1``) and whether it runs from
    the lower to the higher index."""
    a = F.reshape(-1)
    b = F[:, [1, 2, 0]].reshape(-1)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    return lo.astype(np.int64) * np.int64(max(n, 1)) + hi, a < b


def topology(F: np.ndarray, n: int) -> tuple[int, bool]:
    """``(components, watertight)`` as :func:`lineup.meshio.report` counts them:
    components of the vertex graph over used vertices; watertight = every edge in
    exactly two faces."""
    from scipy.sparse import coo_matrix  # lazy: scipy.sparse, only when repairing
    from scipy.sparse.csgraph import connected_components

    if len(F) == 0:
        return 0, False
    a, b = F.reshape(-1), F[:, [1, 2, 0]].reshape(-1)
    adj = coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
    _, labels = connected_components(adj, directed=False)
    used = np.zeros(n, dtype=bool)
    used[a] = True
    keys, _ = edge_keys(F, n)
    _, counts = np.unique(keys, return_counts=True)
    return len(np.unique(labels[used])), bool((counts == 2).all())


def orient(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, int]:
    """Faces oriented consistently per component, outward where it is closed; and how
    many faces were flipped (see the module docstring).

    One breadth-first walk over the face graph (manifold edges only) from a virtual
    root joined to the first face of every component; a face must flip relative to
    its parent when both traverse their shared edge the same way, and the parities to
    the root are summed by pointer jumping (``log2(depth)`` vectorized rounds).
    """
    from scipy.sparse import coo_matrix  # lazy: scipy.sparse, only when repairing
    from scipy.sparse.csgraph import breadth_first_order, connected_components

    m = len(F)
    keys, forward = edge_keys(F, len(V))
    order = np.argsort(keys, kind="stable")
    sk = keys[order]
    starts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    counts = np.diff(np.r_[starts, len(sk)])
    # manifold edges: exactly two face-edges; they agree when they run opposite ways
    two = starts[counts == 2]
    e1, e2 = order[two], order[two + 1]
    f1, f2 = e1 // 3, e2 // 3
    same_dir = forward[e1] == forward[e2]  # inconsistent pair: one of them must flip
    ok = f1 != f2
    f1, f2, same_dir = f1[ok], f2[ok], same_dir[ok]
    # one entry per face pair (two faces may share two edges): the first edge decides
    lo, hi = np.minimum(f1, f2), np.maximum(f1, f2)
    _, first = np.unique(lo * np.int64(m) + hi, return_index=True)
    lo, hi, w = lo[first], hi[first], same_dir[first].astype(np.int8) + 1  # 1 keep, 2 flip
    graph = coo_matrix((np.r_[w, w], (np.r_[lo, hi], np.r_[hi, lo])), shape=(m, m)).tocsr()
    n_comp, comp = connected_components(graph, directed=False)
    roots = np.full(n_comp, m, dtype=np.int64)
    np.minimum.at(roots, comp, np.arange(m))
    big = coo_matrix(
        (np.r_[w, w, np.ones(2 * n_comp, np.int8)],
         (np.r_[lo, hi, np.full(n_comp, m), roots], np.r_[hi, lo, roots, np.full(n_comp, m)])),
        shape=(m + 1, m + 1)).tocsr()
    _, pred = breadth_first_order(big, m, directed=False, return_predecessors=True)
    parent = pred.astype(np.int64)
    parent[m] = m
    parity = np.zeros(m + 1, dtype=bool)  # flip relative to `parent` (then its root)
    parity[:m] = np.asarray(big[np.arange(m), parent[:m]]).reshape(-1) == 2
    while (parent != m).any():
        parity = parity ^ parity[parent]
        parent = parent[parent]
    flip = parity[:m].copy()
    # per component: outward if closed, else the orientation that flips fewest faces
    vol = _signed_volume_terms(V, F)
    vol = np.where(flip, -vol, vol)
    comp_vol = np.bincount(comp, weights=vol, minlength=n_comp)
    closed = _closed_components(keys, comp, n_comp)
    n_flip = np.bincount(comp, weights=flip.astype(float), minlength=n_comp)
    size = np.bincount(comp, minlength=n_comp)
    invert = np.where(closed, comp_vol < 0, n_flip > size - n_flip)
    flip ^= invert[comp]
    out = F.copy()
    out[flip] = out[flip][:, [0, 2, 1]]
    return out, int(flip.sum())


def flip_slivers(V: np.ndarray, F: np.ndarray, sliver: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Resolve slivers by flipping their longest edge: ``(faces, resolved mask)``.

    A sliver ``(u, v, w)`` whose apex ``w`` lies (within the weld tolerance) on its
    longest edge ``u v`` and the neighbour ``(v, u, d)`` across that edge together are
    the neighbour's triangle split at ``w``: they become ``(w, u, d)`` and
    ``(v, w, d)``, the same surface without the sliver and without the crack that
    dropping it would open. Only where the edge has exactly that one neighbour, the
    neighbour is no sliver and no other sliver claims it (consistent orientation is
    assumed: :func:`orient` runs first); the other slivers are dropped by the caller.
    """
    F = F.copy()
    resolved = np.zeros(len(F), dtype=bool)
    S = np.flatnonzero(sliver)
    if len(S) == 0:
        return F, resolved
    n = np.int64(len(V))
    a, b = F.reshape(-1).astype(np.int64), F[:, [1, 2, 0]].reshape(-1).astype(np.int64)
    dkeys = a * n + b  # directed edge j of face i at 3 i + j
    order = np.argsort(dkeys, kind="stable")
    sorted_keys = dkeys[order]
    T = F[S]
    ln = np.stack([((V[T[:, (j + 1) % 3]] - V[T[:, j]]) ** 2).sum(1) for j in range(3)], 1)
    j = ln.argmax(axis=1)
    rows = np.arange(len(S))
    u, v, w = T[rows, j], T[rows, (j + 1) % 3], T[rows, (j + 2) % 3]
    want = v.astype(np.int64) * n + u  # the neighbour traverses v -> u
    lo = np.searchsorted(sorted_keys, want, side="left")
    hi = np.searchsorted(sorted_keys, want, side="right")
    ok = hi - lo == 1
    nb = np.where(ok, order[np.minimum(lo, len(order) - 1)] // 3, -1)
    ok &= nb >= 0
    ok[ok] &= ~sliver[nb[ok]]
    # a neighbour claimed by two slivers: neither is flipped
    claimed, counts = np.unique(nb[ok], return_counts=True)
    ok[ok] &= np.isin(nb[ok], claimed[counts == 1])
    s_ok, nb_ok, u, v, w = S[ok], nb[ok], u[ok], v[ok], w[ok]
    G = F[nb_ok]
    d = G.sum(axis=1) - u - v  # the neighbour's third corner
    F[s_ok] = np.stack([w, u, d], axis=1)
    F[nb_ok] = np.stack([v, w, d], axis=1)
    resolved[s_ok] = True
    return F, resolved


def _signed_volume_terms(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Each face's signed tetrahedron volume against the mesh's centroid (x 6)."""
    c = V[F.reshape(-1)].mean(axis=0) if len(F) else np.zeros(3)
    a, b, d = (V[F[:, i]] - c for i in range(3))
    return np.einsum("ij,ij->i", a, np.cross(b, d))


def _closed_components(keys: np.ndarray, comp: np.ndarray, n_comp: int) -> np.ndarray:
    """Whether every edge of each face component lies in exactly two faces."""
    _, inv, counts = np.unique(keys, return_inverse=True, return_counts=True)
    bad_edge = counts[inv.reshape(-1)] != 2
    bad = np.bincount(comp, weights=bad_edge.reshape(-1, 3).any(axis=1).astype(float),
                      minlength=n_comp)
    return bad == 0


# --------------------------------------------------------------------------- the stage


def repair_mesh(
    mesh: Mesh, *, keep_order: bool = False, tolerance_rel: float = DEFAULT_TOLERANCE_REL,
) -> tuple[Mesh, RepairReport]:
    """The input stage: ``(repaired mesh, report)``; see the module docstring.

    With ``keep_order`` the mesh is returned unchanged (the very object) and the report
    (``applied: false``) counts what a repair would change; so is a mesh with nothing to
    repair. The repaired mesh keeps the name and metadata, with the report under
    ``metadata["repair"]``.

    Raises
    ------
    MeshError
        ``non-finite-vertices`` (NaN / inf coordinates), ``degenerate-faces`` (zero
        extent, or no face with area left): what no repair can mend.
    """
    out, report, _ = repair_with_map(mesh, keep_order=keep_order, tolerance_rel=tolerance_rel)
    return out, report


def repair_with_map(
    mesh: Mesh, *, keep_order: bool = False, tolerance_rel: float = DEFAULT_TOLERANCE_REL,
) -> tuple[Mesh, RepairReport, np.ndarray]:
    """:func:`repair_mesh` and the vertex map ``(n,)``: the repaired index of every input
    vertex (-1 for an unreferenced one), so that a result computed on the repaired mesh
    can be carried back onto the input's own vertices (``V_in[k] = V_rep[map[k]]``).
    With ``keep_order`` (or nothing to repair) the map is the identity."""
    out, report, vmap, _ = repair_with_maps(mesh, keep_order=keep_order,
                                            tolerance_rel=tolerance_rel)
    return out, report, vmap


def repair_with_maps(
    mesh: Mesh, *, keep_order: bool = False, tolerance_rel: float = DEFAULT_TOLERANCE_REL,
) -> tuple[Mesh, RepairReport, np.ndarray, np.ndarray]:
    """:func:`repair_with_map` and the face map ``(m',)``: the input face each repaired
    face came from (in order; faces are dropped, never reordered), so that per-face
    labels (the body a face belongs to) follow the repair."""
    t0 = time.perf_counter()
    V0, F0 = mesh.vertices, mesh.faces
    if not np.isfinite(V0).all():
        raise MeshError("the mesh has NaN or infinite coordinates: no repair can place "
                        "those vertices; export the model again", code="non-finite-vertices")
    n0, m0 = len(V0), len(F0)
    diag = float(np.linalg.norm(V0.max(axis=0) - V0.min(axis=0))) if n0 else 0.0
    if diag == 0.0 or m0 == 0:
        raise MeshError("the mesh has no extent or no faces: there is no surface to use",
                        code="degenerate-faces")
    tol = tolerance_rel * diag
    comps0, tight0 = topology(F0, n0)

    # 1. weld
    new = weld_map(V0, tol)
    rep = representatives(new)
    V1, F1 = V0[rep], new[F0]
    welded = n0 - len(V1)
    # 2. drop faces (slivers: after orienting, flipped away where they can be)
    degenerate, sliver, duplicate = classify_faces(V1, F1, tol, diag)
    keep = ~(degenerate | duplicate)
    if not (keep & ~sliver).any():
        raise MeshError(
            f"all {m0} faces are degenerate (zero area, collinear corners or repeated "
            "vertices): there is no surface left to use; check the export settings "
            "(units, precision) of the tool that wrote the file",
            code="degenerate-faces", count=m0,
        )
    F2, sl2 = F1[keep], sliver[keep]
    # 3. orient, then the slivers
    F2, flipped = orient(V1, F2)
    # rounds over the slivers found, while they resolve (a flip can free a sliver whose
    # neighbour was one); the faces a flip makes are kept as they are (re-testing them
    # made more slivers than it resolved on a decimated car: measured)
    n_resolved = 0
    for _ in range(SLIVER_ROUNDS):
        F2, done = flip_slivers(V1, F2, sl2)
        n_resolved += int(done.sum())
        sl2 &= ~done
        if not done.any() or not sl2.any():
            break
    F2 = F2[~sl2]
    # 4. unreferenced vertices
    used = np.zeros(len(V1), dtype=bool)
    used[F2.reshape(-1)] = True
    remap = np.cumsum(used) - 1
    V3, F4 = V1[used], remap[F2]
    comps1, tight1 = topology(F4, len(V3))

    report = RepairReport(
        applied=not keep_order, tolerance=tol, tolerance_relative=tolerance_rel,
        vertices_before=n0, vertices_after=len(V3), faces_before=m0, faces_after=len(F4),
        welded_vertices=welded, degenerate_faces=int(degenerate.sum()),
        sliver_faces=int(sliver.sum()), sliver_edge_flips=n_resolved,
        dropped_sliver_faces=int(sl2.sum()),
        duplicate_faces=int(duplicate.sum()),
        unreferenced_vertices=int((~used).sum()), flipped_faces=flipped,
        components_before=comps0, components_after=comps1,
        watertight_before=tight0, watertight_after=tight1,
        seconds=round(time.perf_counter() - t0, 4),
    )
    report.summary = repair_summary(report)
    if keep_order or not report.changed:
        return mesh, report, np.arange(n0), np.arange(m0)
    out = Mesh(V3, F4, mesh.name, {**mesh.metadata, "repair": report.model_dump()})
    vmap = np.where(used[new], remap[new], -1)
    return out, report, vmap, np.flatnonzero(keep)[~sl2]


def repair_summary(r: RepairReport) -> str:
    """One line for people: what was (or would be) done, with counts."""
    acts = []
    if r.welded_vertices:
        acts.append(f"welded {r.welded_vertices} coincident vertices")
    dropped = [f"{n} {what}" for n, what in ((r.degenerate_faces, "degenerate"),
                                              (r.dropped_sliver_faces, "sliver"),
                                              (r.duplicate_faces, "duplicate")) if n]
    if dropped:
        acts.append("dropped " + ", ".join(dropped) + " faces")
    if r.sliver_edge_flips:
        acts.append(f"flipped the long edge of {r.sliver_edge_flips} slivers")
    if r.unreferenced_vertices:
        acts.append(f"dropped {r.unreferenced_vertices} unreferenced vertices")
    if r.flipped_faces:
        acts.append(f"flipped {r.flipped_faces} faces")
    shape = (f"{r.vertices_before} -> {r.vertices_after} vertices, {r.faces_before} -> "
             f"{r.faces_after} faces, {r.components_before} -> {r.components_after} "
             f"components, watertight {str(r.watertight_before).lower()} -> "
             f"{str(r.watertight_after).lower()}")
    if not acts:
        return (f"nothing to repair ({r.vertices_before} vertices, {r.faces_before} faces, "
                f"{r.components_before} components, watertight "
                f"{str(r.watertight_before).lower()})")
    if r.applied:
        return "repaired: " + "; ".join(acts) + f" ({shape})"
    return ("as read, not repaired: the repair would have " + "; ".join(acts)
            + f" ({shape}); kept as is where vertex order is the correspondence, "
            "repaired where the mesh is fitted or stylized")
