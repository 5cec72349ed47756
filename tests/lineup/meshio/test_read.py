"""Reading meshes (lineup.meshio.read): vertex order, quad triangulation, topology ids,
round trips through every format, scene members by name, missing and unknown files."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lineup.errors import MeshError
from lineup.mesh import topology_id
from lineup.meshio import export_mesh, load_mesh, load_scene_meshes, report, save_mesh
from tests.lineup.meshio.helpers import error_code, grid, obj_text, tetra


def test_umetani_quads_triangulate_identically(umetani_paths):
    """All six cars: one triangle list, one topology id, and the documented split.

    trimesh splits quad (a, b, c, d) into (a, b, c) and (c, d, a), all first triangles
    then all second ones -- checked against the raw ``f`` lines parsed here by hand.
    """
    meshes = [load_mesh(p) for p in umetani_paths]
    assert len(meshes) == 6
    ref = meshes[0]
    assert ref.n_vertices == 6146 and ref.n_faces == 12288
    for m in meshes[1:]:
        assert np.array_equal(m.faces, ref.faces)
        assert m.topology_id == ref.topology_id
        assert m.geometry_hash != ref.geometry_hash  # different cars
    quads = np.array(
        [
            [int(t.split("/")[0]) - 1 for t in line.split()[1:]]
            for line in umetani_paths[0].read_text().splitlines()
            if line.startswith("f ")
        ]
    )
    assert quads.shape == (6144, 4)
    expected = np.vstack([quads[:, [0, 1, 2]], quads[:, [2, 3, 0]]])
    assert np.array_equal(ref.faces, expected)
    # vertex order = the file's "v" lines, untouched
    first_v = [
        [float(x) for x in line.split()[1:4]]
        for line in umetani_paths[0].read_text().splitlines()[:50]
        if line.startswith("v ")
    ]
    np.testing.assert_array_equal(ref.vertices[: len(first_v)], np.array(first_v))
    rep = report(ref)
    assert rep.watertight and rep.components == 1 and rep.boundary_edges == 0


def test_same_polygons_same_triangles_with_different_positions():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1]])
    polys = [[0, 1, 2, 3], [0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]]
    a = load_mesh(obj_text(V, polys), "obj", name="a")
    b = load_mesh(obj_text(V * 2.0 + 0.3, polys), "obj", name="b")
    assert np.array_equal(a.faces, b.faces) and a.topology_id == b.topology_id
    assert a.n_faces == 6  # the quad became two triangles
    c = load_mesh(obj_text(V, [[1, 2, 3, 0]] + polys[1:]), "obj")  # quad started elsewhere
    assert c.topology_id != a.topology_id


def test_topology_id_depends_on_faces_and_vertex_count():
    F = np.array([[0, 1, 2]])
    assert topology_id(F, 3) == topology_id(F.copy(), 3)
    assert topology_id(F, 3) != topology_id(F, 4)
    assert topology_id(F, 3) != topology_id(F[:, [1, 2, 0]], 3)


@pytest.mark.parametrize("fmt", ["obj", "ply", "off", "glb"])
def test_round_trip_keeps_vertex_order(fmt, tmp_path):
    mesh = grid()
    data = export_mesh(mesh, fmt)
    back = load_mesh(data, fmt)
    assert np.array_equal(back.faces, mesh.faces)
    if fmt in ("ply", "glb"):  # binary float32: exactly the float32 values
        np.testing.assert_array_equal(back.vertices, mesh.vertices.astype(np.float32))
    else:  # 9 significant digits: float32-exact text
        np.testing.assert_allclose(back.vertices, mesh.vertices, rtol=1e-8, atol=1e-12)
    path = save_mesh(mesh, tmp_path / f"out.{fmt}")
    again = load_mesh(path)
    assert np.array_equal(again.faces, mesh.faces) and again.name == "out"


def test_umetani_round_trip_obj_glb(umetani_paths):
    mesh = load_mesh(umetani_paths[0])
    for fmt in ("obj", "glb", "ply", "off"):
        back = load_mesh(export_mesh(mesh, fmt), fmt)
        assert back.topology_id == mesh.topology_id
        np.testing.assert_allclose(back.vertices, mesh.vertices, atol=1e-6 * mesh.diagonal)


def test_scene_meshes_by_name():
    from lineup.gltf import lineup_to_glb
    from lineup.mesh import LineupMember

    a, b = tetra(), grid()
    glb = lineup_to_glb([LineupMember("a", a), LineupMember("b", b)])
    meshes = load_scene_meshes(glb, "glb")
    assert set(meshes) == {"a", "b"}
    np.testing.assert_array_equal(meshes["b"].vertices, b.vertices.astype(np.float32))
    assert np.array_equal(meshes["b"].faces, b.faces)
    merged = load_mesh(glb, "glb")  # concatenated, never merged
    assert merged.n_vertices == a.n_vertices + b.n_vertices


@settings(max_examples=15, deadline=None)
@given(st.integers(min_value=3, max_value=9), st.integers(min_value=0, max_value=10_000))
def test_obj_round_trip_property(n, seed):
    mesh = grid(n, seed)
    back = load_mesh(export_mesh(mesh, "obj"), "obj")
    assert back.topology_id == mesh.topology_id
    np.testing.assert_allclose(back.vertices, mesh.vertices, rtol=1e-8, atol=1e-12)


def test_unsupported_and_missing(tmp_path):
    with pytest.raises(MeshError) as ei:
        load_mesh(tmp_path / "x.fbx")
    assert error_code(ei) == "unsupported-format"
    with pytest.raises(MeshError) as ei:
        load_mesh(tmp_path / "nope.obj")
    assert error_code(ei) == "not-found"
    with pytest.raises(MeshError) as ei:
        load_mesh(b"", "obj")
    assert error_code(ei) == "unparseable-mesh"
    with pytest.raises(MeshError) as ei:
        export_mesh(tetra(), "fbx")
    assert error_code(ei) == "unsupported-format"


def test_mesh_is_immutable_and_with_vertices_checks_shape():
    m = tetra()
    with pytest.raises(ValueError):
        m.vertices[0, 0] = 5.0
    with pytest.raises(MeshError):
        m.with_vertices(np.zeros((3, 3)))
    m2 = m.with_vertices(m.vertices * 2)
    assert m2.topology_id == m.topology_id and m2.geometry_hash != m.geometry_hash
    assert m2.diagonal == pytest.approx(2 * m.diagonal)
