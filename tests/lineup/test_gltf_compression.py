"""Compressed glTF in and out (lineup.gltf_compression, lineup.meshio.formats.gltf.decode).

Out: ``compression="meshopt"|"draco"`` on the line-up and member writers passes the
Khronos validator, reads back (our own decoder) within the quantization step, keeps the
vertex order and the faces (topology id), and meshopt shrinks the built-in five-member
line-up to a quarter of its bytes or less. In: Draco (both of Draco's encoders) and
meshopt files made outside the writer are decoded before trimesh, within their
quantization step; without the decoders a compressed file is a 415 naming the extra.
"""

from __future__ import annotations

import json
import struct
import sys

import numpy as np
import pytest

from lineup.cars import PROTOTYPE_NAMES, car
from lineup.errors import LineupInputError, MeshError
from lineup.gltf import lineup_to_glb, mesh_to_glb, read_glb_json, recompress_glb
from lineup.mesh import LineupMember, Mesh
from lineup.meshio import MeshLimits, load_mesh, load_scene_meshes
from tests.gltf_validator import require_validator, validate_glb

DracoPy = pytest.importorskip("DracoPy")
meshopt = pytest.importorskip("meshopt")

#: the issue's bound: geometry within 1e-4 of the bounding-box diagonal
TOLERANCE = 1e-4


def _members(colors: bool = False) -> list[LineupMember]:
    src = car("sedan") if colors else None
    return [LineupMember(n, car(n), source_mesh=src) for n in PROTOTYPE_NAMES]


def _diag(V: np.ndarray) -> float:
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


def _glb(doc: dict, binary: bytes) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    binary += b"\0" * (-len(binary) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    body += struct.pack("<II", len(binary), 0x004E4942) + binary
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body


# ------------------------------------------------------------------------------ output


@pytest.mark.parametrize("compression", ["meshopt", "draco"])
def test_compressed_lineup_is_valid_and_reads_back_within_the_step(compression):
    require_validator()
    members = _members(colors=True)
    glb = lineup_to_glb(members, compression=compression, displacement_colors=True)
    report = validate_glb(glb)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:5]
    doc = read_glb_json(glb)
    ext = {"meshopt": "EXT_meshopt_compression", "draco": "KHR_draco_mesh_compression"}
    assert ext[compression] in doc["extensionsRequired"]
    if compression == "meshopt":
        assert "KHR_mesh_quantization" in doc["extensionsRequired"]
        fallback = doc["buffers"][1]
        assert "uri" not in fallback and fallback["extensions"][ext["meshopt"]]["fallback"]
    # names, order and extras of the uncompressed file
    plain = read_glb_json(lineup_to_glb(members, displacement_colors=True))
    roots = [doc["nodes"][i] for i in doc["scenes"][0]["nodes"]]
    assert [n["name"] for n in roots] == list(PROTOTYPE_NAMES)
    assert [n["extras"] for n in roots] == [doc_n["extras"] for doc_n in
                                           (plain["nodes"][i] for i in plain["scenes"][0]["nodes"])]
    assert doc["scenes"][0]["extras"] == plain["scenes"][0]["extras"]
    got = load_scene_meshes(glb, "glb")
    for m in members:
        V = m.mesh.vertices
        err = np.abs(got[m.name].vertices - V).max() / _diag(V)
        assert err <= TOLERANCE, (m.name, err)
        np.testing.assert_array_equal(got[m.name].faces, m.mesh.faces)
        assert got[m.name].topology_id == m.mesh.topology_id


def test_meshopt_error_is_the_derived_step():
    """16-bit over the bounding cube: at most half of range / 65535 per coordinate."""
    mesh = car("suv")
    got = load_mesh(mesh_to_glb(mesh, compression="meshopt"), "glb")
    ext = mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)
    step = float(ext.max()) / 65535
    assert np.abs(got.vertices - mesh.vertices).max() <= 0.5 * step * 1.01 + 1e-6
    np.testing.assert_array_equal(got.faces, mesh.faces)


@pytest.mark.parametrize("compression", ["meshopt", "draco"])
def test_compressed_member_glb_valid(compression):
    require_validator()
    glb = mesh_to_glb(car("van"), compression=compression, extras={"k": 1})
    assert validate_glb(glb)["issues"]["numErrors"] == 0
    doc = read_glb_json(glb)
    assert doc["nodes"][doc["scenes"][0]["nodes"][0]]["extras"] == {"k": 1}


def test_meshopt_lineup_is_a_quarter_of_the_bytes():
    members = _members()
    plain = lineup_to_glb(members)
    packed = lineup_to_glb(members, compression="meshopt")
    assert len(packed) <= 0.25 * len(plain), (len(packed), len(plain))


def test_recompress_equals_direct_encoding():
    members = _members(colors=True)
    plain = lineup_to_glb(members, displacement_colors=True)
    for c in ("meshopt", "draco"):
        again = recompress_glb(plain, c)
        direct = lineup_to_glb(members, displacement_colors=True, compression=c)
        assert read_glb_json(again)["scenes"] == read_glb_json(direct)["scenes"]
        a, b = load_scene_meshes(again, "glb"), load_scene_meshes(direct, "glb")
        for name in PROTOTYPE_NAMES:
            # float32 vs float64 input: at most one quantization step apart
            np.testing.assert_allclose(a[name].vertices, b[name].vertices, atol=1e-4)
    assert recompress_glb(plain, "none") is plain
    with pytest.raises(LineupInputError) as ei:
        recompress_glb(recompress_glb(plain, "meshopt"), "draco")
    assert ei.value.code == "unsupported-gltf-feature"


def test_unknown_compression_refused():
    with pytest.raises(LineupInputError) as ei:
        mesh_to_glb(car("van"), compression="zip")
    assert ei.value.code == "invalid-compression"


def test_missing_encoder_is_a_clear_406(monkeypatch):
    monkeypatch.setitem(sys.modules, "meshopt", None)  # import meshopt -> ImportError
    with pytest.raises(LineupInputError) as ei:
        mesh_to_glb(car("van"), compression="meshopt")
    assert ei.value.code == "compression-unavailable" and ei.value.status == 406
    assert "lineup[gltf-compression]" in ei.value.detail


# ------------------------------------------------------------------------------- input


def _draco_glb(mesh: Mesh, *, preserve_order: bool, bits: int = 14) -> bytes:
    """A Draco GLB as a web pipeline would write it (not through our writer)."""
    data = DracoPy.encode(mesh.vertices.astype(np.float32), mesh.faces.astype(np.uint32),
                          quantization_bits=bits, preserve_order=preserve_order)
    uid = DracoPy.decode(data).attributes[0]["unique_id"]
    n, k = mesh.n_vertices, mesh.faces.size
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    doc = {
        "asset": {"version": "2.0"},
        "extensionsUsed": ["KHR_draco_mesh_compression"],
        "extensionsRequired": ["KHR_draco_mesh_compression"],
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0, "name": "n"}],
        "meshes": [{"name": mesh.name, "primitives": [{
            "attributes": {"POSITION": 0}, "indices": 1, "mode": 4,
            "extensions": {"KHR_draco_mesh_compression": {
                "bufferView": 0, "attributes": {"POSITION": uid}}}}]}],
        "accessors": [
            {"componentType": 5126, "count": n, "type": "VEC3", "min": lo.tolist(),
             "max": hi.tolist()},
            {"componentType": 5125, "count": k, "type": "SCALAR"}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(data)}],
        "buffers": [{"byteLength": len(data) + (-len(data) % 4)}],
    }
    return _glb(doc, data)


def test_draco_input_sequential_equals_source_in_order():
    mesh = car("compact")
    got = load_mesh(_draco_glb(mesh, preserve_order=True), "glb")
    step = float((mesh.vertices.max(0) - mesh.vertices.min(0)).max()) / (2**14 - 1)
    assert np.abs(got.vertices - mesh.vertices).max() <= step
    np.testing.assert_array_equal(got.faces, mesh.faces)


def test_draco_input_edgebreaker_same_surface_own_order():
    """Draco's default (edgebreaker) encoder renumbers the vertices: the file is read in
    its own order -- the same points and triangles as the source, within the step, under
    a permutation (so it is a style or a stylization input, not a prototype-set member
    beside uncompressed prototypes). Cars of one template stay one topology though."""
    from scipy.spatial import cKDTree

    mesh = car("compact")
    got = load_mesh(_draco_glb(mesh, preserve_order=False), "glb")
    assert got.n_vertices == mesh.n_vertices and got.n_faces == mesh.n_faces
    step = float((mesh.vertices.max(0) - mesh.vertices.min(0)).max()) / (2**14 - 1)
    dist, perm = cKDTree(mesh.vertices).query(got.vertices)
    assert dist.max() <= step and len(set(perm.tolist())) == mesh.n_vertices
    tri = lambda F: {tuple(np.roll(f, -int(np.argmin(f)))) for f in F}  # noqa: E731
    assert tri(perm[got.faces]) == tri(mesh.faces)
    other = load_mesh(_draco_glb(car("van"), preserve_order=False), "glb")
    assert other.topology_id == got.topology_id


def test_quantized_meshopt_input_with_node_matrix_and_triangle_codec():
    """A gltfpack-style file: int16 positions (not normalized) dequantized by the node's
    matrix, the triangle codec (corners may rotate), an index-sequence-free layout."""
    mesh = car("sport")
    V = mesh.vertices
    lo = V.min(axis=0)
    scale = float((V.max(0) - lo).max()) / 32767
    q = np.zeros((len(V), 4), np.int16)
    q[:, :3] = np.rint((V - lo) / scale)
    vdata = meshopt.encode_gltf_buffer(q, "ATTRIBUTES")
    F = mesh.faces.reshape(-1).astype(np.uint32)
    idata = meshopt.encode_gltf_buffer(F, "TRIANGLES")
    binary = vdata + b"\0" * (-len(vdata) % 4) + idata
    io = len(vdata) + (-len(vdata) % 4)
    ext = "EXT_meshopt_compression"
    M = np.eye(4)
    M[:3, :3] *= scale
    M[:3, 3] = lo
    doc = {
        "asset": {"version": "2.0"},
        "extensionsUsed": [ext, "KHR_mesh_quantization"],
        "extensionsRequired": [ext, "KHR_mesh_quantization"],
        "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "matrix": M.T.reshape(-1).tolist()}],
        "meshes": [{"name": "sport", "primitives": [
            {"attributes": {"POSITION": 0}, "indices": 1, "mode": 4}]}],
        "accessors": [
            {"bufferView": 0, "componentType": 5122, "count": len(V), "type": "VEC3",
             "min": q[:, :3].min(0).tolist(), "max": q[:, :3].max(0).tolist()},
            {"bufferView": 1, "componentType": 5125, "count": F.size, "type": "SCALAR"}],
        "bufferViews": [
            {"buffer": 1, "byteOffset": 0, "byteLength": q.nbytes, "byteStride": 8,
             "extensions": {ext: {"buffer": 0, "byteOffset": 0, "byteLength": len(vdata),
                                  "byteStride": 8, "count": len(V), "mode": "ATTRIBUTES"}}},
            {"buffer": 1, "byteOffset": q.nbytes, "byteLength": F.nbytes,
             "extensions": {ext: {"buffer": 0, "byteOffset": io, "byteLength": len(idata),
                                  "byteStride": 4, "count": F.size, "mode": "TRIANGLES"}}}],
        "buffers": [{"byteLength": len(binary) + (-len(binary) % 4)},
                    {"byteLength": q.nbytes + F.nbytes, "extensions": {ext: {"fallback": True}}}],
    }
    glb = _glb(doc, binary)
    for got in (load_mesh(glb, "glb"), load_scene_meshes(glb, "glb")["sport"]):
        assert np.abs(got.vertices - V).max() <= scale  # half a step, plus float32
        # the triangle codec keeps the triangles and their order, rotating corners at most
        rot = lambda F: np.array([np.roll(f, -int(np.argmin(f))) for f in F])  # noqa: E731
        np.testing.assert_array_equal(rot(got.faces), rot(mesh.faces))


def test_meshopt_declared_size_past_the_limits_refused_before_decoding():
    glb = lineup_to_glb(_members()[:1], compression="meshopt")
    doc = read_glb_json(glb)
    length = struct.unpack_from("<I", glb, 12)[0]
    binary = glb[28 + length:]
    view = doc["bufferViews"][0]
    ext = view["extensions"]["EXT_meshopt_compression"]
    ext["count"] = view["byteLength"] // ext["byteStride"] * 1000
    view["byteLength"] *= 1000
    doc["buffers"][1]["byteLength"] = 10**9
    with pytest.raises(MeshError) as ei:
        load_mesh(_glb(doc, binary), "glb", limits=MeshLimits(max_vertices=10_000))
    assert ei.value.code in ("mesh-too-large", "unparseable-mesh")


def test_meshopt_garbage_is_unparseable():
    glb = mesh_to_glb(car("van"), compression="meshopt")
    doc = read_glb_json(glb)
    length = struct.unpack_from("<I", glb, 12)[0]
    binary = bytearray(glb[28 + length:])
    binary[:64] = b"\xff" * 64
    with pytest.raises(MeshError) as ei:
        load_mesh(_glb(doc, bytes(binary)), "glb")
    assert ei.value.code == "unparseable-mesh"


@pytest.mark.parametrize(("compression", "module"), [("meshopt", "meshopt"),
                                                     ("draco", "DracoPy")])
def test_compressed_input_without_decoder_is_a_415_naming_the_extra(compression, module,
                                                                    monkeypatch):
    glb = mesh_to_glb(car("van"), compression=compression)
    monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(MeshError) as ei:
        load_mesh(glb, "glb")
    assert ei.value.code == "unsupported-gltf-feature" and ei.value.status == 415
    assert "lineup[gltf-compression]" in ei.value.detail
