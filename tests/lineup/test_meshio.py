"""Mesh input/output: vertex order, quad triangulation, topology ids, rejection codes."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lineup.errors import LineupInputError, MeshError, MeshTooLargeError
from lineup.mesh import topology_id
from lineup.meshio import Mesh as LMesh
from lineup.meshio import (
    MeshLimits,
    export_mesh,
    load_mesh,
    load_scene_meshes,
    report,
    save_mesh,
    validate,
)


def _tetra() -> LMesh:
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return LMesh(V, F, "tetra")


def _grid(n: int = 12, seed: int = 0) -> LMesh:
    """A jittered open grid with a scrambled vertex order (order must survive I/O)."""
    rng = np.random.default_rng(seed)
    ij = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2)
    V = np.c_[ij + rng.uniform(-0.2, 0.2, ij.shape), rng.normal(0, 0.1, len(ij))]
    idx = lambda i, j: i * n + j  # noqa: E731
    F = []
    for i in range(n - 1):
        for j in range(n - 1):
            F += [(idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)), (idx(i, j), idx(i + 1, j + 1),
                                                                  idx(i, j + 1))]
    perm = rng.permutation(len(V))
    inv = np.argsort(perm)
    return LMesh(V[perm], inv[np.asarray(F)], "grid")


def _obj_text(V: np.ndarray, polys: list[list[int]]) -> bytes:
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in V]
    lines += ["f " + " ".join(str(i + 1) for i in p) for p in polys]
    return ("\n".join(lines) + "\n").encode()


# --------------------------------------------------------------------------- family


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
    a = load_mesh(_obj_text(V, polys), "obj", name="a")
    b = load_mesh(_obj_text(V * 2.0 + 0.3, polys), "obj", name="b")
    assert np.array_equal(a.faces, b.faces) and a.topology_id == b.topology_id
    assert a.n_faces == 6  # the quad became two triangles
    c = load_mesh(_obj_text(V, [[1, 2, 3, 0]] + polys[1:]), "obj")  # quad started elsewhere
    assert c.topology_id != a.topology_id


def test_topology_id_depends_on_faces_and_vertex_count():
    F = np.array([[0, 1, 2]])
    assert topology_id(F, 3) == topology_id(F.copy(), 3)
    assert topology_id(F, 3) != topology_id(F, 4)
    assert topology_id(F, 3) != topology_id(F[:, [1, 2, 0]], 3)


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("fmt", ["obj", "ply", "off", "glb"])
def test_round_trip_keeps_vertex_order(fmt, tmp_path):
    mesh = _grid()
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


def test_stl_round_trip_geometry():
    """STL has no shared vertices: three per triangle, in face order."""
    mesh = _tetra()
    back = load_mesh(export_mesh(mesh, "stl"), "stl")
    assert back.n_faces == 4 and back.n_vertices == 12
    np.testing.assert_allclose(back.vertices[back.faces], mesh.vertices[mesh.faces], atol=1e-6)


def test_umetani_round_trip_obj_glb(umetani_paths):
    mesh = load_mesh(umetani_paths[0])
    for fmt in ("obj", "glb", "ply", "off"):
        back = load_mesh(export_mesh(mesh, fmt), fmt)
        assert back.topology_id == mesh.topology_id
        np.testing.assert_allclose(back.vertices, mesh.vertices, atol=1e-6 * mesh.diagonal)


def test_scene_meshes_by_name():
    from lineup.gltf import lineup_to_glb
    from lineup.mesh import LineupMember

    a, b = _tetra(), _grid()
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
    mesh = _grid(n, seed)
    back = load_mesh(export_mesh(mesh, "obj"), "obj")
    assert back.topology_id == mesh.topology_id
    np.testing.assert_allclose(back.vertices, mesh.vertices, rtol=1e-8, atol=1e-12)


# --------------------------------------------------------------------------- rejections


def _code(exc_info: pytest.ExceptionInfo) -> str:
    assert isinstance(exc_info.value, LineupInputError)
    return exc_info.value.code


def test_no_faces():
    with pytest.raises(MeshError) as ei:
        load_mesh(b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "obj")
    assert _code(ei) == "no-faces"
    with pytest.raises(MeshError) as ei:
        validate(np.zeros((3, 3)), np.zeros((0, 3), dtype=int))
    assert _code(ei) == "no-faces"


def test_face_index_out_of_range():
    files = {
        "off": b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n",
        "obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 8\n",
    }
    for fmt, data in files.items():
        with pytest.raises(MeshError) as ei:
            load_mesh(data, fmt)
        assert _code(ei) == "face-index-out-of-range", fmt
    # PLY: the reader passes the indices through; validate() catches them
    bad = LMesh.__new__(LMesh)
    object.__setattr__(bad, "vertices", np.eye(3))
    object.__setattr__(bad, "faces", np.array([[0, 1, 7]]))
    object.__setattr__(bad, "name", "bad")
    with pytest.raises(MeshError) as ei:
        load_mesh(export_mesh(bad, "ply"), "ply")
    assert _code(ei) == "face-index-out-of-range" and "found 7" in str(ei.value)
    with pytest.raises(MeshError) as ei:
        validate(np.eye(3), np.array([[0, 1, -1]]))
    assert _code(ei) == "face-index-out-of-range"


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_vertices(bad):
    obj = f"v 0 0 0\nv 1 0 0\nv 0 {bad} 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n".encode()
    with pytest.raises(MeshError) as ei:
        load_mesh(obj, "obj")
    assert _code(ei) == "non-finite-vertices"
    assert "vertex 2" in str(ei.value)


def test_degenerate_faces_beyond_tolerance():
    mesh = _grid(12)  # 242 faces: 0.1 % tolerates 0
    V, F = mesh.vertices.copy(), mesh.faces.copy()
    F[5] = [F[5, 0], F[5, 0], F[5, 1]]  # repeated index
    with pytest.raises(MeshError) as ei:
        validate(V, F)
    assert _code(ei) == "degenerate-faces" and ei.value.extra["count"] == 1
    validate(V, F, MeshLimits(degenerate_tolerance=0.01))  # 1 of 242 <= 2: accepted
    # zero area by collinear distinct vertices, relative to the bounding box
    V2 = V.copy()
    a, b, c = F[7]
    V2[c] = 0.5 * (V2[a] + V2[b])
    with pytest.raises(MeshError) as ei:
        validate(V2, mesh.faces)
    assert _code(ei) == "degenerate-faces"
    with pytest.raises(MeshError) as ei:
        validate(np.zeros((3, 3)), np.array([[0, 1, 2]]))
    assert _code(ei) == "degenerate-faces"  # zero extent


def test_degenerate_tolerance_counts():
    """1000 faces, tolerance 0.1 %: one degenerate face passes, two fail."""
    n = 1000
    V = np.c_[np.arange(n + 2.0), np.zeros(n + 2), np.zeros(n + 2)]
    V[1::2, 1] = 1.0  # a zig-zag strip of proper triangles
    F = np.stack([np.arange(n), np.arange(n) + 1, np.arange(n) + 2], axis=1)
    validate(V, F)
    F1 = F.copy()
    F1[10] = [10, 10, 11]
    validate(V, F1)
    F1[20] = [20, 21, 21]
    with pytest.raises(MeshError) as ei:
        validate(V, F1)
    assert ei.value.code == "degenerate-faces" and ei.value.extra["count"] == 2


def test_duplicate_faces():
    mesh = _grid(12)
    F = np.vstack([mesh.faces, mesh.faces[3][[1, 2, 0]]])  # same vertex set, rotated
    with pytest.raises(MeshError) as ei:
        validate(mesh.vertices, F)
    assert _code(ei) == "duplicate-faces"
    validate(mesh.vertices, F, MeshLimits(degenerate_tolerance=0.01))


def test_vertex_and_face_caps():
    data = export_mesh(_grid(12), "obj")  # 144 vertices, 242 faces
    with pytest.raises(MeshTooLargeError) as ei:
        load_mesh(data, "obj", limits=MeshLimits(max_vertices=143))
    assert _code(ei) == "mesh-too-large" and ei.value.status == 413
    assert ei.value.extra["limit"] == 143
    with pytest.raises(MeshTooLargeError):
        load_mesh(data, "obj", limits=MeshLimits(max_faces=241))
    load_mesh(data, "obj", limits=MeshLimits(max_vertices=144, max_faces=242))


def test_truncated_glb():
    glb = export_mesh(_grid(), "glb")
    cut = glb[:-64]
    with pytest.raises(MeshError) as ei:
        load_mesh(cut, "glb")
    assert _code(ei) == "unparseable-mesh" and "truncated" in str(ei.value)
    # header patched to the cut length: the chunk itself is short now
    patched = cut[:8] + struct.pack("<I", len(cut)) + cut[12:]
    with pytest.raises(MeshError) as ei:
        load_mesh(patched, "glb")
    assert _code(ei) == "unparseable-mesh"


@pytest.mark.parametrize("fmt", ["obj", "ply", "stl", "off", "glb", "gltf"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_bytes(fmt, seed):
    data = np.random.default_rng(seed).bytes(3000)
    with pytest.raises(MeshError) as ei:
        load_mesh(data, fmt)
    assert _code(ei) == "unparseable-mesh"


def test_binary_inside_obj():
    """Valid-looking text followed by binary garbage (NUL bytes) is refused."""
    good = export_mesh(_tetra(), "obj")
    with pytest.raises(MeshError) as ei:
        load_mesh(good + b"\x00\x01\x02" * 50, "obj")
    assert _code(ei) == "unparseable-mesh"
    # a Latin-1 comment is still text
    latin = b"# mod\xe8le\n" + good
    assert load_mesh(latin, "obj").n_faces == 4


def _gltf_with_uri(uri: str) -> bytes:
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"uri": uri, "byteLength": 36}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 36}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
             "min": [0, 0, 0], "max": [1, 1, 0]}
        ],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}],
        "scenes": [{"nodes": [0]}],
        "scene": 0,
    }
    return json.dumps(doc).encode()


@pytest.mark.parametrize("uri", ["/etc/passwd", "buffer.bin", "../secret.bin",
                                 "http://127.0.0.1:6379/x", "file:///etc/hosts"])
def test_gltf_external_buffer_refused(uri, tmp_path, monkeypatch):
    # a file that *would* resolve relative to the working directory must not be read
    (tmp_path / "buffer.bin").write_bytes(np.zeros(9, np.float32).tobytes())
    monkeypatch.chdir(tmp_path)
    with pytest.raises(MeshError) as ei:
        load_mesh(_gltf_with_uri(uri), "gltf")
    assert _code(ei) == "external-reference"
    path = tmp_path / "scene.gltf"
    path.write_bytes(_gltf_with_uri("buffer.bin"))
    with pytest.raises(MeshError) as ei:  # also when loaded from a path next to it
        load_mesh(path)
    assert _code(ei) == "external-reference"


def test_gltf_data_uri_accepted():
    import base64

    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    uri = "data:application/octet-stream;base64," + base64.b64encode(pos).decode()
    mesh = load_mesh(_gltf_with_uri(uri), "gltf")
    assert mesh.n_vertices == 3 and mesh.n_faces == 1


def test_unsupported_and_missing(tmp_path):
    with pytest.raises(MeshError) as ei:
        load_mesh(tmp_path / "x.fbx")
    assert _code(ei) == "unsupported-format"
    with pytest.raises(MeshError) as ei:
        load_mesh(tmp_path / "nope.obj")
    assert _code(ei) == "not-found"
    with pytest.raises(MeshError) as ei:
        load_mesh(b"", "obj")
    assert _code(ei) == "unparseable-mesh"
    with pytest.raises(MeshError) as ei:
        export_mesh(_tetra(), "fbx")
    assert _code(ei) == "unsupported-format"


def test_mesh_is_immutable_and_with_vertices_checks_shape():
    m = _tetra()
    with pytest.raises(ValueError):
        m.vertices[0, 0] = 5.0
    with pytest.raises(MeshError):
        m.with_vertices(np.zeros((3, 3)))
    m2 = m.with_vertices(m.vertices * 2)
    assert m2.topology_id == m.topology_id and m2.geometry_hash != m.geometry_hash
    assert m2.diagonal == pytest.approx(2 * m.diagonal)


def test_glb_with_external_buffer_refused():
    """A GLB whose JSON names an outside buffer (no BIN chunk) is refused the same way."""
    doc = json.loads(_gltf_with_uri("/etc/passwd"))
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    glb = struct.pack("<III", 0x46546C67, 2, 20 + len(js)) + struct.pack(
        "<II", len(js), 0x4E4F534A) + js
    with pytest.raises(MeshError) as ei:
        load_mesh(glb, "glb")
    assert _code(ei) == "external-reference"


@pytest.mark.parametrize("data", [b"hello", b"[1, 2]", b'{"meshes": []}'])
def test_gltf_that_is_not_a_gltf_json_document_is_unparseable(data: bytes) -> None:
    # not an "external reference" error: nothing is looked up for a broken document
    with pytest.raises(MeshError) as err:
        load_mesh(data, "gltf")
    assert err.value.code == "unparseable-mesh"
    assert "glTF" in err.value.detail


def test_over_cap_header_is_refused_before_parsing() -> None:
    """A PLY header claiming 3M vertices is a 413 naming the cap, not a parse attempt.

    The body is empty, so a parser would fail with ``unparseable-mesh``: getting
    ``mesh-too-large`` proves the check ran on the header, before any allocation.
    """
    from lineup.meshio import estimate_load_bytes

    head = (b"ply\nformat binary_little_endian 1.0\nelement vertex 3000000\n"
            b"property float x\nproperty float y\nproperty float z\n"
            b"element face 6000000\nproperty list uchar int vertex_indices\nend_header\n")
    with pytest.raises(MeshError) as ei:
        load_mesh(head, "ply")
    assert _code(ei) == "mesh-too-large" and ei.value.status == 413
    assert "2000000" in str(ei.value) and "GB" in str(ei.value)
    assert ei.value.extra["limit"] == 2_000_000
    # 96 B per vertex + 192 B per face (see estimate_load_bytes)
    assert ei.value.extra["estimated_bytes"] == estimate_load_bytes(3_000_000, 6_000_000)
    assert estimate_load_bytes(3_000_000, 6_000_000) == 96 * 3_000_000 + 192 * 6_000_000
    # the memory budget is checked the same way
    with pytest.raises(MeshError) as ei:
        load_mesh(head, "ply", limits=MeshLimits(max_vertices=10**8, max_faces=10**8,
                                                 max_memory_bytes=10**9))
    assert _code(ei) == "mesh-too-large" and "would need about" in str(ei.value)
