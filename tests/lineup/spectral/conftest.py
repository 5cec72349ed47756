"""Small meshes with known answers for the spectral tests.

Kept tiny so the spectral suite stays within its time budget: analytic meshes are
built here, real ones come from ../shared/data through ``shared_mesh``.
"""

from __future__ import annotations

import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from lineup.meshio import Mesh, load_mesh

_SHARED = Path(
    os.environ.get("LINEUP_SHARED_DIR", Path(__file__).resolve().parents[3].parent / "shared")
)


def shared_mesh(relpath: str) -> Mesh:
    """Load a mesh from ../shared/data (same rule as tests/conftest.py); skip if absent."""
    path = _SHARED / "data" / relpath
    if not path.is_file():
        pytest.skip(f"shared data not available: {path}")
    return load_mesh(path)


def grid_mesh(p: int, q: int, h: float = 1.0, flip: bool = False) -> Mesh:
    """A planar (p+1) x (q+1) grid of squares of side ``h``, each cut by a diagonal.

    All triangles are right isosceles, so the cotangent weights are 1 on axis edges
    (1/2 on the boundary) and 0 on diagonals, and the Voronoi mass is angle/(2 pi)
    times h^2: the operator is the tensor product of two 1D Neumann chains and its
    spectrum is known in closed form (see test_basis.py).
    """
    xs, ys = np.meshgrid(np.arange(p + 1) * h, np.arange(q + 1) * h, indexing="ij")
    V = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)

    def vid(i: int, j: int) -> int:
        return i * (q + 1) + j

    F = []
    for i in range(p):
        for j in range(q):
            a, b, c, d = vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)
            if (i + j) % 2 == 0 or not flip:
                F += [[a, b, c], [a, c, d]]
            else:
                F += [[a, b, d], [b, c, d]]
    return Mesh(V, np.array(F), name=f"grid{p}x{q}")


def icosahedron() -> Mesh:
    """The regular icosahedron (12 vertices, 20 faces, 5-regular graph)."""
    t = (1 + 5**0.5) / 2
    V = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0],
         [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=float,
    )  # fmt: skip
    F = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
         [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
         [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
         [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]],
    )  # fmt: skip
    return Mesh(V, F, name="icosahedron")


def octahedron() -> Mesh:
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    F = np.array(
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    )
    return Mesh(V, F, name="octahedron")


def smooth_variant(mesh: Mesh, seed: int, amount: float = 0.08, name: str | None = None) -> Mesh:
    """Same connectivity, positions moved by a smooth (low-frequency) deformation."""
    rng = np.random.default_rng(seed)
    V = mesh.vertices
    lo, hi = V.min(0), V.max(0)
    u = (V - lo) / np.maximum(hi - lo, 1e-12)
    A = rng.normal(size=(3, 3)) * amount
    ph = rng.uniform(0, 2 * np.pi, size=3)
    disp = np.sin(np.pi * u @ A + ph) * (hi - lo).max() * amount
    scale = 1.0 + rng.uniform(-0.15, 0.15, size=3)
    return mesh.with_vertices((V - V.mean(0)) * scale + V.mean(0) + disp, name or f"v{seed}")


@pytest.fixture(scope="session")
def shapes() -> SimpleNamespace:
    """Mesh builders and the shared-data loader, for use inside tests."""
    return SimpleNamespace(
        grid=grid_mesh,
        icosahedron=icosahedron,
        octahedron=octahedron,
        smooth_variant=smooth_variant,
        shared=shared_mesh,
    )


@pytest.fixture(scope="session")
def knight() -> Mesh:
    """502 vertices: small enough for full dense bases in every test."""
    return shared_mesh("libigl-tutorial-data/decimated-knight.off")


@pytest.fixture(scope="session")
def knight_full(knight: Mesh):
    """All 502 modes of the knight (float64), computed once per session."""
    from lineup.spectral import compute_basis

    return compute_basis(knight, None)


@pytest.fixture(scope="session")
def car() -> Mesh:
    """One Umetani car (6146 vertices)."""
    return shared_mesh("umetani_cars_xuyanwen2012/1abeca7159db7ed9f200a72c9245aee7.obj")


@pytest.fixture(scope="session")
def family(knight: Mesh) -> dict[str, Mesh]:
    """A small homogeneous family: the knight and smooth variants of it."""
    return {f"proto{i}": smooth_variant(knight, i, name=f"proto{i}") for i in range(1, 4)}
