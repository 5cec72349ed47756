"""The glTF reader's checks (lineup.meshio.formats.gltf): external references refused,
instancing counted before the scene is built, depth bound, sparse accessors, broken documents.

Everything here is refused (or read) from the JSON *before* trimesh builds anything;
details speak of the file (accessor, buffer, extension, limit), never of a Python
exception."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from lineup.errors import MeshError, MeshTooLargeError
from lineup.meshio import MeshLimits, load_mesh, load_scene_meshes
from tests.lineup.meshio.helpers import (
    assert_user_terms,
    error_code,
    glb_bytes,
    gltf_with_uri,
    grid,
    instanced_glb,
    triangle_doc,
)


@pytest.mark.parametrize("uri", ["/etc/passwd", "buffer.bin", "../secret.bin",
                                 "http://127.0.0.1:6379/x", "file:///etc/hosts"])
def test_gltf_external_buffer_refused(uri, tmp_path, monkeypatch):
    # a file that *would* resolve relative to the working directory must not be read
    (tmp_path / "buffer.bin").write_bytes(np.zeros(9, np.float32).tobytes())
    monkeypatch.chdir(tmp_path)
    with pytest.raises(MeshError) as ei:
        load_mesh(gltf_with_uri(uri), "gltf")
    assert error_code(ei) == "external-reference"
    path = tmp_path / "scene.gltf"
    path.write_bytes(gltf_with_uri("buffer.bin"))
    with pytest.raises(MeshError) as ei:  # also when loaded from a path next to it
        load_mesh(path)
    assert error_code(ei) == "external-reference"


def test_gltf_data_uri_accepted():
    import base64

    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    uri = "data:application/octet-stream;base64," + base64.b64encode(pos).decode()
    mesh = load_mesh(gltf_with_uri(uri), "gltf")
    assert mesh.n_vertices == 3 and mesh.n_faces == 1


def test_glb_with_external_buffer_refused():
    """A GLB whose JSON names an outside buffer (no BIN chunk) is refused the same way."""
    doc = json.loads(gltf_with_uri("/etc/passwd"))
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    glb = struct.pack("<III", 0x46546C67, 2, 20 + len(js)) + struct.pack(
        "<II", len(js), 0x4E4F534A) + js
    with pytest.raises(MeshError) as ei:
        load_mesh(glb, "glb")
    assert error_code(ei) == "external-reference"


@pytest.mark.parametrize("data", [b"hello", b"[1, 2]", b'{"meshes": []}'])
def test_gltf_that_is_not_a_gltf_json_document_is_unparseable(data: bytes) -> None:
    # not an "external reference" error: nothing is looked up for a broken document
    with pytest.raises(MeshError) as err:
        load_mesh(data, "gltf")
    assert err.value.code == "unparseable-mesh"
    assert "glTF" in err.value.detail


def test_instanced_nodes_are_counted_before_the_scene_is_built():
    """3 instances of a grid flatten to 3n vertices (census == built); 2000 instances of a
    6082-vertex car are refused from the JSON (12.2 M vertices > the 2 M cap)."""
    from lineup.cars import car
    from lineup.meshio.formats.gltf import census, split_document

    small = grid(6)
    data = instanced_glb(small, 3)
    counts = census(split_document(data, "glb")[0], 10**9, 10**9)
    mesh = load_mesh(data, "glb")
    assert (counts.vertices, counts.faces) == (mesh.n_vertices, mesh.n_faces)
    assert mesh.n_vertices == 3 * small.n_vertices and counts.instances == 3
    # each block is the grid moved by its node's translation (blocks in scene-graph order)
    blocks = mesh.vertices.reshape(3, small.n_vertices, 3)
    shifts = sorted(round(float(b[0, 0] - small.vertices[0, 0])) for b in blocks)
    assert shifts == [0, 3, 6]
    for b in blocks:
        np.testing.assert_allclose(b - (b[0] - small.vertices[0]), small.vertices, atol=1e-5)

    bomb = instanced_glb(car("gt"), 2000)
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
    path.write_bytes(instanced_glb(car("gt"), 2000))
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
    doc = json.loads(gltf_with_uri("data:application/octet-stream;base64," + "A" * 48))
    doc["nodes"] = [{"mesh": 0, "children": [1]}, {"children": [0]}]
    with pytest.raises(MeshError) as ei:
        load_mesh(json.dumps(doc).encode(), "gltf")
    assert "cycle" in ei.value.detail
    assert_user_terms(ei.value)


@pytest.mark.parametrize("depth", [70, 100_000])
def test_deeply_nested_gltf_json_is_a_422(depth):
    # 100 000 levels: json itself recurses too deep; 70: parses, refused by our bound
    doc = b'{"asset": {"version": "2.0"}, "extras": ' + b"[" * depth + b"]" * depth + b"}"
    for data, ft in ((doc, "gltf"), (glb_bytes(json.loads(doc)) if depth < 900 else None,
                                     "glb")):
        if data is None:
            continue
        with pytest.raises(MeshError) as ei:
            load_mesh(data, ft)
        assert ei.value.code == "gltf-too-deep" and ei.value.status == 422
        assert "nested too deeply" in ei.value.detail


def test_accessor_without_buffer_view_reads_as_zeros_per_spec():
    """glTF 2.0: an accessor without bufferView (and without sparse) is all zeros.
    trimesh crashed on this (UnboundLocalError) when the file had no bufferViews at all;
    now it reads, and the all-zero triangle is refused for what it is."""
    with pytest.raises(MeshError) as ei:
        load_mesh(json.dumps(triangle_doc()).encode(), "gltf")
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
    over_zeros = triangle_doc(sparse={
        "count": 2, "indices": {"bufferView": 1, "componentType": 5123},
        "values": {"bufferView": 2}})
    over_zeros.update(buffers=[{"uri": uri, "byteLength": len(blob)}], bufferViews=views)
    mesh = load_mesh(json.dumps(over_zeros).encode(), "gltf")
    np.testing.assert_array_equal(mesh.vertices, base)

    over_base = triangle_doc(bufferView=0, sparse={
        "count": 1, "indices": {"bufferView": 4, "componentType": 5123},
        "values": {"bufferView": 3}})
    over_base.update(buffers=[{"uri": uri, "byteLength": len(blob)}], bufferViews=views)
    mesh = load_mesh(json.dumps(over_base).encode(), "gltf")
    np.testing.assert_array_equal(mesh.vertices, [[0, 0, 0], [5, 0, 0], [0, 1, 0]])


@pytest.mark.parametrize("ext", ["KHR_draco_mesh_compression", "EXT_meshopt_compression"])
def test_compression_named_but_unused_reads_plainly(ext):
    """Draco / meshopt data is decoded (tests/lineup/test_gltf_compression.py, where a
    missing decoder is a 415 naming the extra); a file that only *names* the extension
    reads as the plain file it is."""
    import base64

    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    doc = json.loads(gltf_with_uri("data:application/octet-stream;base64,"
                                   + base64.b64encode(pos).decode()))
    doc["extensionsUsed"] = [ext]
    assert load_mesh(json.dumps(doc).encode(), "gltf").n_vertices == 3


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
    doc = json.loads(gltf_with_uri("data:application/octet-stream;base64," + "A" * 48))
    mutate(doc)
    with pytest.raises(MeshError) as ei:
        load_mesh(json.dumps(doc).encode(), "gltf")
    assert words in ei.value.detail
    assert_user_terms(ei.value)
