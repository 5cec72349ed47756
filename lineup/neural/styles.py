"""The built-in style meshes of the paper's Figure 3, generated in code.

``cube``         8 vertices, 12 triangles (2 per square face)
``octahedron``   6 vertices, 8 triangles
``decahedron``   the pentagonal bipyramid: 7 vertices, 10 triangles
``icosahedron``  12 vertices, 20 triangles

All are centred at the origin with outward (counter-clockwise) faces and circumradius
1. They are coarse; :func:`lineup.neural.preprocess.prepare` subdivides them (which
keeps every face flat) and resamples them to the working face count.
"""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np

from ..errors import LineupInputError
from ..mesh import Mesh

BuiltinStyle = Literal["cube", "octahedron", "decahedron", "icosahedron"]
STYLE_NAMES: tuple[str, ...] = get_args(BuiltinStyle)

#: The stylization methods, one vocabulary for the library, the CLI and the API:
#: ``neural`` the MeshNet Gram-matrix style transfer (lineup.neural.stylize, any style);
#: ``cubic`` cubic stylization (Liu & Jacobson 2019, lineup.cubic; the cube style only).
StylizeMethod = Literal["neural", "cubic"]
STYLIZE_METHODS: tuple[str, ...] = get_args(StylizeMethod)


def _orient_outward(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Flip faces whose normal points towards the centre (all shapes are convex)."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(b - a, c - a)
    inward = (n * (a + b + c)).sum(axis=1) < 0
    f = f.copy()
    f[inward] = f[inward][:, [0, 2, 1]]
    return f


def cube() -> Mesh:
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = np.array([t for q in quads for t in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))])
    v /= np.sqrt(3.0)
    return Mesh(v, _orient_outward(v, f), "cube")


def octahedron() -> Mesh:
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    f = np.array([[a, b, c] for a in (0, 1) for b in (2, 3) for c in (4, 5)])
    return Mesh(v, _orient_outward(v, f), "octahedron")


def decahedron() -> Mesh:
    """Pentagonal bipyramid with apexes at ``(0, 0, +-1)`` and a unit equator."""
    t = 2 * np.pi * np.arange(5) / 5
    ring = np.stack([np.cos(t), np.sin(t), np.zeros(5)], axis=1)
    v = np.vstack([ring, [[0, 0, 1], [0, 0, -1]]])
    f = np.array([[i, (i + 1) % 5, apex] for apex in (5, 6) for i in range(5)])
    return Mesh(v, _orient_outward(v, f), "decahedron")


def icosahedron() -> Mesh:
    p = (1 + np.sqrt(5)) / 2
    v = np.array(
        [[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0],
         [0, -1, p], [0, 1, p], [0, -1, -p], [0, 1, -p],
         [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]],
        float,
    )
    v /= np.linalg.norm(v[0])
    f = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
         [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
         [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
         [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    )
    return Mesh(v, _orient_outward(v, f), "icosahedron")


_BUILDERS = {"cube": cube, "octahedron": octahedron, "decahedron": decahedron,
             "icosahedron": icosahedron}


def builtin_style(name: str) -> Mesh:
    """One of :data:`STYLE_NAMES`; raises ``LineupInputError(code="unknown-style")``."""
    try:
        return _BUILDERS[name]()
    except KeyError:
        raise LineupInputError(
            f"unknown style {name!r}; built-in styles are {', '.join(STYLE_NAMES)} "
            "(or give a mesh)",
            code="unknown-style",
        ) from None
