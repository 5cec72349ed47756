"""The outer skin of a car: what the fit is fitted to (issue 19).

A car from CAD or a scanner carries more than its skin: seats, a dashboard, an engine
block inside the shell, inner door panels (double walls), panels that face inwards.
Fitted to all of it, the template is pulled onto the interior. :func:`outer_skin`
finds the faces that can be seen from outside and sets the others aside:

``visibility`` (the default, :data:`DEFAULT_METHOD`)
    From each face's centre a ray along each of :data:`DIRECTIONS` directions (a
    Fibonacci sphere: about uniform over all directions, both sides of the face);
    a face is *seen* when at least :data:`MIN_ESCAPES` of them leave the model
    without hitting another face (libigl's AABB ray queries). A gap between panels or
    a hole lets some rays out of the interior, so one more rule, per connected piece
    of the input: a piece that sees out along less than :data:`MIN_OPENNESS` of the
    directions (area-weighted; an outer panel sees about half the sphere, a seat
    seen through a hole a few per cent) is set aside whole. The side the escaping
    rays leave from is the outside: each connected piece of outer faces is turned so
    that its normals point there (area-weighted vote), which mends panels facing
    inwards that no walk over edges can orient (a panel cut from its neighbours by a
    gap is an open component of its own). Needs no orientation, no closed surface.
``shrinkwrap``
    A voxel closing and flood fill: the surface's voxels (:data:`SHRINKWRAP_RESOLUTION`
    across the diagonal) dilated by :data:`SHRINKWRAP_CLOSING`, the outside flood
    filled from the grid's corner and grown back; a face is outer when its centre
    lies within :data:`SHRINKWRAP_BAND` voxels of it. Seals gaps up to about twice
    the closing radius, but a hole wider than that lets the flood in, and a part
    closer to the skin than the band stays.
``winding``
    The generalized winding number (Jacobson et al. 2013, libigl's fast version) at
    points just off both sides of each face centre: the face is outer when one side
    is outside (``|w| < 1/2``). Exact for closed, consistently oriented shells; a
    panel facing inwards flips its own contribution.
``largest``
    The connected component with the most area (a naive baseline: a car cut into
    panels loses all but one).
``none``
    Everything is fitted (the route before issue 19).

Measured against each other in ``bench/fit.py --messy --outer ...`` (docs/fit.md):
on the CAD-like Umetani cases visibility and the shrink-wrap both set aside 99.7-99.9 %
of the interior and keep 99.6-99.9 % of the skin; with holes the shrink-wrap's flood
gets in (0.3 % set aside) where visibility still sets aside 99.7 %; the winding number
sets aside 0.9 % on car 0 (the panels facing inwards flip it). Hence visibility.

A single closed, watertight component can hide nothing (an interior part is another
component, or the mesh intersects itself): it is taken whole without casting a ray
(``shortcut``), which keeps a large clean shell as fast as before.

The result names what was set aside with counts and the area fraction, and per body
where the input names its bodies (``Mesh.metadata["bodies"]``, :func:`body_labels`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, Field

from .surface import face_normals

__all__ = ["DEFAULT_METHOD", "DIRECTIONS", "MIN_ESCAPES", "OuterMethod", "OuterReport",
           "OuterSkin", "body_labels", "components", "outer_skin"]

OuterMethod = Literal["visibility", "shrinkwrap", "winding", "largest", "none"]

#: The default method of :func:`outer_skin` (the fit's is
#: :data:`lineup.fit.pipeline.OUTER_METHOD`).
DEFAULT_METHOD: OuterMethod = "visibility"

#: Ray directions per face centre (both sides of the face together). On the six
#: Umetani cars the least visible outer face (inside a wheel arch) sees 1-3 of 64.
DIRECTIONS = 64

#: Escaping rays a face needs to count as outer.
MIN_ESCAPES = 1

#: Escaping rays after which a face casts no more (see :func:`escapes`).
ENOUGH_ESCAPES = 4

#: A connected piece of the input that sees out along less than this share of the
#: directions (area-weighted over its faces) is set aside whole: an interior part
#: seen through a panel gap or a hole. Outer panels of the Umetani cars: 0.3-0.5.
MIN_OPENNESS = 0.1

#: Most ranges :func:`index_ranges` lists.
MAX_RANGES = 2000

#: Offset of a ray's origin off its face, a fraction of the diagonal (so that the
#: face itself is not hit at ``t = 0``).
RAY_OFFSET = 1e-6

#: ``shrinkwrap``: voxels across the diagonal, the closing radius (voxels: gaps up to
#: about twice this are sealed) and the band round the outside that counts as skin.
SHRINKWRAP_RESOLUTION = 384
SHRINKWRAP_CLOSING = 2
SHRINKWRAP_BAND = 2

#: Offset of the winding number's query points off a face, a fraction of the diagonal.
WINDING_OFFSET = 1e-4


class OuterReport(BaseModel):
    """What the outer-skin stage set aside as interior, and what it turned."""

    method: str = Field(description="visibility, winding, largest, none or shortcut "
                        "(one closed component: nothing can be hidden)")
    faces: int = Field(description="Faces looked at (the repaired input).")
    interior_faces: int = Field(description="Faces set aside as interior.")
    interior_area_fraction: float = Field(description="Their share of the surface area.")
    reoriented_faces: int = Field(0, description="Outer faces turned to face outwards.")
    directions: int = 0
    bodies: list[dict[str, Any]] = Field(
        default_factory=list,
        description="Per named body of the input: name, faces, interior_faces.")
    interior_ranges: list[tuple[int, int]] = Field(
        default_factory=list,
        description="The faces set aside as ranges [start, stop) of the input's own face "
        "indices (as uploaded, before the repair), at most MAX_RANGES of them: what a "
        "viewer dims.")
    ranges_complete: bool = Field(True, description="False: more ranges than listed.")
    summary: str = ""


@dataclass(frozen=True)
class OuterSkin:
    """``outer`` mask of the faces kept, the faces as they should be oriented and the
    report."""

    outer: np.ndarray
    faces: np.ndarray
    report: OuterReport


def fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` about uniformly spread unit directions."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1.0 - 2.0 * i / n)
    theta = np.pi * (1.0 + 5.0**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi),
                     np.cos(phi)], axis=1)


def escapes(V: np.ndarray, F: np.ndarray, directions: int = DIRECTIONS,
            enough: int = ENOUGH_ESCAPES) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per face, how many rays from its centre escape on the side its normal points to
    and on the other side, and how many it cast: ``(front, back, cast)``. The
    directions come in a fixed random order; a face stops casting once ``enough`` rays
    have escaped (its side is clear by then), so that mostly the hidden faces cast all
    of them."""
    import igl

    tree = igl.AABB()
    tree.init(V, F)
    C = V[F].mean(axis=1)
    n, _ = face_normals(V, F)
    off = RAY_OFFSET * float(np.linalg.norm(np.ptp(V, axis=0)))
    front = np.zeros(len(F), dtype=np.int64)
    back = np.zeros(len(F), dtype=np.int64)
    cast = np.zeros(len(F), dtype=np.int64)
    D = fibonacci_sphere(directions)
    for d in D[np.random.default_rng(0).permutation(len(D))]:
        act = np.flatnonzero(front + back < enough)
        if not len(act):
            break
        side = n[act] @ d >= 0
        origin = C[act] + off * (np.where(side, 1.0, -1.0)[:, None] * n[act] + d)
        hit, _, _ = tree.intersect_ray_first(V, F, origin, np.tile(d, (len(act), 1)))
        free = hit < 0
        front[act] += free & side
        back[act] += free & ~side
        cast[act] += 1
    return front, back, cast


def components(F: np.ndarray, n_vertices: int) -> np.ndarray:
    """Edge-connected component label of every face."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    m = len(F)
    a = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, edge = np.unique(a[:, 0] * np.int64(n_vertices) + a[:, 1], return_inverse=True)
    face = np.repeat(np.arange(m), 3)
    k = int(edge.max()) + 1
    g = coo_matrix((np.ones(3 * m), (face, m + edge.reshape(-1))), shape=(m + k, m + k))
    _, label = connected_components(g, directed=False)
    return label[:m]


def _visibility(V: np.ndarray, F: np.ndarray, directions: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """Outer mask, and the faces turned so that each outer piece faces its escapes."""
    front, back, cast = escapes(V, F, directions)
    seen = front + back >= MIN_ESCAPES
    _, area = face_normals(V, F)
    label = components(F, len(V))
    # how open to the outside each piece is: the area-weighted share of the directions
    # its faces see out along (an outer panel sees about half the sphere, an interior
    # part through a gap a few per cent)
    openness = (np.bincount(label, weights=area * (front + back) / np.maximum(cast, 1))
                / np.maximum(np.bincount(label, weights=area), 1e-300))
    outer = seen & (openness[label] >= MIN_OPENNESS)
    return outer, _turned(V, F, outer, area * (front - back))


def _voxel_index(P: np.ndarray, lo: np.ndarray, h: float, pad: int, dims: np.ndarray
                 ) -> tuple[np.ndarray, ...]:
    idx = np.floor((P - lo) / h).astype(np.int64) + pad
    return tuple(np.clip(idx, 0, dims - 1).T)


def _shrinkwrap(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outer mask by a voxel closing and flood fill, and the faces turned outwards."""
    from scipy import ndimage

    from .surface import sample_surface

    lo = V.min(axis=0)
    h = float(np.linalg.norm(np.ptp(V, axis=0))) / SHRINKWRAP_RESOLUTION
    r = SHRINKWRAP_CLOSING
    pad = r + 3
    dims = np.ceil(np.ptp(V, axis=0) / h).astype(np.int64) + 1 + 2 * pad
    n, area = face_normals(V, F)
    count = int(np.clip(8 * area.sum() / h**2, 100_000, 4_000_000))
    C = V[F].mean(axis=1)
    P = np.vstack([sample_surface(V, F, count)[0], V, C])
    occupied = np.zeros(dims, dtype=bool)
    occupied[_voxel_index(P, lo, h, pad, dims)] = True
    cube = ndimage.generate_binary_structure(3, 3)
    occupied = ndimage.binary_dilation(occupied, cube, iterations=r)
    label, _ = ndimage.label(~occupied)
    outside = ndimage.binary_dilation(label == label[0, 0, 0], cube, iterations=r)
    near = ndimage.binary_dilation(outside, cube, iterations=SHRINKWRAP_BAND)
    outer = near[_voxel_index(C, lo, h, pad, dims)]
    step = (SHRINKWRAP_BAND + 1) * h
    side = (outside[_voxel_index(C + step * n, lo, h, pad, dims)].astype(float)
            - outside[_voxel_index(C - step * n, lo, h, pad, dims)])
    return outer, _turned(V, F, outer, area * side)


def _turned(V: np.ndarray, F: np.ndarray, outer: np.ndarray, vote: np.ndarray
            ) -> np.ndarray:
    """``F`` with every connected piece of outer faces whose ``vote`` sums below 0
    turned round."""
    label = components(F, len(V))
    sub = np.where(outer, label, -1)
    total = np.zeros(int(label.max()) + 2)
    np.add.at(total, sub + 1, vote)
    flip = outer & (total[sub + 1] < 0)
    out = F.copy()
    out[flip] = out[flip][:, [0, 2, 1]]
    return out


def _winding(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    import igl

    C = V[F].mean(axis=1)
    n, _ = face_normals(V, F)
    eps = WINDING_OFFSET * float(np.linalg.norm(np.ptp(V, axis=0)))
    w_out = igl.fast_winding_number(V, F, C + eps * n)
    w_in = igl.fast_winding_number(V, F, C - eps * n)
    return np.minimum(np.abs(w_out), np.abs(w_in)) < 0.5


def _largest(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    label = components(F, len(V))
    _, area = face_normals(V, F)
    return label == int(np.argmax(np.bincount(label, weights=area)))


def single_closed_shell(F: np.ndarray, n_vertices: int) -> bool:
    """One edge-connected component, every edge shared by exactly two faces."""
    a = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(a[:, 0] * np.int64(n_vertices) + a[:, 1], return_counts=True)
    return bool((counts == 2).all()) and len(np.unique(components(F, n_vertices))) == 1


def outer_skin(V: np.ndarray, F: np.ndarray, method: OuterMethod = DEFAULT_METHOD,
               bodies: np.ndarray | None = None, body_names: list[str] | None = None,
               directions: int = DIRECTIONS) -> OuterSkin:
    """The faces of ``(V, F)`` seen from outside; see the module docstring.

    ``bodies`` (``(m,)`` int, -1 for none) and ``body_names`` name where each face came
    from; the report then counts what was set aside per body.
    """
    used = method
    faces = F
    if method == "none":
        outer = np.ones(len(F), dtype=bool)
    elif single_closed_shell(F, len(V)):
        outer, used = np.ones(len(F), dtype=bool), "shortcut"
    elif method == "visibility":
        outer, faces = _visibility(V, F, directions)
    elif method == "shrinkwrap":
        outer, faces = _shrinkwrap(V, F)
    elif method == "winding":
        outer = _winding(V, F)
    elif method == "largest":
        outer = _largest(V, F)
    else:
        raise ValueError(f"unknown outer-skin method {method!r}")
    if not outer.any():  # nothing seen (cannot happen with rays): fit all of it
        outer, faces = np.ones(len(F), dtype=bool), F
    _, area = face_normals(V, F)
    report = OuterReport(
        method=used, faces=len(F), interior_faces=int((~outer).sum()),
        interior_area_fraction=float(area[~outer].sum() / max(area.sum(), 1e-300)),
        reoriented_faces=int((faces != F).any(axis=1).sum()),
        directions=directions if used == "visibility" else 0,
        bodies=_per_body(outer, bodies, body_names),
    )
    report.summary = outer_summary(report)
    return OuterSkin(outer, faces, report)


def _per_body(outer: np.ndarray, bodies: np.ndarray | None,
              names: list[str] | None) -> list[dict[str, Any]]:
    if bodies is None or names is None:
        return []
    out = []
    for k, name in enumerate(names):
        sel = bodies == k
        if sel.any():
            out.append({"body": name, "faces": int(sel.sum()),
                        "interior_faces": int((sel & ~outer).sum())})
    return out


def index_ranges(indices: np.ndarray, limit: int = MAX_RANGES
                  ) -> tuple[list[tuple[int, int]], bool]:
    """Sorted ``indices`` as ``[start, stop)`` ranges, at most ``limit``; and whether
    they are all there."""
    idx = np.unique(np.asarray(indices, dtype=np.int64))
    if not len(idx):
        return [], True
    breaks = np.flatnonzero(np.diff(idx) > 1)
    starts = np.r_[idx[0], idx[breaks + 1]]
    stops = np.r_[idx[breaks] + 1, idx[-1] + 1]
    ranges = [(int(a), int(b)) for a, b in zip(starts, stops, strict=True)]
    return ranges[:limit], len(ranges) <= limit


def body_labels(metadata: dict[str, Any], n_faces: int
                ) -> tuple[np.ndarray, list[str]] | None:
    """The body of every face from ``metadata["bodies"]`` (a list of ``{"name",
    "faces": count}`` runs in face order, as the readers of assemblies write it), or
    ``None`` where the input names no bodies or the runs do not cover its faces."""
    runs = metadata.get("bodies")
    if not runs or sum(int(r["faces"]) for r in runs) != n_faces:
        return None
    labels = np.repeat(np.arange(len(runs)), [int(r["faces"]) for r in runs])
    return labels, [str(r["name"]) for r in runs]


def outer_summary(r: OuterReport) -> str:
    """One line for people."""
    if r.method in ("none", "shortcut") or not r.interior_faces:
        text = (f"outer skin: all {r.faces} faces "
                + ("(one closed shell)" if r.method == "shortcut" else f"({r.method})"))
    else:
        text = (f"outer skin ({r.method}): set aside {r.interior_faces} of {r.faces} "
                f"faces as interior ({100 * r.interior_area_fraction:.1f} % of the area)")
    if r.reoriented_faces:
        text += f"; turned {r.reoriented_faces} faces outwards"
    hidden = [b for b in r.bodies if b["interior_faces"]]
    if hidden:
        text += "; interior by body: " + ", ".join(
            f"{b['body']} {b['interior_faces']}/{b['faces']}" for b in hidden[:8])
    return text
