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


# --------------------------------------------------------------------------- hostile uploads
#
# Everything below is refused (or read) from the JSON and headers *before* trimesh builds
# anything; details speak of the file (accessor, buffer, extension, limit), never of a
# Python exception.

_PYTHON_WORDS = ("Error:", "Traceback", "KeyError", "UnboundLocalError", "object has no",
                 "local variable", "NoneType")


def _assert_user_terms(err: MeshError) -> None:
    assert not any(w in err.detail for w in _PYTHON_WORDS), err.detail


def _glb_bytes(doc: dict, binary: bytes = b"") -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    binary += b"\0" * (-len(binary) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    if binary:
        body += struct.pack("<II", len(binary), 0x004E4942) + binary
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body


def _instanced_glb(mesh: LMesh, n_nodes: int) -> bytes:
    """One glTF mesh, ``n_nodes`` nodes instancing it side by side."""
    pos = mesh.vertices.astype("<f4").tobytes()
    ind = mesh.faces.astype("<u4").tobytes()
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": len(pos) + len(ind)}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(pos)},
                        {"buffer": 0, "byteOffset": len(pos), "byteLength": len(ind)}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": mesh.n_vertices, "type": "VEC3",
             "min": mesh.vertices.min(0).tolist(), "max": mesh.vertices.max(0).tolist()},
            {"bufferView": 1, "componentType": 5125, "count": 3 * mesh.n_faces,
             "type": "SCALAR"},
        ],
        "meshes": [{"name": "car", "primitives": [{"attributes": {"POSITION": 0},
                                                    "indices": 1}]}],
        "nodes": [{"mesh": 0, "translation": [3.0 * i, 0, 0]} for i in range(n_nodes)],
        "scenes": [{"nodes": list(range(n_nodes))}],
        "scene": 0,
    }
    return _glb_bytes(doc, pos + ind)


def test_instanced_nodes_are_counted_before_the_scene_is_built():
    """3 instances of a grid flatten to 3n vertices (census == built); 2000 instances of a
    6082-vertex car are refused from the JSON (12.2 M vertices > the 2 M cap)."""
    from lineup.cars import car
    from lineup.meshio.formats.gltf import census, split_document

    grid = _grid(6)
    data = _instanced_glb(grid, 3)
    counts = census(split_document(data, "glb")[0], 10**9, 10**9)
    mesh = load_mesh(data, "glb")
    assert (counts.vertices, counts.faces) == (mesh.n_vertices, mesh.n_faces)
    assert mesh.n_vertices == 3 * grid.n_vertices and counts.instances == 3
    # each block is the grid moved by its node's translation (blocks in scene-graph order)
    blocks = mesh.vertices.reshape(3, grid.n_vertices, 3)
    shifts = sorted(round(float(b[0, 0] - grid.vertices[0, 0])) for b in blocks)
    assert shifts == [0, 3, 6]
    for b in blocks:
        np.testing.assert_allclose(b - (b[0] - grid.vertices[0]), grid.vertices, atol=1e-5)

    bomb = _instanced_glb(car("gt"), 2000)
    assert len(bomb) < 400_000
    with pytest.raises(MeshTooLargeError) as ei:
        load_mesh(bomb, "glb")
    assert "instanced" in ei.value.detail and str(MeshLimits().max_vertices) in ei.value.detail
    with pytest.raises(MeshTooLargeError):
        load_scene_meshes(bomb, "glb")


def test_instancing_bomb_costs_no_memory(tmp_path):
    """Peak RSS growth of refusing the 2000-instance GLB, in a fresh interpreter: the
    flattened scene would be 2000 x 6082 x 3 float64 = 292 MB; we allow 50 MB."""
    import subprocess
    import sys

    from lineup.cars import car

    path = tmp_path / "bomb.glb"
    path.write_bytes(_instanced_glb(car("gt"), 2000))
    script = (
        "import resource, sys\n"
        "from lineup.meshio import load_mesh\n"
        "from lineup.errors import MeshTooLargeError\n"
        "data = open(sys.argv[1], 'rb').read()\n"
        "r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "try:\n    load_mesh(data, 'glb')\nexcept MeshTooLargeError:\n    pass\n"
        "print((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - r0) * 1024)\n"
    )
    out = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True,
                         check=True, text=True)
    assert int(out.stdout.split()[-1]) < 50 * 2**20


def test_scene_graph_cycle_is_refused_by_name():
    doc = json.loads(_gltf_with_uri("data:application/octet-stream;base64," + "A" * 48))
    doc["nodes"] = [{"mesh": 0, "children": [1]}, {"children": [0]}]
    with pytest.raises(MeshError) as ei:
        load_mesh(json.dumps(doc).encode(), "gltf")
    assert "cycle" in ei.value.detail
    _assert_user_terms(ei.value)


@pytest.mark.parametrize("depth", [70, 100_000])
def test_deeply_nested_gltf_json_is_a_422(depth):
    # 100 000 levels: json itself recurses too deep; 70: parses, refused by our bound
    doc = b'{"asset": {"version": "2.0"}, "extras": ' + b"[" * depth + b"]" * depth + b"}"
    for data, ft in ((doc, "gltf"), (_glb_bytes(json.loads(doc)) if depth < 900 else None,
                                     "glb")):
        if data is None:
            continue
        with pytest.raises(MeshError) as ei:
            load_mesh(data, ft)
        assert ei.value.code == "gltf-too-deep" and ei.value.status == 422
        assert "nested too deeply" in ei.value.detail


def _triangle_doc(**accessor) -> dict:
    doc = {
        "asset": {"version": "2.0"},
        "accessors": [{"componentType": 5126, "count": 3, "type": "VEC3", **accessor}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}],
        "scenes": [{"nodes": [0]}],
    }
    return doc


def test_accessor_without_buffer_view_reads_as_zeros_per_spec():
    """glTF 2.0: an accessor without bufferView (and without sparse) is all zeros.
    trimesh crashed on this (UnboundLocalError) when the file had no bufferViews at all;
    now it reads, and the all-zero triangle is refused for what it is."""
    with pytest.raises(MeshError) as ei:
        load_mesh(json.dumps(_triangle_doc()).encode(), "gltf")
    assert ei.value.code == "degenerate-faces" and "coincide" in ei.value.detail


def test_sparse_accessors_are_densified():
    """Sparse over zeros (no bufferView) and sparse over a base view: the positions are
    the base with ``values`` written at ``indices`` (glTF 2.0 §3.6.2.3)."""
    import base64

    base = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    new1 = np.array([5, 0, 0], np.float32)
    idx = np.array([1, 2], np.uint16).tobytes()
    vals = np.array([[1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    blob = base.tobytes() + idx + vals + new1.tobytes() + np.array([1], np.uint16).tobytes()
    uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    views = [{"buffer": 0, "byteOffset": 0, "byteLength": 36},
             {"buffer": 0, "byteOffset": 36, "byteLength": 4},
             {"buffer": 0, "byteOffset": 40, "byteLength": 24},
             {"buffer": 0, "byteOffset": 64, "byteLength": 12},
             {"buffer": 0, "byteOffset": 76, "byteLength": 2}]
    over_zeros = _triangle_doc(sparse={
        "count": 2, "indices": {"bufferView": 1, "componentType": 5123},
        "values": {"bufferView": 2}})
    over_zeros.update(buffers=[{"uri": uri, "byteLength": len(blob)}], bufferViews=views)
    mesh = load_mesh(json.dumps(over_zeros).encode(), "gltf")
    np.testing.assert_array_equal(mesh.vertices, base)

    over_base = _triangle_doc(bufferView=0, sparse={
        "count": 1, "indices": {"bufferView": 4, "componentType": 5123},
        "values": {"bufferView": 3}})
    over_base.update(buffers=[{"uri": uri, "byteLength": len(blob)}], bufferViews=views)
    mesh = load_mesh(json.dumps(over_base).encode(), "gltf")
    np.testing.assert_array_equal(mesh.vertices, [[0, 0, 0], [5, 0, 0], [0, 1, 0]])


@pytest.mark.parametrize("ext", ["KHR_draco_mesh_compression", "EXT_meshopt_compression"])
def test_compressed_gltf_is_refused_by_name(ext):
    doc = json.loads(_gltf_with_uri("data:application/octet-stream;base64," + "A" * 48))
    doc["extensionsUsed"] = [ext]
    with pytest.raises(MeshError) as ei:
        load_mesh(json.dumps(doc).encode(), "gltf")
    assert ei.value.code == "unsupported-gltf-feature" and ext in ei.value.detail


@pytest.mark.parametrize(
    ("mutate", "words"),
    [
        (lambda d: d["buffers"][0].pop("uri"), "buffer 0 has no 'uri'"),
        (lambda d: d["accessors"][0].update(count=1000), "accessor 0 needs"),
        (lambda d: d["bufferViews"][0].update(byteLength=400), "buffer view 0 spans"),
        (lambda d: d["meshes"][0]["primitives"][0]["attributes"].update(POSITION=7),
         "POSITION refers to 7"),
        (lambda d: d["accessors"][0].update(componentType=1), "unknown componentType"),
        (lambda d: d["nodes"][0].update(mesh=3), "node 0 refers to 3"),
    ],
)
def test_broken_gltf_is_described_in_the_files_terms(mutate, words):
    doc = json.loads(_gltf_with_uri("data:application/octet-stream;base64," + "A" * 48))
    mutate(doc)
    with pytest.raises(MeshError) as ei:
        load_mesh(json.dumps(doc).encode(), "gltf")
    assert words in ei.value.detail
    _assert_user_terms(ei.value)


@pytest.mark.parametrize(
    ("ft", "data"),
    [
        ("obj", b"v 0 0 0\n" * 11 + b"f 1 2 3\n"),
        ("off", b"OFF\n# a comment\n11 1 0\n" + b"0 0 0\n" * 11 + b"3 0 1 2\n"),
        ("ply", b"ply\nformat ascii 1.0\nelement vertex 11\nproperty float x\n"
                b"property float y\nproperty float z\nelement face 1\n"
                b"property list uchar int vertex_indices\nend_header\n"
                + b"0 0 0\n" * 11 + b"3 0 1 2\n"),
    ],
)
def test_text_headers_are_counted_before_parsing(ft, data):
    with pytest.raises(MeshTooLargeError) as ei:
        load_mesh(data, ft, limits=MeshLimits(max_vertices=10))
    assert "11 vertices" in ei.value.detail


def test_truncated_binary_ply_header_is_refused_before_parsing():
    data = (b"ply\nformat binary_little_endian 1.0\nelement vertex 100000\n"
            b"property float x\nproperty float y\nproperty float z\nend_header\n" + b"\0" * 64)
    with pytest.raises(MeshError) as ei:
        load_mesh(data, "ply")
    assert ei.value.code == "unparseable-mesh" and "truncated PLY" in ei.value.detail


@pytest.mark.parametrize("ft", ["obj", "off", "ply", "glb", "stl"])
def test_parse_failures_never_show_library_exceptions(ft):
    junk = {"obj": b"v 1 2\nf 1 2 x\n", "off": b"OFF\n3 1 0\n0 0\n",
            "ply": b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\nq\n",
            "glb": _glb_bytes({"asset": {"version": "2.0"}, "meshes": 5}),
            "stl": b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0\nendsolid\n"}[ft]
    with pytest.raises(MeshError) as ei:
        load_mesh(junk, ft)
    _assert_user_terms(ei.value)


def _big_obj(path, side: int) -> int:
    """An OBJ of a side x side grid with normals, texture coordinates and full-precision
    coordinates: ~250 bytes per vertex, the kind of file an exporter writes."""
    ij = np.stack(np.meshgrid(np.arange(side), np.arange(side), indexing="ij"), -1)
    ij = ij.reshape(-1, 2).astype(float)
    V = np.c_[ij + 0.123456789012345, np.sin(ij[:, 0]) * 0.1]
    k = (np.arange(side - 1)[:, None] * side + np.arange(side - 1)[None, :]).ravel() + 1
    with open(path, "w") as fh:
        np.savetxt(fh, V, fmt="v %.17g %.17g %.17g")
        np.savetxt(fh, np.tile([0.57735026918962573] * 3, (len(V), 1)), fmt="vn %.17g %.17g %.17g")
        np.savetxt(fh, V[:, :2] / side, fmt="vt %.17g %.17g")
        tri = np.r_[np.c_[k, k + side, k + side + 1], np.c_[k, k + side + 1, k + 1]]
        np.savetxt(fh, np.repeat(tri, 3, axis=1), fmt="f %d/%d/%d %d/%d/%d %d/%d/%d")
    return path.stat().st_size


def test_isolated_parse_bounds_the_callers_memory(tmp_path):
    """A 20 MB OBJ parsed in the capped child: same mesh as in-process, and the caller's
    peak RSS grows by less than 4 x the file + 200 MB (the service's bound) -- in fact by
    about one copy of the file, since only the arrays come back."""
    import subprocess
    import sys

    path = tmp_path / "big.obj"
    size = _big_obj(path, 250)
    script = (
        "import resource, sys\n"
        "from lineup.meshio import load_mesh, MeshLimits\n"
        "data = open(sys.argv[1], 'rb').read()\n"
        "r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "m = load_mesh(data, 'obj', limits=MeshLimits(isolate_above_bytes=1 << 20))\n"
        "print(m.n_vertices, m.n_faces, m.geometry_hash,"
        " (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - r0) * 1024)\n"
    )
    out = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True,
                         check=True, text=True).stdout.split()
    ref = load_mesh(path)
    assert (int(out[0]), int(out[1]), out[2]) == (ref.n_vertices, ref.n_faces, ref.geometry_hash)
    assert int(out[3]) <= 4 * size + 200 * 2**20


def test_isolated_parse_over_its_memory_budget_is_a_422(tmp_path):
    path = tmp_path / "big.obj"
    _big_obj(path, 250)
    limits = MeshLimits(isolate_above_bytes=1 << 20, parse_memory_bytes=8 * 2**20)
    with pytest.raises(MeshError) as ei:
        load_mesh(path.read_bytes(), "obj", limits=limits)
    assert ei.value.code == "mesh-too-complex" and "8 MiB" in ei.value.detail
    # errors found in the child come back as themselves
    with pytest.raises(MeshTooLargeError):
        load_mesh(path.read_bytes(), "obj",
                  limits=MeshLimits(max_vertices=1000, isolate_above_bytes=1 << 20))


def test_coordinates_beyond_the_magnitude_limit_are_refused():
    """A car scaled by 1e150 (issue 9) is refused at the door, naming the limit; the
    limit is the largest |coordinate|, so 1e6 itself passes."""
    t = _tetra()
    with pytest.raises(MeshError) as ei:
        validate(t.vertices * 1e150, t.faces)
    assert ei.value.code == "coordinates-out-of-range" and "1e+06" in ei.value.detail
    validate(t.vertices * 1e6, t.faces)
    with pytest.raises(MeshError):
        validate(t.vertices * 2e6, t.faces)
