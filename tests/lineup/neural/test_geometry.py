"""Built-in styles, preprocessing and quality metrics against hand-derived values."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from lineup.mesh import Mesh
from lineup.neural import metrics as qm
from lineup.neural.preprocess import normalization, prepare, resample
from lineup.neural.styles import STYLE_NAMES, builtin_style

COUNTS = {"cube": (8, 12), "octahedron": (6, 8), "decahedron": (7, 10), "icosahedron": (12, 20)}


@pytest.mark.parametrize("name", STYLE_NAMES)
def test_builtin_styles_are_closed_outward_polyhedra(name: str) -> None:
    m = builtin_style(name)
    assert (m.n_vertices, m.n_faces) == COUNTS[name]
    tm = m.to_trimesh()
    assert tm.is_watertight and tm.is_winding_consistent
    assert tm.volume > 0  # outward orientation
    assert m.n_vertices - len(tm.edges_unique) + m.n_faces == 2  # Euler, genus 0
    np.testing.assert_allclose(np.linalg.norm(m.vertices, axis=1), 1.0)  # circumradius 1


def test_cubeness_known_answers() -> None:
    cube = builtin_style("cube")
    assert qm.normal_l1(cube.vertices, cube.faces) == pytest.approx(1.0)
    assert qm.cubeness(cube.vertices, cube.faces) == pytest.approx(1.0)
    octa = builtin_style("octahedron")  # every normal is (+-1, +-1, +-1)/sqrt(3)
    assert qm.normal_l1(octa.vertices, octa.faces) == pytest.approx(math.sqrt(3))
    assert qm.cubeness(octa.vertices, octa.faces) == pytest.approx(0.0, abs=1e-12)


def test_triangle_quality_and_flips() -> None:
    eq = np.array([[0, 0, 0], [1, 0, 0], [0.5, math.sqrt(3) / 2, 0]])
    assert qm.triangle_quality(eq, np.array([[0, 1, 2]]))[0] == pytest.approx(1.0)
    # right isoceles: A = 1/2, sum l^2 = 1 + 1 + 2 -> 4 sqrt3 / 2 / 4 = sqrt3 / 2
    ri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]])
    assert qm.triangle_quality(ri, np.array([[0, 1, 2]]))[0] == pytest.approx(math.sqrt(3) / 2)
    sq = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    moved = sq.copy()
    moved[3] = [1.5, -0.5, 0]  # vertex 3 crosses the diagonal: face 1 flips, face 0 not
    assert qm.flipped_faces(sq, sq, f) == 0
    assert qm.flipped_faces(moved, sq, f) == 1


def test_chamfer_hausdorff_of_concentric_spheres() -> None:
    s = trimesh.creation.icosphere(subdivisions=4)
    v, f = np.array(s.vertices), np.array(s.faces)
    # every point of the r=1.1 sphere is 0.1 from the r=1 sphere and vice versa
    ch, hd = qm.chamfer_hausdorff(1.1 * v, f, v, f, n=4000, diag=1.0)
    assert ch == pytest.approx(0.1, abs=0.01)
    assert hd == pytest.approx(0.1, abs=0.02)
    # sampling floor: ~7500 samples on area 4 pi are ~0.04 apart -> mean gap ~0.013
    assert qm.chamfer_hausdorff(v, f, v, f, diag=1.0)[0] < 0.02


def test_normalization_round_trip_and_unit_sphere() -> None:
    rng = np.random.default_rng(0)
    v = rng.normal(size=(50, 3)) * [3, 1, 2] + [10, -4, 7]
    n = normalization(v)
    w = n.apply(v)
    assert np.linalg.norm(w, axis=1).max() == pytest.approx(1.0)
    np.testing.assert_allclose(0.5 * (w.min(0) + w.max(0)), 0, atol=1e-12)
    np.testing.assert_allclose(n.invert(w), v, rtol=1e-12)


def test_resample_sizes() -> None:
    cube = builtin_style("cube")  # 12 faces -> subdivided, then decimated
    v, f = resample(cube.vertices, cube.faces, 2000)
    assert 1600 <= len(f) <= 2200
    # subdividing a flat-faced polyhedron keeps it: still a perfect cube
    assert qm.cubeness(v, f) == pytest.approx(1.0, abs=1e-9)
    s = trimesh.creation.icosphere(subdivisions=5)  # 20480 faces
    p = prepare(Mesh(np.array(s.vertices) * 7, np.array(s.faces)), 2000)
    assert len(p.faces) <= 2000 and len(p.faces) >= 1900
    # quadric vertex placement may bulge a convex surface slightly outwards
    assert p.norm.scale == pytest.approx(7.0, rel=1e-2)
