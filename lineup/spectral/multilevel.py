"""Coarse levels: large families mixed on a coarse mesh of their surface, prolongated.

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
Detection reads every face (~0.5 s at 1.56M vertices), so with a basis cache the
detected level is stored by connectivity and read back, memory-mapped, by every later
process (:func:`coarse_level`).

A band that reaches the top (the style band ``[100, null]``) runs on the same kind of
level for its *head* only: ``E W C = t V + E_k0 (W_k0 - t) C_k0`` needs the modes below
``k0`` alone, which the level resolves, and the high band ``t (V - P(low))`` keeps every
fine detail exactly (:func:`lift`: the derivation). No fine-level eigensolve at all.

Any other large mesh gets a *decimated* level (:func:`decimated_level`): one member
decimated to about the same size (:mod:`.decimation`), a restriction ``R`` (each coarse
vertex's closest point on the fine surface, barycentric in a fine triangle) that gives
every member of the family its own coarse mesh ``R V`` on the same faces, and a
prolongation ``P`` (each fine vertex's closest point on the coarse surface,
barycentric in a coarse triangle). The level depends on the geometry it was built
from, so it is stored in the basis cache by connectivity: every process of a family
restricts to the same coarse mesh and reads the same cached coarse bases.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ..mesh import Mesh
from . import decimation

if TYPE_CHECKING:  # annotations only; scipy is imported where it is used
    import scipy.sparse as sp

    from .cache import BasisCache

#: The coarse level must have at least this many vertices per mode of the bands' top
#: (2: the paper's 3000 on the 6k-vertex base of the built-in cars; docs/spectral.md
#: measures how much the result moves between that level and the next finer one).
COARSE_MIN_MODES_RATIO = 2
#: Meshes above this size are mixed on a detected coarse level: above the dense
#: solver's limit (20000) the exact route is out of reach, and the fine-level fast route
#: already costs 12-16 s at 24k vertices (rational filter, 22 ms per solve) against
#: ~2 s on the 6k base.
MULTILEVEL_MIN_N = 20_000
#: Part of a decimated level's cache key: a change to the decimation or to the transfer
#: matrices must never read a level stored by an older construction.
LEVEL_VERSION = 1
#: Part of a stored subdivision level's key (:func:`coarse_level`): a change to the
#: detection or to how ``P`` is composed must never read a level stored by older code.
SUBDIVISION_VERSION = 1
#: Decimated levels kept per process (the prolongation of a 1.56M-vertex mesh is ~56 MB).
LEVEL_MEMO_SIZE = 4
#: A decimated level has at least the vertices of the paper's style band (modes below
#: 3000, at the ratio of 2), and its size is a multiple of a step: one level per
#: family then serves every band-limited mix up to it -- a preview's band moves
#: included, which must never ask for a level nobody prepared (409).
DECIMATED_MIN_VERTICES = 6000
DECIMATED_STEP = 2000


def band_top(weights: object, n_modes: int) -> int | None:
    """The highest mode index the bands keep, or ``None`` if one reaches the top.

    Band-limited weights (both bands with finite upper ends, no explicit arrays with a
    non-zero tail) are a smooth mix, computed wholly on a coarse level; a band to the
    top keeps the fine mesh's own detail, and only its head comes from the level
    (:func:`head_top`, :func:`lift`).
    """
    wc, ws = weights.content(n_modes), weights.style(n_modes)  # type: ignore[attr-defined]
    if wc.tail != 0.0 or ws.tail != 0.0:
        return None
    return max(wc.k, ws.k)


def head_top(weights: object, n_modes: int) -> int:
    """The modes the bands' heads need: ``max(k_content, k_style)`` of the resolved
    weights (:class:`~lineup.spectral.weights.Resolved`). For band-limited weights it
    is :func:`band_top`; for a band to the top, its lower edge (+ half the ramp) -- the
    only modes a mix of it reads (high-pass = ``V`` - low-pass)."""
    wc, ws = weights.content(n_modes), weights.style(n_modes)  # type: ignore[attr-defined]
    return max(wc.k, ws.k)


def tails(weights: object, n_modes: int) -> tuple[float, float]:
    """``(content tail, style tail)``: the constant weight of each band above its head
    (the gain of a band to the top, else 0)."""
    wc, ws = weights.content(n_modes), weights.style(n_modes)  # type: ignore[attr-defined]
    return float(wc.tail), float(ws.tail)


def wants_level(mesh: Mesh, weights: object, n_modes: int) -> bool:
    """Whether a mix of ``mesh`` with ``weights`` runs on a coarse level at all: every
    mix of a large mesh does -- a band-limited one wholly, a band to the top for its
    head (:func:`lift`); :func:`level_for` says which level."""
    return mesh.n_vertices > MULTILEVEL_MIN_N


def level_for(mesh: Mesh, weights: object, n_modes: int,
              cache: BasisCache | None = None, *, build: bool = True) -> Level | None:
    """The coarse level a large mix runs on, or ``None`` (mix as is).

    The level of the modes the bands' heads need (:func:`head_top`: a band-limited
    mix's top, a band to the top's lower edge). A detected midpoint-subdivision
    hierarchy first (:func:`coarse_level`: exact injection, no geometry involved); any
    other mesh -- or a hierarchy whose coarsest level is still above
    ``MULTILEVEL_MIN_N`` -- gets a decimated level (:func:`decimated_level`), read from /
    stored in ``cache`` so that every process mixing the family uses the same one.
    ``build=False`` only reads a stored (or memoised) decimated level and returns
    ``None`` where none is (the API's preview: no decimation inside a request).
    """
    if not wants_level(mesh, weights, n_modes):
        return None
    return level_for_top(mesh, head_top(weights, n_modes), cache, build=build)


def lift(level: Level, coarse_mix: np.ndarray,
         terms: list[tuple[float, np.ndarray, np.ndarray]]) -> np.ndarray:
    """The fine mix from the level's: ``P (X_c - sum t_i R V_i) + sum t_i V_i``.

    ``terms`` are ``(tail t_i, fine V_i, coarse R V_i)`` of the content and the style.
    Why it is right, for a band to the top (the paper's Eq. 12, ``V_mix = E_c W_c C_c +
    E_s W_s C_s``, with a ``W`` that stays ``t`` above its head of ``k0`` modes, e.g. the
    style band ``[100, null]``; ../shared/papers/spectral-lineups.txt Sec. 3.2, and
    Sec. 2.5 for Eq. 10-11): with ``E`` the fine M-orthonormal basis, the full
    reconstruction ``E E^T M V = V`` (Eq. 10-11 on the whole spectrum) gives

        E W C = t V + E_k0 (W_k0 - t) E_k0^T M V,

    so the band to the top needs only the *low* modes ``E_k0``, and nothing of the
    fine spectrum above them. Those are smooth at the mesh scale (k0 = 100 of a
    389k-vertex car), so the level resolves them: ``E_k0 (W_k0 - t) E_k0^T M V ~
    P E^c_k0 (W_k0 - t) E^c_k0^T M^c R V`` with the level's own basis ``E^c``, its
    prolongation ``P`` and restriction ``R``. The level's mix of the restricted meshes
    is ``X_c = sum_i (t_i R V_i + E^c (W_i - t_i) C^c_i)``, hence the formula: the high
    band ``t (V - P(low))`` keeps *every* fine detail exactly -- also what the level
    cannot represent, ``V - P R V``, which is high-frequency by construction. The only
    approximation is the low band's (the level's modes for the fine ones, and ``P``'s
    interpolation of them); a band-limited mix (all ``t_i = 0``) is ``P X_c``, as
    before. Checks: mixing a mesh with itself with complementary bands gives ``X_c =
    R V`` and so ``V`` back exactly; ``W = t`` everywhere (head empty) gives ``t V``.
    """
    live = [(t, V, Vl) for t, V, Vl in terms if t != 0.0]
    if not live:
        return level.prolongate(coarse_mix)
    low = np.array(coarse_mix, dtype=np.float64, copy=True)
    for t, _, Vl in live:
        low -= t * np.asarray(Vl)
    out = level.prolongate(low)
    for t, V, _ in live:
        out += t * np.asarray(V)
    return out


def lift_summary(level: Level, weights: object, n_modes: int) -> dict[str, Any]:
    """``level.summary()``, and for a band to the top why only its head ran there:
    ``band_to_top = {"low_modes": k0, "tails": {"content": t_c, "style": t_s},
    "high": "fine"}`` (the modes from ``k0`` up are the fine mesh's own, exact)."""
    out = level.summary()
    tc, ts = tails(weights, n_modes)
    if tc != 0.0 or ts != 0.0:
        out["band_to_top"] = {"low_modes": head_top(weights, n_modes),
                              "tails": {"content": tc, "style": ts}, "high": "fine"}
    return out


def level_for_top(mesh: Mesh, top: int, cache: BasisCache | None = None, *,
                  build: bool = True) -> Level | None:
    """:func:`level_for` of bands whose highest kept mode is ``top`` (a basis job's
    ``band_top``: the level a preview of such bands restricts to); ``None`` for a mesh
    of at most ``MULTILEVEL_MIN_N`` vertices."""
    import scipy.sparse as sp  # lazy: a cached basis's line-up never needs scipy

    if mesh.n_vertices <= MULTILEVEL_MIN_N:
        return None
    min_vertices = COARSE_MIN_MODES_RATIO * top
    found = coarse_level(mesh, min_vertices, cache)
    if found is not None and found.coarse.n_vertices <= MULTILEVEL_MIN_N:
        return found
    base = found.coarse if found is not None else mesh
    dec = decimated_level(base, decimated_min_vertices(top), cache=cache, build=build)
    if dec is None:
        return found if build else None
    if found is None:
        return dec
    # a subdivision of a large non-nested mesh: decimate its coarsest detected level;
    # the injection R_sub picks the first n_sub vertices, so R = [R_dec, 0]
    assert dec.R is not None
    R = sp.csr_matrix((dec.R.data, dec.R.indices, dec.R.indptr),
                      shape=(dec.coarse.n_vertices, mesh.n_vertices))
    return Level(dec.coarse, (found.P @ dec.P).tocsr(), found.levels + 1, R=R,
                 kind="decimated", error=dec.error)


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
    import scipy.sparse as sp  # lazy: a cached basis's line-up never needs scipy

    e = edges.shape[0]
    rows = np.concatenate([np.arange(n_coarse), np.repeat(np.arange(n_coarse, n_coarse + e), 2)])
    cols = np.concatenate([np.arange(n_coarse), edges.ravel()])
    vals = np.concatenate([np.ones(n_coarse), np.full(2 * e, 0.5)])
    return sp.csr_matrix((vals, (rows, cols)), shape=(n_coarse + e, n_coarse))


LevelKind = Literal["subdivision", "decimated"]


def prolongate(P: Any, X: np.ndarray) -> np.ndarray:
    """``P @ X`` for a sparse ``P`` and an ``(n, 3)`` ``X``, C-ordered out.

    ``X`` goes in Fortran order: scipy then runs one sparse mat-vec per column, 3.6x
    faster than its row-interleaved multi-vector kernel on C-ordered rows (24 against
    88 ms for the 1.56M x 6k prolongation; a preview pays it per request).
    """
    return np.ascontiguousarray(P @ np.asfortranarray(X))


@dataclass(frozen=True, eq=False)
class Level:
    """A coarse level of a fine mesh: ``fine.vertices ~ P @ coarse.vertices``.

    Attributes
    ----------
    coarse
        The coarse mesh (positions of the member the level was built from).
    P
        Prolongation ``(n_fine, n_coarse)``, rows sum to 1 (P1 interpolation).
    levels
        How many levels up the coarse mesh is.
    R
        Restriction ``(n_coarse, n_fine)``, rows sum to 1: a family member's coarse
        positions are ``R @ V_member``. ``None``: the injection of the first
        ``n_coarse`` vertices (a subdivision hierarchy; restricted by slicing, so
        that route's results stay bit-identical).
    kind
        ``"subdivision"`` (detected hierarchy) or ``"decimated"``.
    error
        For a decimated level: how far the prolongated coarse surface is from the
        fine one it was built from, ``{"max", "rms"}`` of ``|P V_coarse - V_fine|``
        relative to the fine bbox diagonal (0 for an exact subdivision of flat
        triangles; ``None``: not measured).
    """

    coarse: Mesh
    P: sp.csr_matrix
    levels: int
    R: sp.csr_matrix | None = None
    kind: LevelKind = "subdivision"
    error: dict[str, float] | None = None

    def prolongate(self, X: np.ndarray) -> np.ndarray:
        return prolongate(self.P, X)

    def restrict(self, fine: Mesh, name: str | None = None) -> Mesh:
        """``fine``'s positions on the coarse connectivity: ``R @ V`` (the injection
        ``V[:n]`` for a subdivision)."""
        if self.R is None:
            n = self.coarse.n_vertices
            return Mesh(fine.vertices[:n], self.coarse.faces, name or fine.name)
        return Mesh(np.asarray(self.R @ fine.vertices), self.coarse.faces, name or fine.name)

    def summary(self) -> dict[str, Any]:
        """What a mix reports as ``info["level"]`` / a member's ``extras["level"]``."""
        out: dict[str, Any] = {"vertices": self.coarse.n_vertices, "levels_up": self.levels,
                               "kind": self.kind}
        if self.error is not None:
            out["error"] = dict(self.error)
        return out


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


def subdivision_layout(faces: np.ndarray, max_levels: int = 8) -> list[int]:
    """Vertex counts of the coarser meshes :func:`coarsen` would undo, finest first,
    read off the face layout alone: each group of four faces in ``(a, ab, ca), (ab, b,
    bc), (ca, bc, c), (ab, bc, ca)`` order with the midpoints numbered after the
    corners. Without :func:`coarsen`'s edge check (one ``np.unique`` of the edges per
    level, ~1 s at 1.56M vertices) it is a few integer comparisons per face (~30 ms
    at 3.1M faces), cheap enough for every upload: what an estimate needs to know
    before any job has run -- whether a large family has a subdivision level of its
    own (nothing to decimate) -- and a necessary condition of :func:`coarse_level`."""
    F = np.asarray(faces, dtype=np.int64)
    out: list[int] = []
    while F.shape[0] and F.shape[0] % 4 == 0 and len(out) < max_levels:
        g = F.reshape(-1, 4, 3)
        ab, ca, bc = g[:, 0, 1], g[:, 0, 2], g[:, 1, 2]
        ok = ((g[:, 1, 0] == ab) & (g[:, 2, 0] == ca) & (g[:, 2, 1] == bc)
              & (g[:, 3, 0] == ab) & (g[:, 3, 1] == bc) & (g[:, 3, 2] == ca))
        if not ok.all():
            break
        coarse = np.stack([g[:, 0, 0], g[:, 1, 1], g[:, 2, 2]], axis=1)
        n = int(coarse.max()) + 1
        if min(int(ab.min()), int(bc.min()), int(ca.min())) < n:
            break
        out.append(n)
        F = coarse
    return out


#: Detected hierarchies kept per process, by the fine mesh's topology id: every level
#: found, with its composed prolongation (the coarse positions are the first such
#: mesh's; every user restricts its own mesh). Detection reads every face (~1 s at
#: 1.56M vertices), and a preview asks again for each band edge it moves. Two: a
#: 1.56M-vertex hierarchy's prolongations are ~150 MB.
_HIERARCHIES: OrderedDict[str, list[Level]] = OrderedDict()
_HIERARCHY_MEMO_SIZE = 2


def _hierarchy(mesh: Mesh) -> list[Level]:
    """Every detected level of ``mesh``, finest first (memoised by topology id)."""
    with _MEMO_LOCK:
        levels = _HIERARCHIES.get(mesh.topology_id)
        if levels is not None:
            _HIERARCHIES.move_to_end(mesh.topology_id)
            return levels
    levels = []
    current = mesh
    while (lvl := coarsen(current)) is not None:
        if levels:
            lvl = Level(lvl.coarse, (levels[-1].P @ lvl.P).tocsr(), levels[-1].levels + 1)
        levels.append(lvl)
        current = lvl.coarse
    with _MEMO_LOCK:
        _HIERARCHIES[mesh.topology_id] = levels
        while len(_HIERARCHIES) > _HIERARCHY_MEMO_SIZE:
            _HIERARCHIES.popitem(last=False)
    return levels


def _detected_level(mesh: Mesh, min_vertices: int) -> Level | None:
    fit = [lvl for lvl in _hierarchy(mesh) if lvl.coarse.n_vertices >= min_vertices]
    return fit[-1] if fit else None


def coarse_level(mesh: Mesh, min_vertices: int, cache: BasisCache | None = None
                 ) -> Level | None:
    """The coarsest detected level with ``>= min_vertices`` vertices (``None``: none).

    Detection reads every face (:func:`coarsen`: an ``np.unique`` of the edges per
    level, the composed ``P``; ~0.5 s at 1.56M vertices), so with a ``cache`` the
    answer is stored by connectivity the first time a process detects it and read back
    by every later one (:func:`stored_subdivision_level`): the family's hierarchy (its
    levels' vertex counts, a small record) and the chosen level (its coarse faces and
    ``P``'s csr arrays, memory-mapped where the store is local). The level is a
    function of the connectivity alone -- the coarse positions are the mesh's own
    first vertices (injection) -- so a stored level is bit for bit the one detection
    builds (tested). A process that has detected the hierarchy already uses its own.
    """
    with _MEMO_LOCK:
        detected = mesh.topology_id in _HIERARCHIES
    if cache is None or detected:
        return _detected_level(mesh, min_vertices)
    counts = _stored_hierarchy(mesh, cache)
    if counts is not None:
        fit = [c for c in counts if c >= min_vertices]
        if not fit:
            return None
        level = stored_subdivision_level(mesh, fit[-1], cache)
        if level is not None:
            return level
    level = _detected_level(mesh, min_vertices)
    _store_subdivision(mesh, level, cache)
    return level


def hierarchy_name(topology_id: str) -> str:
    """The stored name of a family's detected hierarchy (:meth:`BasisCache.put_meta`:
    ``{"vertices": [...]}``, each level's vertex count, finest first; empty: the
    connectivity is no subdivision)."""
    return f"hierarchy-{topology_id}-s{SUBDIVISION_VERSION}"


def subdivision_level_name(topology_id: str, n_coarse: int) -> str:
    """The stored name of a family's detected level of ``n_coarse`` vertices
    (:meth:`BasisCache.put_mapped`)."""
    return f"sublevel-{topology_id}-n{int(n_coarse)}-s{SUBDIVISION_VERSION}"


def _stored_hierarchy(mesh: Mesh, cache: BasisCache) -> list[int] | None:
    record = cache.get_meta(hierarchy_name(mesh.topology_id))
    try:
        return None if record is None else [int(c) for c in record["vertices"]]
    except (KeyError, TypeError, ValueError):
        return None


def _store_subdivision(mesh: Mesh, level: Level | None, cache: BasisCache) -> None:
    """Store the detected ``level`` (if any) and then the hierarchy's record: a reader
    that finds the record finds the level, or builds it (a level another band's
    reader asked for first is stored by whoever detects it next)."""
    if level is not None:
        cache.put_mapped(subdivision_level_name(mesh.topology_id, level.coarse.n_vertices),
                         encode_subdivision_level(level))
    counts = [lvl.coarse.n_vertices for lvl in _hierarchy(mesh)]
    cache.put_meta(hierarchy_name(mesh.topology_id), {"vertices": counts})


def encode_subdivision_level(level: Level) -> dict[str, np.ndarray]:
    """The arrays a detected level is stored as: ``P``'s own csr arrays (bit for bit;
    the composed product's index order kept), the coarse faces, ``levels``."""
    P = level.P.tocsr()
    return {"P_data": P.data, "P_indices": P.indices, "P_indptr": P.indptr,
            "P_shape": np.array(P.shape, dtype=np.int64), "coarse_faces": level.coarse.faces,
            "levels": np.array(level.levels, dtype=np.int64)}


def decode_subdivision_level(arrays: dict[str, np.ndarray], fine: Mesh) -> Level:
    """Inverse of :func:`encode_subdivision_level` for ``fine`` (whose first vertices
    are the coarse mesh's); ``ValueError`` for arrays that are not a level of it.

    What is checked is what a wrong entry could do harm with: the shapes against
    ``fine``, ``indptr`` non-decreasing from 0 to ``nnz``, every column and face index
    inside the coarse mesh (scipy's kernels do not check bounds), and rows of ``P``
    summing to 1 (a P1 interpolation's; the sums of the dyadic weights are exact).
    """
    import scipy.sparse as sp  # lazy: a cached basis's line-up never needs scipy

    try:
        n_fine, n = (int(x) for x in arrays["P_shape"])
        data, ind, ptr = arrays["P_data"], arrays["P_indices"], arrays["P_indptr"]
        faces, levels = arrays["coarse_faces"], int(arrays["levels"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"not a stored subdivision level: {exc}") from None
    shapes = (n_fine == fine.n_vertices, 0 < n < n_fine, levels >= 1,
              data.ndim == ind.ndim == ptr.ndim == 1, ptr.shape[0] == n_fine + 1,
              data.shape == ind.shape, faces.ndim == 2, faces.shape[1:] == (3,),
              faces.size > 0)
    # the contents only once the shapes hold (ptr has n_fine + 1 >= 2 entries then)
    if not all(shapes) or not all((
            ptr[0] == 0, ptr[-1] == data.shape[0], (np.diff(ptr) >= 0).all(),
            ind.min(initial=0) >= 0, ind.max(initial=0) < n, faces.min() >= 0,
            faces.max() < n)):
        raise ValueError("stored subdivision level does not fit the mesh")
    P = sp.csr_matrix((data, ind, ptr), shape=(n_fine, n))
    if not np.array_equal(P @ np.ones(n), np.ones(n_fine)):
        raise ValueError("stored subdivision level's P is no interpolation")
    name = fine.name + "-coarse" * levels  # what coarsen names each level up
    return Level(Mesh(fine.vertices[:n], faces, name), P, levels)


def stored_subdivision_level(mesh: Mesh, n_coarse: int, cache: BasisCache) -> Level | None:
    """The detected level of ``n_coarse`` vertices of ``mesh``'s family as stored in
    ``cache``, or ``None`` (absent, torn, or not a level of ``mesh``: then detection
    runs). Memoised per store, as a decimated level is."""
    name = subdivision_level_name(mesh.topology_id, n_coarse)
    key = _memo_key(name, cache)
    if (hit := _memoised(key)) is not None:
        return hit
    arrays = cache.get_mapped(name)
    if arrays is None:
        return None
    try:
        level = decode_subdivision_level(arrays, mesh)
    except ValueError:
        return None
    _memoise(key, level)
    return level


def _three_per_row(ids: np.ndarray, W: np.ndarray, n_cols: int) -> sp.csr_matrix:
    """A csr matrix with row ``i`` = ``W[i]`` at columns ``ids[i]`` (duplicates summed)."""
    import scipy.sparse as sp  # lazy: a cached basis's line-up never needs scipy

    k = ids.shape[0]
    M = sp.csr_matrix((W.ravel(), ids.ravel(), np.arange(0, 3 * k + 1, 3)), shape=(k, n_cols))
    M.sum_duplicates()
    return M


def build_decimated_level(mesh: Mesh, min_vertices: int) -> Level:
    """A coarse level of any connectivity, built from ``mesh``'s geometry.

    1. ``mesh`` decimated to about ``min_vertices`` vertices
       (:func:`~lineup.spectral.decimation.decimate`: shortest-edge collapse);
    2. ``R``: each coarse vertex's closest point on the fine surface, as barycentric
       weights of that fine triangle's three vertices (so the coarse vertices lie on
       the surface, and every family member -- same connectivity, corresponding
       vertices -- gets its own coarse mesh ``R @ V_member`` on the same faces);
    3. ``P``: each fine vertex's closest point on the coarse surface ``R @ V``, as
       barycentric weights of that coarse triangle (P1 interpolation: a coarse hat
       function evaluated at the fine vertices, the same kind of map as a
       subdivision's midpoint rule, but between non-nested meshes).

    Both have rows of three non-negative weights summing to 1, so constants are kept
    both ways. ``P R V`` reproduces ``V`` to the distance between the fine vertices
    and the coarse surface (``Level.error``).
    """
    V = mesh.vertices
    F = mesh.faces[(mesh.faces[:, 0] != mesh.faces[:, 1]) & (mesh.faces[:, 1] != mesh.faces[:, 2])
                   & (mesh.faces[:, 0] != mesh.faces[:, 2])]
    Vd, Fd = decimation.decimate(V, F, min_vertices)
    ids_r, W_r, _ = decimation.closest_barycentric(V, F, Vd)
    R = _three_per_row(ids_r, W_r, mesh.n_vertices)
    Vc = np.asarray(R @ V)
    ids_p, W_p, dist = decimation.closest_barycentric(Vc, Fd, V)
    P = _three_per_row(ids_p, W_p, Vc.shape[0])
    diag = mesh.diagonal
    used = np.zeros(mesh.n_vertices, dtype=bool)
    used[F.ravel()] = True
    d = dist[used] / diag
    err = {"max": float(d.max()), "rms": float(np.sqrt(np.mean(d**2)))}
    coarse = Mesh(Vc, Fd, f"{mesh.name}-coarse")
    return Level(coarse, P, 1, R=R, kind="decimated", error=err)


_MEMO: OrderedDict[tuple[str, ...], Level] = OrderedDict()
_MEMO_LOCK = threading.Lock()


def decimated_min_vertices(top: int) -> int:
    """The ``min_vertices`` of the decimated level of bands whose heads end at ``top``
    (:func:`level_for_top`): ``COARSE_MIN_MODES_RATIO x top`` rounded up to
    ``DECIMATED_STEP``, at least ``DECIMATED_MIN_VERTICES``."""
    need = COARSE_MIN_MODES_RATIO * int(top)
    return max(DECIMATED_MIN_VERTICES, -(-need // DECIMATED_STEP) * DECIMATED_STEP)


def level_name(topology_id: str, min_vertices: int) -> str:
    """The stored name of a family's decimated level (:meth:`BasisCache.put_arrays`)."""
    return f"level-{topology_id}-m{int(min_vertices)}-l{LEVEL_VERSION}"


def _level_name(mesh: Mesh, min_vertices: int) -> str:
    return level_name(mesh.topology_id, min_vertices)


def _memo_key(name: str, cache: BasisCache | None) -> tuple[str, ...]:
    # a level read from a store is memoised per store, so two stores never share one
    return (name, "") if cache is None else (name, repr(cache.store), cache.prefix)


def encode_level(level: Level) -> dict[str, np.ndarray]:
    """The arrays a decimated level is stored as (P and R: three entries per row)."""
    assert level.R is not None

    def rows3(M: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray]:
        # every row has 1..3 stored entries; pad to 3 (column 0, weight 0)
        M = M.tocsr()
        k = M.shape[0]
        cnt = np.diff(M.indptr)
        ids = np.zeros((k, 3), dtype=np.int32)  # n < 2^31; 12 bytes per entry stored
        W = np.zeros((k, 3), dtype=np.float64)
        slot = np.arange(M.nnz) - np.repeat(M.indptr[:-1], cnt)
        row = np.repeat(np.arange(k), cnt)
        ids[row, slot] = M.indices
        W[row, slot] = M.data
        return ids, W

    P_ids, P_w = rows3(level.P)
    R_ids, R_w = rows3(level.R)
    err = level.error or {}
    return {
        "coarse_vertices": np.asarray(level.coarse.vertices), "coarse_faces": level.coarse.faces,
        "P_ids": P_ids, "P_w": P_w, "R_ids": R_ids, "R_w": R_w,
        "n_fine": np.array(level.P.shape[0]), "levels": np.array(level.levels),
        "error": np.array([err.get("max", np.nan), err.get("rms", np.nan)]),
        "version": np.array(LEVEL_VERSION),
    }


def decode_level(arrays: dict[str, np.ndarray], name: str = "coarse") -> Level:
    """Inverse of :func:`encode_level`."""
    Vc = arrays["coarse_vertices"]
    n_fine = int(arrays["n_fine"])
    P = _three_per_row(arrays["P_ids"], arrays["P_w"], Vc.shape[0])
    R = _three_per_row(arrays["R_ids"], arrays["R_w"], n_fine)
    P.eliminate_zeros()
    R.eliminate_zeros()
    e = arrays["error"]
    err = None if np.isnan(e).any() else {"max": float(e[0]), "rms": float(e[1])}
    return Level(Mesh(Vc, arrays["coarse_faces"], name), P, int(arrays["levels"]), R=R,
                 kind="decimated", error=err)


def decimated_level(mesh: Mesh, min_vertices: int, cache: BasisCache | None = None,
                    *, build: bool = True) -> Level | None:
    """The decimated level of ``mesh``'s family with about ``min_vertices`` vertices.

    The level depends on the geometry of the member it is built from, while the
    family's bases must all live on *one* level: a prototype set prepared in one
    process and a style's line-up in another must restrict to the same coarse mesh,
    or the prototypes' cached coarse bases would miss. So the level is keyed by the
    connectivity alone -- ``(topology id, min_vertices, LEVEL_VERSION)`` -- and stored
    in ``cache``'s store; the first process to need it builds it from the mesh it has,
    every later one reads it back (same bytes). Without a cache it is memoised in the
    process by the same key. ``None`` when decimating would not halve the mesh, or,
    with ``build=False``, when no level is stored or memoised yet.
    """
    if 2 * min_vertices > mesh.n_vertices:
        return None
    name = _level_name(mesh, min_vertices)
    key = _memo_key(name, cache)
    if (hit := _memoised(key)) is not None:
        return hit
    level = None
    if cache is not None:
        stored = cache.get_arrays(name)
        if stored is not None and int(stored["n_fine"]) == mesh.n_vertices:
            level = decode_level(stored, f"{mesh.name}-coarse")
    if level is None and not build:
        return None
    if level is None:
        # the stored form (three padded entries per row) is what every reader gets, so
        # the builder uses it too: all processes mix with identical matrices
        level = decode_level(encode_level(build_decimated_level(mesh, min_vertices)),
                             f"{mesh.name}-coarse")
        if cache is not None:
            cache.put_arrays(name, encode_level(level))
            # read back what the store holds: a concurrent builder may have won the
            # rename, and then its level is the family's
            stored = cache.get_arrays(name)
            if stored is not None:
                level = decode_level(stored, f"{mesh.name}-coarse")
    _memoise(key, level)
    return level


def _memoised(key: tuple[str, ...]) -> Level | None:
    """The level memoised under ``key`` (now the most recently used), or None."""
    with _MEMO_LOCK:
        hit = _MEMO.get(key)
        if hit is not None:
            _MEMO.move_to_end(key)
        return hit


def _memoise(key: tuple[str, ...], level: Level) -> None:
    with _MEMO_LOCK:
        _MEMO[key] = level
        _MEMO.move_to_end(key)
        while len(_MEMO) > LEVEL_MEMO_SIZE:
            _MEMO.popitem(last=False)
