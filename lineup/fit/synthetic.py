"""Re-meshing operators that make fit inputs with a known answer (tests, bench/fit.py).

A family member re-meshed to another connectivity is a car whose true correspondence
is known: the member's own vertices (they lie on its surface, and they share the
template's semantics). Every operator here maps ``(vertices, faces, truth)`` to a new
triangulation of the same surface and carries ``truth`` (``(n, 3)`` positions of the
member's vertices) through every rigid or scaling change of coordinates, so that after
a fit ``|fitted - similarity(truth)|`` is the correspondence error.

Operators: ``subdivide`` (midpoint), ``decimate`` (quadric, fast_simplification),
``flip_quads`` (the other diagonal of each quad), ``shuffle`` (vertex order),
``zup_mm`` (rotate to Z-up, length along x, millimetres), ``tilt`` / ``pitch`` (off
level), ``split`` (cut into separate components), ``holes`` (remove faces round random
points), ``noise`` (normal jitter), ``no_underside`` (a scan's view: the faces facing
down near the ground dropped);
the smooth deformations ``stretch`` (uniformly longer), ``longer`` (longer mid-car),
``lower`` and ``taper_plus_z`` / ``taper_minus_z``
(a narrower nose or tail; in the template
frame, before ``zup_mm``: a car outside the family's shape space, its truth deformed
with it) and :func:`without_faces` (a part removed, e.g. the wheels).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import trimesh

from ..mesh import Mesh
from .surface import face_normals, used_part, vertex_normals

#: ``Z-up, x forward`` from the template frame (y up, z forward), then mm.
ZUP_ROTATION = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass
class Case:
    """A fit input with its answer: ``truth`` in the input's coordinates."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    truth: np.ndarray
    #: the member's own faces: ``(truth, shell_faces)`` is the clean outer surface
    shell_faces: np.ndarray | None = None
    #: faces added as interior (``interior``); None: none
    interior: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)

    @property
    def mesh(self) -> Mesh:
        return Mesh(self.vertices, self.faces, self.name, dict(self.metadata))

    def again(self, V: np.ndarray, F: np.ndarray, **kw: object) -> Case:
        """A new triangulation of the same case (the interior parts must come last)."""
        if self.interior is not None and F is not self.faces:
            raise ValueError("add interior parts after every operator that changes faces")
        return dataclasses.replace(self, vertices=V, faces=F, **kw)


def subdivide(c: Case) -> Case:
    V, F = trimesh.remesh.subdivide(c.vertices, c.faces)
    return c.again(V, F, metadata={})


def decimate(c: Case, fraction: float = 0.5) -> Case:
    import fast_simplification

    V, F = fast_simplification.simplify(c.vertices.astype(np.float32),
                                        c.faces.astype(np.int32), 1.0 - fraction)
    V, F = used_part(np.asarray(V, np.float64), np.asarray(F, np.int64))
    return c.again(V, F, metadata={})


def flip_quads(c: Case, quads: np.ndarray) -> Case:
    """Triangulate ``quads`` ``(q, 4)`` (indices into ``c.vertices``) by the other diagonal."""
    F = np.concatenate([quads[:, [1, 2, 3]], quads[:, [1, 3, 0]]])
    return Case(c.name, c.vertices, F, c.truth)


def shuffle(c: Case, seed: int = 0) -> Case:
    perm = np.random.default_rng(seed).permutation(len(c.vertices))
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    return dataclasses.replace(c, vertices=c.vertices[perm], faces=inv[c.faces])


def similarity(c: Case, R: np.ndarray, s: float, t: np.ndarray) -> Case:
    def f(P: np.ndarray) -> np.ndarray:
        return s * P @ R.T + t

    return dataclasses.replace(c, vertices=f(c.vertices), truth=f(c.truth))


def zup_mm(c: Case) -> Case:
    return similarity(c, ZUP_ROTATION, 1000.0, np.array([120.0, -35.0, 40.0]))


def split(c: Case, pieces: int = 3) -> Case:
    """Cut along the longest axis into ``pieces`` slabs, each with its own vertices."""
    axis = int(np.argmax(np.ptp(c.vertices, axis=0)))
    cz = c.vertices[c.faces].mean(axis=1)[:, axis]
    edges = np.quantile(cz, np.linspace(0, 1, pieces + 1)[1:-1])
    label = np.searchsorted(edges, cz)
    Vs, Fs, off = [], [], 0
    for k in range(pieces):
        Vk, Fk = used_part(c.vertices, c.faces[label == k])
        Vs.append(Vk)
        Fs.append(Fk + off)
        off += len(Vk)
    return c.again(np.concatenate(Vs), np.concatenate(Fs), metadata={})


def holes(c: Case, count: int = 5, radius: float = 0.02, seed: int = 0) -> Case:
    """Remove the faces within ``radius`` (fraction of the diagonal) of random vertices."""
    rng = np.random.default_rng(seed)
    diag = float(np.linalg.norm(np.ptp(c.vertices, axis=0)))
    centres = c.vertices[rng.choice(len(c.vertices), int(count), replace=False)]
    mid = c.vertices[c.faces].mean(axis=1)
    d = np.min(np.linalg.norm(mid[:, None, :] - centres[None], axis=2), axis=1)
    V, F = used_part(c.vertices, c.faces[d > radius * diag])
    return c.again(V, F, metadata={})


def noise(c: Case, sigma: float = 0.001, seed: int = 0) -> Case:
    """Gaussian jitter along the normals, ``sigma`` as a fraction of the diagonal."""
    rng = np.random.default_rng(seed)
    diag = float(np.linalg.norm(np.ptp(c.vertices, axis=0)))
    N = vertex_normals(c.vertices, c.faces)
    V = c.vertices + N * (rng.normal(0.0, sigma * diag, len(N)))[:, None]
    return dataclasses.replace(c, vertices=V)


#: ``X-up, -y forward`` from the template frame, then inches.
XUP_ROTATION = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])


def xup_inch(c: Case) -> Case:
    return similarity(c, XUP_ROTATION, 1.0 / 0.0254, np.array([-10.0, 300.0, 7.0]))


def tilt(c: Case, degrees: float = 8.0) -> Case:
    """Turned off level by ``(degrees / 2, degrees, 0.3 degrees)`` about the x, y and z
    axes (a scanned car on an uneven floor): within the frame's snapping angle of every
    axis, where snapping alone kept the tilt."""
    a = np.radians(degrees) * np.array([0.5, 1.0, 0.3])
    cx, cy, cz = np.cos(a)
    sx, sy, sz = np.sin(a)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return similarity(c, Rz @ Ry @ Rx, 1.0, np.zeros(3))


def pitch(c: Case, degrees: float = 6.0) -> Case:
    """Turned by ``degrees`` about the lateral axis (x in the template frame) alone: a
    car on a ramp, whose mirror plane stays level (:func:`tilt` turns about all three)."""
    a = np.radians(degrees)
    R = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
    return similarity(c, R, 1.0, np.zeros(3))


def back_m(c: Case) -> Case:
    """Y up, facing -z (turned round), metres, moved."""
    return similarity(c, np.diag([-1.0, 1.0, -1.0]), 1.0, np.array([0.4, 0.1, -2.0]))


def soup(c: Case) -> Case:
    """Written as binary STL and read back (:func:`lineup.meshio.messy.stl_soup`): three
    float32 vertices per face, the faces (and an interior mask) in their order."""
    from ..meshio.messy import stl_soup

    m = stl_soup(Mesh(c.vertices, c.faces, c.name))
    return dataclasses.replace(c, vertices=m.vertices, faces=m.faces)


def gaps(c: Case, pieces: float = 6) -> Case:
    """A per-panel export (:func:`lineup.meshio.messy.gapped_panels`): ``pieces``
    panels with a gap one face wide between neighbours, two of them facing inwards."""
    from ..meshio.messy import gapped_panels

    m, _ = gapped_panels(c.mesh, int(pieces))
    return c.again(m.vertices, m.faces, metadata=m.metadata)


def interior(c: Case, depth: float = 0.01) -> Case:
    """Interior parts and inner walls ``depth`` x the diagonal behind the sides
    (:func:`lineup.meshio.messy.interior_parts`, :func:`~lineup.meshio.messy.inner_walls`)
    built inside the member's own surface; ``interior`` marks their faces."""
    from ..meshio.messy import inner_walls, interior_parts, with_parts

    if c.shell_faces is None:
        raise ValueError("interior needs the member's surface (remesh keeps it)")
    shell = Mesh(c.truth, c.shell_faces)
    m, mask = with_parts(Mesh(c.vertices, c.faces, metadata=c.metadata),
                         interior_parts(shell), inner_walls(shell, depth))
    return dataclasses.replace(c, vertices=m.vertices, faces=m.faces, interior=mask,
                               metadata=m.metadata)


def _deformed(c: Case, warp: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
              ) -> Case:
    """``warp(P, lo, hi)`` applied to the vertices and to the truth alike (one smooth
    map of space, so the truth stays on the deformed surface), the box of the truth."""
    lo, hi = c.truth.min(axis=0), c.truth.max(axis=0)
    return dataclasses.replace(c, vertices=warp(c.vertices, lo, hi),
                               truth=warp(c.truth, lo, hi))


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def stretch(c: Case, amount: float = 0.15) -> Case:
    """``amount`` longer uniformly (template frame: z forward): ``z' = z_0 + (1 +
    amount)(z - z_0)``, an affine map, the ends as much as the cabin (:func:`longer`
    stretches the middle only)."""
    def warp(P: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        Q = P.copy()
        Q[:, 2] = lo[2] + (1.0 + amount) * (P[:, 2] - lo[2])
        return Q

    return _deformed(c, warp)


def longer(c: Case, amount: float = 0.15) -> Case:
    """``amount`` longer (template frame: z forward) with a smooth blend: the local
    stretch ``dz'/dz = 1 + 2 amount sin^2(pi t)`` (t = 0 at the rear, 1 at the front)
    is 1 at both bumpers and ``1 + 2 amount`` mid-car, so the length grows by
    ``amount`` and the cabin and doors, not the ends, get longer (no affine map does it)."""
    def warp(P: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        L = hi[2] - lo[2]
        t = (P[:, 2] - lo[2]) / L
        Q = P.copy()
        Q[:, 2] = lo[2] + L * (t + 2 * amount * (t / 2 - np.sin(2 * np.pi * t) / (4 * np.pi)))
        return Q

    return _deformed(c, warp)


def lower(c: Case, amount: float = 0.10) -> Case:
    """The roof ``amount`` x the height lower (y up): what lies above mid-height comes
    down by ``amount H smoothstep(u)``, ``u`` from 0 at mid-height to 1 at the roof,
    so the lower body keeps its shape and the greenhouse flattens (slope >= 0.7)."""
    def warp(P: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        H = hi[1] - lo[1]
        u = ((P[:, 1] - lo[1]) / H - 0.5) / 0.5
        Q = P.copy()
        Q[:, 1] -= amount * H * _smoothstep(u)
        return Q

    return _deformed(c, warp)


def taper(c: Case, amount: float = 0.2, end: float = 1.0) -> Case:
    """One third of the length tapered (x lateral, length along z): the width scaled
    about the centre plane by ``1 - amount smoothstep(s)``, ``s`` from 0 at a third of
    the length from the ``end`` (+1: the +z end, -1: the -z end) to 1 at that end.
    A narrower nose is the taper of the front end: +z for the built-in cars, -z for the
    Umetani cars (their hood and sloped windscreen are at -z; docs/fit.md)."""
    def warp(P: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        t = (P[:, 2] - lo[2]) / (hi[2] - lo[2])
        t = t if end > 0 else 1.0 - t
        xc = 0.5 * (lo[0] + hi[0])
        Q = P.copy()
        Q[:, 0] = xc + (P[:, 0] - xc) * (1.0 - amount * _smoothstep((t - 2 / 3) * 3))
        return Q

    return _deformed(c, warp)


def taper_plus_z(c: Case, amount: float = 0.2) -> Case:
    return taper(c, amount, 1.0)


def taper_minus_z(c: Case, amount: float = 0.2) -> Case:
    return taper(c, amount, -1.0)


def without_faces(c: Case, drop: np.ndarray) -> Case:
    """The case less the faces ``drop`` (a mask over ``c.faces``, e.g. the wheels);
    the truth and the member's own faces (``shell_faces``) are kept whole."""
    V, F = used_part(c.vertices, c.faces[~drop])
    return c.again(V, F, metadata={})


def no_underside(c: Case, height: float = 0.3) -> Case:
    """A scan's view of a car on its wheels: the faces facing down (the normal's ``y``
    below -0.3; template frame, y up, before ``zup_mm``) whose centres are in the lowest
    ``height`` of the car, dropped -- the floor pan, the bumpers' lower faces, the
    sills' undersides. The Umetani cars lose 19-22 % of their faces."""
    n, _ = face_normals(c.vertices, c.faces)
    y = c.vertices[c.faces].mean(axis=1)[:, 1]
    lo, hi = c.vertices[:, 1].min(), c.vertices[:, 1].max()
    return without_faces(c, (n[:, 1] < -0.3) & (y < lo + height * (hi - lo)))


OPERATORS: dict[str, Callable[..., Case]] = {
    "stretch": stretch, "longer": longer, "lower": lower, "taper_plus_z": taper_plus_z,
    "taper_minus_z": taper_minus_z,
    "subdivide": subdivide, "decimate": decimate, "shuffle": shuffle, "zup_mm": zup_mm,
    "split": split, "holes": holes, "noise": noise, "xup_inch": xup_inch, "gaps": gaps,
    "interior": interior, "back_m": back_m, "soup": soup, "tilt": tilt, "pitch": pitch,
    "no_underside": no_underside,
}


def remesh(member: Mesh | Case, recipe: str, name: str | None = None) -> Case:
    """Apply ``recipe`` (``"subdivide,decimate:0.4,shuffle,zup_mm"``) to ``member`` (a
    mesh, or a case already on its way: a deformed member, one less its wheels)."""
    if isinstance(member, Case):
        c = dataclasses.replace(member, name=name or f"{member.name}[{recipe}]")
    else:
        c = Case(name or f"{member.name}[{recipe}]", np.array(member.vertices),
                 np.array(member.faces), np.array(member.vertices), np.array(member.faces))
    for step in filter(None, (s.strip() for s in recipe.split(","))):
        op, _, arg = step.partition(":")
        c = OPERATORS[op](c, float(arg)) if arg else OPERATORS[op](c)
    return c


def read_obj_quads(path: str) -> np.ndarray:
    """The quads of an all-quad OBJ (``f`` lines with four indices), 0-based."""
    quads = []
    with open(path) as fh:
        for line in fh:
            if line.startswith("f "):
                quads.append([int(tok.split("/")[0]) - 1 for tok in line.split()[1:]])
    return np.array(quads, dtype=np.int64)
