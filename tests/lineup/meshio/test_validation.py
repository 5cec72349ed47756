"""Validation (lineup.meshio.validation): the rejection codes of unusable geometry."""

from __future__ import annotations

import numpy as np
import pytest

from lineup.errors import MeshError
from lineup.meshio import Mesh as LMesh
from lineup.meshio import MeshLimits, export_mesh, load_mesh, validate
from tests.lineup.meshio.helpers import error_code, grid, tetra


def test_no_faces():
    with pytest.raises(MeshError) as ei:
        load_mesh(b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "obj")
    assert error_code(ei) == "no-faces"
    with pytest.raises(MeshError) as ei:
        validate(np.zeros((3, 3)), np.zeros((0, 3), dtype=int))
    assert error_code(ei) == "no-faces"


def test_face_index_out_of_range():
    files = {
        "off": b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n",
        "obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 8\n",
    }
    for fmt, data in files.items():
        with pytest.raises(MeshError) as ei:
            load_mesh(data, fmt)
        assert error_code(ei) == "face-index-out-of-range", fmt
    # PLY: the reader passes the indices through; validate() catches them
    bad = LMesh.__new__(LMesh)
    object.__setattr__(bad, "vertices", np.eye(3))
    object.__setattr__(bad, "faces", np.array([[0, 1, 7]]))
    object.__setattr__(bad, "name", "bad")
    with pytest.raises(MeshError) as ei:
        load_mesh(export_mesh(bad, "ply"), "ply")
    assert error_code(ei) == "face-index-out-of-range" and "found 7" in str(ei.value)
    with pytest.raises(MeshError) as ei:
        validate(np.eye(3), np.array([[0, 1, -1]]))
    assert error_code(ei) == "face-index-out-of-range"


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_vertices(bad):
    obj = f"v 0 0 0\nv 1 0 0\nv 0 {bad} 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n".encode()
    with pytest.raises(MeshError) as ei:
        load_mesh(obj, "obj")
    assert error_code(ei) == "non-finite-vertices"
    assert "vertex 2" in str(ei.value)


def test_degenerate_faces_beyond_tolerance():
    """Repairable: :func:`validate` accepts them (the repair drops or reports them);
    ``as_is=True`` keeps the old refusal beyond ``degenerate_tolerance``."""
    mesh = grid(12)  # 242 faces: 0.1 % tolerates 0
    V, F = mesh.vertices.copy(), mesh.faces.copy()
    F[5] = [F[5, 0], F[5, 0], F[5, 1]]  # repeated index
    validate(V, F)
    with pytest.raises(MeshError) as ei:
        validate(V, F, as_is=True)
    assert error_code(ei) == "degenerate-faces" and ei.value.extra["count"] == 1
    validate(V, F, MeshLimits(degenerate_tolerance=0.01), as_is=True)  # 1 of 242 <= 2
    # zero area by collinear distinct vertices, relative to the bounding box
    V2 = V.copy()
    a, b, c = F[7]
    V2[c] = 0.5 * (V2[a] + V2[b])
    validate(V2, mesh.faces)
    with pytest.raises(MeshError) as ei:
        validate(V2, mesh.faces, as_is=True)
    assert error_code(ei) == "degenerate-faces"
    with pytest.raises(MeshError) as ei:
        validate(np.zeros((3, 3)), np.array([[0, 1, 2]]))
    assert error_code(ei) == "degenerate-faces"  # zero extent


def test_degenerate_tolerance_counts():
    """1000 faces, tolerance 0.1 %: one degenerate face passes, two fail."""
    n = 1000
    V = np.c_[np.arange(n + 2.0), np.zeros(n + 2), np.zeros(n + 2)]
    V[1::2, 1] = 1.0  # a zig-zag strip of proper triangles
    F = np.stack([np.arange(n), np.arange(n) + 1, np.arange(n) + 2], axis=1)
    validate(V, F)
    F1 = F.copy()
    F1[10] = [10, 10, 11]
    validate(V, F1, as_is=True)
    F1[20] = [20, 21, 21]
    validate(V, F1)
    with pytest.raises(MeshError) as ei:
        validate(V, F1, as_is=True)
    assert ei.value.code == "degenerate-faces" and ei.value.extra["count"] == 2


def test_duplicate_faces():
    mesh = grid(12)
    F = np.vstack([mesh.faces, mesh.faces[3][[1, 2, 0]]])  # same vertex set, rotated
    validate(mesh.vertices, F)
    with pytest.raises(MeshError) as ei:
        validate(mesh.vertices, F, as_is=True)
    assert error_code(ei) == "duplicate-faces"
    validate(mesh.vertices, F, MeshLimits(degenerate_tolerance=0.01), as_is=True)


def test_coordinates_beyond_the_magnitude_limit_are_refused():
    """A car scaled by 1e150 (issue 9) is refused at the door, naming the limit; the
    limit is the largest |coordinate|, so 1e6 itself passes."""
    t = tetra()
    with pytest.raises(MeshError) as ei:
        validate(t.vertices * 1e150, t.faces)
    assert ei.value.code == "coordinates-out-of-range" and "1e+06" in ei.value.detail
    validate(t.vertices * 1e6, t.faces)
    with pytest.raises(MeshError):
        validate(t.vertices * 2e6, t.faces)
