"""PNG renders of meshes and line-ups with matplotlib (Agg, no display needed).

A small software renderer: orthographic projection, back-face culling, painter's
algorithm (faces drawn far to near), Lambert shading with a key light, a fill light
and ambient, drawn as one :class:`~matplotlib.collections.PolyCollection` per panel.
That is fast (a 12k-triangle car in well under a second) and looks the same on every
machine, which is what the demo and the ``bench/`` scripts need.

Views are given as ``(azimuth, elevation)`` in degrees around the y (up) axis, with
azimuth 0 looking at the front (``+z``) and 90 at the right side (``+x``), the
conventions of the built-in cars and the Umetani cars.

Colouring, in order of precedence: explicit per-vertex ``colors``; the displacement
from ``source`` through *viridis* (one scale per figure); the part labels of a
built-in car (body paint, dark glass, tyres, lamps; also for stylized built-in
prototypes: the content decides where windows and wheels are); plain paint.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import cars
from .mesh import Mesh

#: Three-quarter front view and side view.
VIEW_3Q = (35.0, 18.0)
VIEW_SIDE = (90.0, 4.0)
VIEW_FRONT = (0.0, 8.0)

PAINT = np.array([0.70, 0.12, 0.10])  # body paint (sRGB)
STYLE_PAINT = (0.16, 0.36, 0.62)  # paint of a style source, to tell it from the family
_PART_COLORS = np.array(
    [
        PAINT,  # body
        [0.10, 0.13, 0.18],  # glass
        [0.07, 0.07, 0.07],  # tyre
        [0.92, 0.90, 0.80],  # lamp
        [0.62, 0.63, 0.66],  # rim
    ]
)


@dataclass
class RenderItem:
    """One panel: a mesh, optionally its source (for displacement colours) and a title."""

    mesh: Mesh
    title: str = ""
    source: Mesh | None = None
    colors: np.ndarray | None = None
    paint: tuple[float, float, float] | None = None


def _camera(view: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(right, up, towards-viewer) unit vectors for an azimuth/elevation view."""
    az, el = np.radians(view[0]), np.radians(view[1])
    d = np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])
    world_up = np.array([0.0, 1.0, 0.0])
    right = np.cross(world_up, d)
    right /= np.linalg.norm(right)
    up = np.cross(d, right)
    return right, up, d


def builtin_part_colors(
    mesh: Mesh, source: Mesh | None = None, paint: Sequence[float] | None = None
) -> np.ndarray | None:
    """Part colours when ``mesh`` (or its source) is a built-in car, else ``None``."""
    if mesh.topology_id != cars.CAR_TOPOLOGY_ID:
        return None
    name = cars.match_builtin(source) if source is not None else None
    name = name or cars.match_builtin(mesh) or "sedan"
    table = _PART_COLORS.copy()
    if paint is not None:
        table[0] = paint
    return table[cars.part_labels(name)]


def _vertex_colors(item: RenderItem, disp_scale: float | None) -> np.ndarray:
    n = item.mesh.n_vertices
    if item.colors is not None:
        c = np.asarray(item.colors, dtype=np.float64)[:, :3]
        return c / 255.0 if c.max() > 1.0 else c
    if disp_scale is not None and item.source is not None:
        from matplotlib import colormaps  # lazy: matplotlib (~0.5 s), only when rendering

        d = np.linalg.norm(item.mesh.vertices - item.source.vertices, axis=1)
        t = np.clip(d / disp_scale, 0, 1) if disp_scale > 0 else np.zeros(n)
        return np.asarray(colormaps["viridis"](t))[:, :3]
    parts = builtin_part_colors(item.mesh, item.source, item.paint)
    if parts is not None:
        return parts
    return np.tile(PAINT if item.paint is None else np.asarray(item.paint), (n, 1))


def _draw(ax, mesh: Mesh, vcolors: np.ndarray, view: tuple[float, float]) -> np.ndarray:
    """Draw one shaded mesh into ``ax``; returns its 2-D screen bounding box."""
    # lazy: matplotlib (~0.5 s), only when rendering
    from matplotlib.collections import PolyCollection

    right, up, toward = _camera(view)
    V, F = mesh.vertices, mesh.faces
    centre = (V.max(0) + V.min(0)) / 2
    P = V - centre
    xy = np.stack([P @ right, P @ up], axis=1)
    depth = P @ toward
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    length = np.linalg.norm(fn, axis=1)
    ok = length > 0
    fn[ok] /= length[ok, None]
    visible = ok & (fn @ toward > 0)  # back-face culling (closed, outward meshes)
    Fv, nv = F[visible], fn[visible]
    order = np.argsort(depth[Fv].mean(axis=1))  # painter's algorithm: far first
    Fv, nv = Fv[order], nv[order]
    # lights in camera space: key from upper left-front, fill from the right
    key = 0.75 * up + 0.45 * toward - 0.45 * right
    key /= np.linalg.norm(key)
    fill = 0.2 * up + 0.5 * toward + 0.8 * right
    fill /= np.linalg.norm(fill)
    lam = 0.30 + 0.60 * np.clip(nv @ key, 0, None) + 0.22 * np.clip(nv @ fill, 0, None)
    half = (key + toward) / np.linalg.norm(key + toward)
    spec = 0.25 * np.clip(nv @ half, 0, None) ** 24  # a little gloss on the paint
    base = vcolors[Fv].mean(axis=1)
    rgb = np.clip(base * lam[:, None] + spec[:, None], 0, 1)
    polys = xy[Fv]
    coll = PolyCollection(polys, facecolors=rgb, edgecolors=rgb, linewidths=0.3,
                          antialiaseds=True)
    ax.add_collection(coll)
    return np.array([xy.min(0), xy.max(0)])


def _figure(
    items: Sequence[RenderItem],
    views: Sequence[tuple[float, float]],
    *,
    displacement_colors: bool,
    title: str | None,
    panel_inches: float,
):
    import matplotlib  # lazy: matplotlib (~0.5 s), only when rendering

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt  # lazy: matplotlib (~0.5 s), only when rendering

    disp_scale = None
    if displacement_colors:
        ds = [
            np.percentile(np.linalg.norm(it.mesh.vertices - it.source.vertices, axis=1), 99)
            for it in items
            if it.source is not None
        ]
        disp_scale = float(max(ds)) if ds else None
    ncol, nrow = len(items), len(views)
    fig, axes = plt.subplots(
        nrow, ncol, figsize=(panel_inches * ncol + (1.2 if disp_scale is not None else 0.0),
                             panel_inches * 0.62 * nrow + (0.4 if title else 0.0)),
        squeeze=False, layout="constrained",
    )
    fig.patch.set_facecolor("white")
    boxes = []
    for c, it in enumerate(items):
        vc = _vertex_colors(it, disp_scale)
        for r, view in enumerate(views):
            boxes.append(_draw(axes[r, c], it.mesh, vc, view))
    # one scale for all panels so sizes compare across the line-up
    span = max(float(np.max(b[1] - b[0])) for b in boxes) * 0.54
    for r in range(nrow):
        for c in range(ncol):
            ax = axes[r, c]
            ax.set_xlim(-span, span)
            ax.set_ylim(-span * 0.62, span * 0.62)
            ax.set_aspect("equal")
            ax.axis("off")
            if r == 0 and items[c].title:
                ax.set_title(items[c].title, fontsize=11)
    if title:
        fig.suptitle(title, fontsize=13)
    if disp_scale is not None:
        from matplotlib import colormaps  # lazy: matplotlib (~0.5 s), only when rendering
        from matplotlib.cm import ScalarMappable  # lazy: matplotlib (~0.5 s), only when rendering
        from matplotlib.colors import Normalize  # lazy: matplotlib (~0.5 s), only when rendering

        sm = ScalarMappable(norm=Normalize(0, disp_scale), cmap=colormaps["viridis"])
        fig.colorbar(sm, ax=axes.ravel().tolist(), shrink=0.7, fraction=0.03, pad=0.01,
                     label="displacement from prototype")
    return fig


def render_items(
    items: Sequence[RenderItem],
    path: str | Path | None = None,
    *,
    views: Sequence[tuple[float, float]] = (VIEW_3Q, VIEW_SIDE),
    displacement_colors: bool = False,
    title: str | None = None,
    panel_inches: float = 3.6,
    dpi: int = 110,
) -> bytes:
    """Render panels (one column per item, one row per view) to PNG bytes.

    Args:
        items: what to draw, left to right.
        path: also write the PNG there (parents created).
        views: ``(azimuth, elevation)`` per row, degrees.
        displacement_colors: colour by ``|v - v_source|`` (viridis, one scale).
        title: figure title.
        panel_inches: width of one panel.
        dpi: resolution.

    Returns:
        The PNG bytes.
    """
    import matplotlib.pyplot as plt  # lazy: matplotlib (~0.5 s), only when rendering

    fig = _figure(
        items, views, displacement_colors=displacement_colors, title=title,
        panel_inches=panel_inches,
    )
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, facecolor="white")
    plt.close(fig)
    data = buf.getvalue()
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    return data


def render_mesh(
    mesh: Mesh,
    path: str | Path | None = None,
    *,
    colors: np.ndarray | None = None,
    source: Mesh | None = None,
    displacement_colors: bool = False,
    views: Sequence[tuple[float, float]] = (VIEW_3Q, VIEW_SIDE),
    title: str | None = None,
) -> bytes:
    """Render one mesh (a column of ``views``) to PNG bytes; see :func:`render_items`."""
    item = RenderItem(mesh, title or mesh.name, source, colors)
    return render_items(
        [item], path, views=views, displacement_colors=displacement_colors, title=None
    )


def render_lineup(
    members: Sequence,
    path: str | Path | None = None,
    *,
    style: Mesh | None = None,
    displacement_colors: bool = False,
    views: Sequence[tuple[float, float]] = (VIEW_3Q, VIEW_SIDE),
    title: str | None = None,
) -> bytes:
    """Render a line-up (``LineupMember`` objects), optionally led by the style car.

    Each member is a column; ``style`` (if given) is the first column, so a reader sees
    the style source next to the family that wears it.
    """
    items: list[RenderItem] = []
    if style is not None:
        items.append(RenderItem(style, f"style: {style.name}", paint=STYLE_PAINT))
    for m in members:
        items.append(RenderItem(m.mesh, m.name, getattr(m, "source_mesh", None)))
    return render_items(
        items, path, views=views, displacement_colors=displacement_colors, title=title
    )
