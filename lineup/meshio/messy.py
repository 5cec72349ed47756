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
