"""Messy inputs with a known answer, made from a clean mesh (tests, ``bench/repair.py``).

Each operator turns a clean, closed, outward mesh into what other tools hand over,
in a way whose repair is known from the construction: a soup welds back to the
source's vertices, a flipped subset comes back as the source's faces, appended
duplicates and unreferenced vertices go and leave the source. Like
:mod:`lineup.fit.synthetic` for the fit, nothing here is committed data: the cases
are built from :mod:`lineup.cars` or the shared meshes on the spot.
"""

from __future__ import annotations

import numpy as np

from ..mesh import Mesh
from .read import load_mesh
from .write import export_mesh


def stl_soup(mesh: Mesh) -> Mesh:
    """The mesh written as binary STL and read back: three float32 vertices per face."""
    return load_mesh(export_mesh(mesh, "stl"), "stl", name=f"{mesh.name}-stl")


def flipped(mesh: Mesh, fraction: float = 0.3, seed: int = 0) -> tuple[Mesh, np.ndarray]:
    """A random ``fraction`` of the faces turned round (corners 1 and 2 swapped) and the
    mask of those faces."""
    rng = np.random.default_rng(seed)
    mask = rng.random(mesh.n_faces) < fraction
    F = mesh.faces.copy()
    F[mask] = F[mask][:, [0, 2, 1]]
    return Mesh(mesh.vertices, F, f"{mesh.name}-flipped"), mask


def panels(mesh: Mesh, pieces: int = 8, flip: tuple[int, ...] = (1, 4, 6)
           ) -> tuple[Mesh, np.ndarray]:
    """A per-panel export: the mesh cut into ``pieces`` slabs along its longest axis,
    each with its own copy of its vertices (the cut edges duplicated), and the panels
    ``flip`` facing inwards; and the mask of the flipped faces (in the output's order)."""
    axis = int(np.argmax(np.ptp(mesh.vertices, axis=0)))
    cz = mesh.vertices[mesh.faces].mean(axis=1)[:, axis]
    edges = np.quantile(cz, np.linspace(0, 1, pieces + 1)[1:-1])
    label = np.searchsorted(edges, cz)
    Vs, Fs, masks, off = [], [], [], 0
    for k in range(pieces):
        Fk = mesh.faces[label == k]
        used = np.unique(Fk)
        remap = np.full(mesh.n_vertices, -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        Fk = remap[Fk]
        if k in flip:
            Fk = Fk[:, [0, 2, 1]]
        Vs.append(mesh.vertices[used])
        Fs.append(Fk + off)
        masks.append(np.full(len(Fk), k in flip))
        off += len(used)
    return Mesh(np.concatenate(Vs), np.concatenate(Fs), f"{mesh.name}-panels"), \
        np.concatenate(masks)


def with_duplicates(mesh: Mesh, count: int = 50, seed: int = 0) -> Mesh:
    """``count`` faces appended again at the end, half of them rotated, half reversed."""
    rng = np.random.default_rng(seed)
    pick = rng.choice(mesh.n_faces, size=count, replace=False)
    extra = mesh.faces[pick].copy()
    half = count // 2
    extra[:half] = extra[:half][:, [1, 2, 0]]
    extra[half:] = extra[half:][:, ::-1]
    return Mesh(mesh.vertices, np.vstack([mesh.faces, extra]), f"{mesh.name}-dup")


def with_unreferenced(mesh: Mesh, count: int = 100, seed: int = 0) -> Mesh:
    """``count`` stray vertices (inside the bounding box, used by no face) appended."""
    rng = np.random.default_rng(seed)
    lo, hi = mesh.bounds
    extra = lo + rng.random((count, 3)) * (hi - lo)
    return Mesh(np.vstack([mesh.vertices, extra]), mesh.faces, f"{mesh.name}-stray")


def decimated(mesh: Mesh, reduction: float = 0.5, subdivide: bool = True) -> Mesh:
    """Midpoint-subdivided (optional) and then decimated by ``reduction`` with
    ``fast_simplification`` (float32, like the decimator's own output), written as OBJ
    and read back: the decimated car of issue 19."""
    import fast_simplification  # lazy: only the cases that decimate
    import trimesh

    V, F = mesh.vertices, mesh.faces
    if subdivide:
        V, F = trimesh.remesh.subdivide(V, F)
    Vd, Fd = fast_simplification.simplify(np.asarray(V, np.float32), np.asarray(F, np.int32),
                                          target_reduction=reduction)
    used = np.unique(Fd)
    remap = np.full(len(Vd), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    out = Mesh(np.asarray(Vd, np.float64)[used], remap[np.asarray(Fd, np.int64)],
               f"{mesh.name}-decimated")
    return load_mesh(export_mesh(out, "obj"), "obj", name=out.name)


def triangle_cloud(count: int = 500, seed: int = 0) -> Mesh:
    """``count`` disconnected random triangles in a unit box (not a car, not a surface)."""
    rng = np.random.default_rng(seed)
    centres = rng.random((count, 1, 3))
    V = (centres + 0.02 * rng.standard_normal((count, 3, 3))).reshape(-1, 3)
    return Mesh(V, np.arange(3 * count).reshape(-1, 3), "cloud")


def with_nan(mesh: Mesh, vertex: int = 5) -> bytes:
    """The mesh as OBJ bytes with one vertex's x replaced by ``nan``."""
    lines = export_mesh(mesh, "obj").decode().splitlines()
    vlines = [i for i, s in enumerate(lines) if s.startswith("v ")]
    parts = lines[vlines[vertex]].split()
    lines[vlines[vertex]] = " ".join(["v", "nan", *parts[2:]])
    return ("\n".join(lines) + "\n").encode()


# ----------------------------------------------------------------- CAD-like assemblies
#: Interior parts as boxes ``(centre, half size)`` in fractions of the bounding box
#: (x across, y up, z along for the template frame; any frame: the box's axes).
INTERIOR_PARTS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "seat-left": ((0.33, 0.35, 0.52), (0.10, 0.12, 0.08)),
    "seat-right": ((0.67, 0.35, 0.52), (0.10, 0.12, 0.08)),
    "bench": ((0.5, 0.33, 0.33), (0.25, 0.10, 0.07)),
    "engine": ((0.5, 0.35, 0.82), (0.20, 0.12, 0.07)),
    "dashboard": ((0.5, 0.50, 0.66), (0.30, 0.05, 0.03)),
}


def _box(lo: np.ndarray, hi: np.ndarray, divisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    import trimesh  # lazy: only the builders

    b = trimesh.creation.box(bounds=np.array([lo, hi]))
    V, F = np.asarray(b.vertices), np.asarray(b.faces)
    for _ in range(divisions):
        V, F = trimesh.remesh.subdivide(V, F)
    return np.asarray(V), np.asarray(F)


def _inside(mesh: Mesh, P: np.ndarray) -> np.ndarray:
    import igl

    return igl.fast_winding_number(mesh.vertices, mesh.faces, np.asarray(P, float)) > 0.5


def interior_parts(shell: Mesh, parts: tuple[str, ...] = tuple(INTERIOR_PARTS),
                   axes: tuple[int, int, int] | None = None) -> Mesh:
    """Interior parts (boxes: seats, engine block, dashboard) inside the closed, outward
    ``shell``, each shrunk about its centre until every vertex of it is inside, as one
    mesh whose ``metadata["bodies"]`` names them. ``axes``: which of the shell's axes
    are across, up and along (default: a car's middle, shortest and longest extent)."""
    lo, hi = shell.bounds
    ext = hi - lo
    rank = np.argsort(ext)
    order = (rank[1], rank[0], rank[2]) if axes is None else axes
    Vs, Fs, runs, off = [], [], [], 0
    for name in parts:
        c_rel, h_rel = INTERIOR_PARTS[name]
        c, h = np.empty(3), np.empty(3)
        for k, ax in enumerate(order):
            c[ax], h[ax] = lo[ax] + c_rel[k] * ext[ax], h_rel[k] * ext[ax]
        for _ in range(20):
            Vb, Fb = _box(c - h, c + h)
            if _inside(shell, Vb).all():
                break
            h *= 0.8
        else:
            continue
        Vs.append(Vb)
        Fs.append(Fb + off)
        runs.append({"name": name, "faces": len(Fb)})
        off += len(Vb)
    return Mesh(np.concatenate(Vs), np.concatenate(Fs), "interior", {"bodies": runs})


def inner_walls(shell: Mesh, depth: float = 0.01, side: float = 0.7) -> Mesh:
    """Inner panels behind a car's sides (faces whose normal is within ``acos(side)``
    of the across axis, the middle extent): a copy of them moved ``depth`` x the
    diagonal inwards along the vertex normals, facing the cabin (reversed)."""
    from ..mesh import vertex_normals

    lo, hi = shell.bounds
    across = int(np.argsort(hi - lo)[1])
    V, F = shell.vertices, shell.faces
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    pick = np.abs(n[:, across]) > side
    used = np.unique(F[pick])
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    inner = V[used] - depth * float(np.linalg.norm(hi - lo)) * vertex_normals(V, F)[used]
    Fi = remap[F[pick]][:, ::-1]
    return Mesh(inner, Fi, "inner-walls", {"bodies": [{"name": "inner-walls",
                                                        "faces": len(Fi)}]})


def with_parts(mesh: Mesh, *parts: Mesh) -> tuple[Mesh, np.ndarray]:
    """``mesh`` with ``parts`` appended (each its own vertices), and the mask of the
    parts' faces. ``metadata["bodies"]`` runs: the mesh's own (or one ``body`` run),
    then the parts'."""
    Vs, Fs, off = [mesh.vertices], [mesh.faces], mesh.n_vertices
    runs = list(mesh.metadata.get("bodies") or [{"name": "body", "faces": mesh.n_faces}])
    for p in parts:
        Vs.append(p.vertices)
        Fs.append(p.faces + off)
        off += p.n_vertices
        runs += list(p.metadata.get("bodies") or [{"name": p.name, "faces": p.n_faces}])
    F = np.concatenate(Fs)
    mask = np.zeros(len(F), dtype=bool)
    mask[mesh.n_faces:] = True
    return Mesh(np.concatenate(Vs), F, f"{mesh.name}-assembly", {"bodies": runs}), mask


def with_interior(mesh: Mesh) -> tuple[Mesh, np.ndarray]:
    """The closed ``mesh`` with :func:`interior_parts` and :func:`inner_walls` inside,
    and the mask of the interior faces."""
    return with_parts(mesh, interior_parts(mesh), inner_walls(mesh))


def gapped_panels(mesh: Mesh, pieces: int = 6, flip: tuple[int, ...] = (1, 4)
                  ) -> tuple[Mesh, np.ndarray]:
    """A per-panel export with gaps: cut into ``pieces`` slabs along the longest axis,
    the row of faces that straddles each cut dropped (a gap one face wide between
    panels), each panel with its own vertices, the panels ``flip`` facing inwards; and
    the mask of the flipped faces."""
    axis = int(np.argmax(np.ptp(mesh.vertices, axis=0)))
    x = mesh.vertices[:, axis]
    cz = x[mesh.faces].mean(axis=1)
    cuts = np.quantile(cz, np.linspace(0, 1, pieces + 1)[1:-1])
    fx = x[mesh.faces]
    straddle = np.zeros(mesh.n_faces, dtype=bool)
    for c in cuts:
        straddle |= (fx.min(axis=1) < c) & (fx.max(axis=1) > c)
    label = np.searchsorted(cuts, cz)
    label[straddle] = -1
    out, mask = panels_by_label(mesh, label, flip)
    return Mesh(out.vertices, out.faces, f"{mesh.name}-gapped", out.metadata), mask


def panels_by_label(mesh: Mesh, label: np.ndarray, flip: tuple[int, ...] = ()
                    ) -> tuple[Mesh, np.ndarray]:
    """Every face labelled ``k >= 0`` in panel ``k`` with its own vertex copies (faces
    labelled -1 dropped), panels in ``flip`` turned; and the mask of the turned faces.
    The output's ``metadata["bodies"]`` names the panels (``panel-k``) in face order."""
    Vs, Fs, masks, runs, off = [], [], [], [], 0
    for k in range(int(label.max()) + 1):
        Fk = mesh.faces[label == k]
        if not len(Fk):
            continue
        used = np.unique(Fk)
        remap = np.full(mesh.n_vertices, -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        Fk = remap[Fk][:, [0, 2, 1]] if k in flip else remap[Fk]
        Vs.append(mesh.vertices[used])
        Fs.append(Fk + off)
        masks.append(np.full(len(Fk), k in flip))
        runs.append({"name": f"panel-{k}", "faces": len(Fk)})
        off += len(used)
    return (Mesh(np.concatenate(Vs), np.concatenate(Fs), f"{mesh.name}-panels",
                 {"bodies": runs}), np.concatenate(masks))
