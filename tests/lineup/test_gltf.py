"""GLB writer: validator-clean files, vertex order, layout, extras and colours.

The GLB is decoded here by hand (header, JSON chunk, accessors) -- independently of
the writer and of trimesh -- and every file goes through the Khronos validator.
"""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import trimesh

from lineup import cars, gltf
from lineup.errors import LineupInputError
from lineup.gltf import (
    LineupMember,
    jsonable,
    lineup_to_glb,
    mesh_to_glb,
    read_glb_json,
    row_axis,
    srgb_to_linear,
)
from lineup.mesh import Mesh, vertex_normals
from lineup.meshio import load_mesh
from tests.gltf_validator import (
    assert_valid_glb,
    errors_of,
    require_validator,
    validate_many,
)

_DTYPES = {5126: "<f4", 5125: "<u4", 5123: "<u2", 5121: "u1"}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}


def decode_glb(data: bytes) -> tuple[dict, bytes]:
    magic, version, total = struct.unpack_from("<III", data, 0)
    assert magic == 0x46546C67 and version == 2 and total == len(data)
    jlen, jtype = struct.unpack_from("<II", data, 12)
    assert jtype == 0x4E4F534A
    doc = json.loads(data[20 : 20 + jlen])
    blen, btype = struct.unpack_from("<II", data, 20 + jlen)
    assert btype == 0x004E4942
    return doc, data[28 + jlen : 28 + jlen + blen]


def accessor(doc: dict, binary: bytes, index: int) -> np.ndarray:
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dt = np.dtype(_DTYPES[acc["componentType"]])
    width = _WIDTH[acc["type"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    arr = np.frombuffer(binary, dtype=dt, count=acc["count"] * width, offset=start)
    return arr.reshape(acc["count"], width) if width > 1 else arr


def primitive_arrays(doc: dict, binary: bytes, mesh_index: int) -> dict[str, np.ndarray]:
    prim = doc["meshes"][mesh_index]["primitives"][0]
    out = {k: accessor(doc, binary, v) for k, v in prim["attributes"].items()}
    out["indices"] = accessor(doc, binary, prim["indices"]).reshape(-1, 3)
    return out


def _icosphere() -> Mesh:
    s = trimesh.creation.icosphere(subdivisions=3)
    return Mesh(np.asarray(s.vertices), np.asarray(s.faces), "sphere")


@pytest.fixture(scope="module")
def family() -> dict[str, Mesh]:
    return cars.prototype_family()


def test_single_mesh_glb_is_exact_and_valid():
    mesh = cars.car("gt")
    glb = mesh_to_glb(mesh, extras={"source": "test", "weights": np.arange(3)})
    doc, binary = decode_glb(glb)
    assert [n["name"] for n in doc["nodes"]] == ["gt"] and doc["meshes"][0]["name"] == "gt"
    arr = primitive_arrays(doc, binary, 0)
    np.testing.assert_array_equal(arr["POSITION"], mesh.vertices.astype(np.float32))
    np.testing.assert_array_equal(arr["indices"], mesh.faces)  # order kept, nothing merged
    np.testing.assert_allclose(np.linalg.norm(arr["NORMAL"], axis=1), 1.0, atol=1e-6)
    assert doc["nodes"][0]["extras"]["weights"] == [0, 1, 2]
    back = load_mesh(glb, "glb")  # and trimesh reads the same thing back
    np.testing.assert_array_equal(back.faces, mesh.faces)
    report = assert_valid_glb(glb, allow_warnings=False)
    assert report["info"]["totalVertexCount"] == mesh.n_vertices


def test_normals_of_a_sphere_are_radial():
    sphere = _icosphere()
    n = vertex_normals(sphere.vertices, sphere.faces)
    radial = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True)
    assert np.min(np.sum(n * radial, axis=1)) > 0.999
    # an isolated vertex still gets a unit normal (validator rule)
    V = np.vstack([sphere.vertices, [[5.0, 5, 5]]])
    n2 = vertex_normals(V, sphere.faces)
    np.testing.assert_allclose(n2[-1], [0, 1, 0])


def test_srgb_to_linear_known_values():
    np.testing.assert_allclose(srgb_to_linear(np.array([0.0, 1.0])), [0.0, 1.0])
    # IEC 61966-2-1: ((0.5 + 0.055) / 1.055) ** 2.4 = 0.21404...
    assert srgb_to_linear(np.array([0.5]))[0] == pytest.approx(0.214041, abs=1e-6)
    assert srgb_to_linear(np.array([0.04045]))[0] == pytest.approx(0.04045 / 12.92)


def test_lineup_nodes_layout_and_extras(family):
    style = cars.car("gt")
    members = [
        LineupMember(
            name,
            proto.with_vertices(proto.vertices),
            proto,
            {
                "method": "spectral",
                "weights": {"style_band": [100, 3000]},
                "style": {"name": style.name, "geometry_hash": style.geometry_hash},
            },
        )
        for name, proto in family.items()
    ]
    glb = lineup_to_glb(members, extras={"style": "gt"}, spacing=0.25)
    doc, binary = decode_glb(glb)
    names = list(family)
    assert [n["name"] for n in doc["nodes"]] == names
    assert [m["name"] for m in doc["meshes"]] == names
    scene = doc["scenes"][0]
    assert scene["nodes"] == list(range(5)) and scene["extras"]["style"] == "gt"
    assert scene["extras"]["row_axis"] == "x"  # cars: length along z, row along the width
    lo_hi = []
    for k, (node, m) in enumerate(zip(doc["nodes"], members, strict=True)):
        ex = node["extras"]
        assert ex["method"] == "spectral" and ex["weights"]["style_band"] == [100, 3000]
        assert ex["style"]["geometry_hash"] == style.geometry_hash
        assert ex["source"]["geometry_hash"] == m.source_mesh.geometry_hash
        assert ex["index"] == k and ex["topology_id"] == cars.CAR_TOPOLOGY_ID
        assert doc["meshes"][k]["extras"] == ex
        arr = primitive_arrays(doc, binary, node["mesh"])
        np.testing.assert_array_equal(arr["POSITION"], m.mesh.vertices.astype(np.float32))
        t = np.array(node["translation"])
        world = arr["POSITION"].astype(np.float64) + t
        lo_hi.append((world.min(0), world.max(0)))
        assert world[:, 1].min() == pytest.approx(0.0, abs=1e-6)  # stands on the ground
        assert world[:, 2].min() == pytest.approx(-world[:, 2].max(), abs=1e-6)  # centred
    widths = np.array([hi[0] - lo[0] for lo, hi in lo_hi])
    gap = 0.25 * np.median(widths)
    for (_, hi_a), (lo_b, _) in zip(lo_hi, lo_hi[1:], strict=False):
        assert lo_b[0] - hi_a[0] == pytest.approx(gap, abs=1e-5)  # no overlap, exact gap
    assert lo_hi[0][0][0] == pytest.approx(-lo_hi[-1][1][0], abs=1e-5)  # row centred
    assert_valid_glb(glb, allow_warnings=False)


def test_row_axis_follows_the_narrow_axis():
    box = trimesh.creation.box(extents=[4.0, 1.0, 1.5])  # long along x
    m = Mesh(np.asarray(box.vertices), np.asarray(box.faces), "long-x")
    assert row_axis([m]) == 2
    assert row_axis([cars.car("sedan")]) == 0
    glb = lineup_to_glb([LineupMember("a", m), LineupMember("b", m)], spacing=0.5)
    doc, _ = decode_glb(glb)
    ta, tb = (np.array(n["translation"]) for n in doc["nodes"])
    assert tb[2] - ta[2] == pytest.approx(1.5 + 0.5 * 1.5)
    assert ta[0] == tb[0] == pytest.approx(0.0, abs=1e-12)


def test_displacement_colours_hand_computed():
    from matplotlib import colormaps

    sphere = _icosphere()
    n = sphere.n_vertices
    d = np.random.default_rng(0).permutation(np.linspace(0.0, 0.5, n))  # known |d_i|
    moved = sphere.with_vertices(sphere.vertices + np.c_[d, 0 * d, 0 * d], name="moved")
    same = sphere.with_vertices(sphere.vertices, name="same")
    glb = lineup_to_glb(
        [LineupMember("moved", moved, sphere), LineupMember("same", same, sphere)],
        displacement_colors=True,
    )
    doc, binary = decode_glb(glb)
    # one scale for the line-up: the largest member 99th percentile of |d|
    scale = float(np.percentile(d, 99))
    assert 0.49 < scale < 0.5
    assert doc["scenes"][0]["extras"]["displacement_scale"] == pytest.approx(scale)
    assert doc["nodes"][0]["extras"]["max_displacement"] == pytest.approx(0.5)
    viridis = colormaps["viridis"]
    c0 = primitive_arrays(doc, binary, 0)["COLOR_0"]
    expect = srgb_to_linear(np.asarray(viridis(np.clip(d / scale, 0, 1)))[:, :3])
    np.testing.assert_allclose(c0, expect, atol=1e-6)
    top = np.argmax(d)
    np.testing.assert_allclose(c0[top], srgb_to_linear(np.array(viridis(1.0))[:3]), atol=1e-6)
    c1 = primitive_arrays(doc, binary, 1)["COLOR_0"]  # no displacement: viridis(0)
    np.testing.assert_allclose(
        c1, np.tile(srgb_to_linear(np.array(viridis(0.0))[:3]), (n, 1)), atol=1e-6
    )
    assert doc["materials"][0]["pbrMetallicRoughness"]["baseColorFactor"] == [1, 1, 1, 1]
    assert_valid_glb(glb, allow_warnings=False)
    # only one vertex moved: the 99th percentile is 0, the scale falls back to the max
    V = sphere.vertices.copy()
    V[3] += [0.0, 0.2, 0.0]
    one = lineup_to_glb(
        [LineupMember("one", sphere.with_vertices(V), sphere)], displacement_colors=True
    )
    assert read_glb_json(one)["scenes"][0]["extras"]["displacement_scale"] == pytest.approx(0.2)


def test_explicit_colours_uint8_and_float():
    sphere = _icosphere()
    rgb8 = np.zeros((sphere.n_vertices, 3), np.uint8)
    rgb8[:, 0] = 255
    a = mesh_to_glb(sphere, colors=rgb8)
    b = mesh_to_glb(sphere, colors=np.c_[rgb8 / 255.0, np.ones(sphere.n_vertices)])
    assert a == b
    doc, binary = decode_glb(a)
    np.testing.assert_allclose(primitive_arrays(doc, binary, 0)["COLOR_0"][0], [1, 0, 0])
    with pytest.raises(LineupInputError) as ei:
        mesh_to_glb(sphere, colors=np.zeros((3, 3)))
    assert ei.value.code == "invalid-colors"


def test_extras_become_strict_json():
    from lineup.spectral.weights import MixWeights

    out = jsonable(
        {
            "a": np.float32(1.5),
            "b": float("nan"),
            "c": (1, 2),
            "w": MixWeights(),
            "n": np.int64(3),
            "arr": np.array([[1.0, np.inf]]),
        }
    )
    json.dumps(out, allow_nan=False)
    assert out["b"] is None and out["arr"] == [[1.0, None]] and out["n"] == 3
    assert out["w"]["style_band"] == [100, 3000]
    glb = mesh_to_glb(_icosphere(), extras={"bad": float("inf")})
    assert read_glb_json(glb)["nodes"][0]["extras"]["bad"] is None


def test_input_errors(family):
    m = family["sedan"]
    with pytest.raises(LineupInputError) as ei:
        lineup_to_glb([])
    assert ei.value.code == "empty-lineup"
    with pytest.raises(LineupInputError) as ei:
        lineup_to_glb([LineupMember("a", m), LineupMember("a", m)])
    assert ei.value.code == "duplicate-names"
    with pytest.raises(LineupInputError) as ei:
        lineup_to_glb([LineupMember("a", m)], displacement_colors=True)
    assert ei.value.code == "missing-source"
    with pytest.raises(LineupInputError) as ei:
        lineup_to_glb([LineupMember("a", m, _icosphere())])
    assert ei.value.code == "topology-mismatch"
    with pytest.raises(LineupInputError):
        lineup_to_glb([LineupMember("a", m)], spacing=-1)


def test_validator_is_not_vacuous():
    """A deliberately broken GLB must fail, or the other checks prove nothing."""
    require_validator()
    glb = mesh_to_glb(_icosphere())
    doc, binary = decode_glb(glb)
    doc["accessors"][0]["min"] = [0.0, 0.0, 0.0]  # wrong POSITION bounds
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    bad = struct.pack("<III", 0x46546C67, 2, 28 + len(js) + len(binary))
    bad += struct.pack("<II", len(js), 0x4E4F534A) + js
    bad += struct.pack("<II", len(binary), 0x004E4942) + binary
    good_report, bad_report = validate_many([glb, bad])
    assert good_report["issues"]["numErrors"] == 0
    assert bad_report["issues"]["numErrors"] > 0
    assert any(m["code"] == "ACCESSOR_MIN_MISMATCH" for m in errors_of(bad_report))


def test_umetani_lineup_valid(umetani_paths):
    meshes = [load_mesh(p) for p in umetani_paths]
    members = [LineupMember(f"car{i}", m, meshes[0]) for i, m in enumerate(meshes)]
    for glb in validate_many(
        [lineup_to_glb(members, displacement_colors=True), lineup_to_glb(members)]
    ):
        assert glb["issues"]["numErrors"] == 0 and glb["issues"]["numWarnings"] == 0


# ------------------------------------------------- the writer in pieces (issue 13)


def _moved_family(family: dict[str, Mesh]) -> list[LineupMember]:
    rng = np.random.default_rng(3)
    return [
        LineupMember(
            k, m.with_vertices(m.vertices + rng.normal(0, 1e-3, m.vertices.shape)), m, {"i": i}
        )
        for i, (k, m) in enumerate(family.items())
    ]


def test_streamed_glb_equals_bytes_and_blocks_do_not_matter(family, monkeypatch, tmp_path):
    """``write_lineup_glb`` to a file = ``lineup_to_glb``; tiny write blocks and face
    blocks (many pieces per view) give the same file; the stored values are the mesh's
    (positions rounded once to float32, faces exact, accessor min/max = min/max of the
    stored values)."""
    members = _moved_family(family)
    ref = lineup_to_glb(members, displacement_colors=True, extras={"x": 1})
    path = tmp_path / "l.glb"
    with path.open("wb") as fh:
        n = gltf.write_lineup_glb(fh, members, displacement_colors=True, extras={"x": 1})
    assert n == len(ref) and path.read_bytes() == ref
    monkeypatch.setattr(gltf, "WRITE_BLOCK_BYTES", 100)  # 8 vertices per piece
    assert lineup_to_glb(members, displacement_colors=True, extras={"x": 1}) == ref
    doc, binary = decode_glb(ref)
    for i, m in enumerate(members):
        arr = primitive_arrays(doc, binary, i)
        np.testing.assert_array_equal(arr["POSITION"], m.mesh.vertices.astype(np.float32))
        np.testing.assert_array_equal(arr["indices"], m.mesh.faces)
        acc = doc["accessors"][doc["meshes"][i]["primitives"][0]["attributes"]["POSITION"]]
        assert acc["min"] == arr["POSITION"].min(axis=0).tolist()
        assert acc["max"] == arr["POSITION"].max(axis=0).tolist()
    sphere = _icosphere()
    one = mesh_to_glb(sphere)
    with (tmp_path / "s.glb").open("wb") as fh:
        gltf.write_mesh_glb(fh, sphere)
    assert (tmp_path / "s.glb").read_bytes() == one
    assert_valid_glb(ref, allow_warnings=False)


def test_blocked_normals_equal_the_whole_mesh_sum(monkeypatch):
    """Face blocks change only the summation order: the area-weighted normals equal an
    unblocked ``np.add.at`` reference to rounding."""
    mesh = cars.car("gt")
    v, f = mesh.vertices, mesh.faces
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    ref = np.zeros_like(v)
    for k in range(3):
        np.add.at(ref, f[:, k], fn)
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    for block in (7, 1000, 1 << 20):
        monkeypatch.setattr("lineup.mesh.NORMAL_BLOCK_FACES", block)
        np.testing.assert_allclose(vertex_normals(v, f), ref, rtol=0, atol=1e-12)


def test_streamed_peak_does_not_grow_with_the_member_count(family, tmp_path):
    """Streaming holds one member's arrays at a time: four members peak like one
    (within 0.5 MB of bookkeeping), while the bytes of each member are ~0.3 MB."""
    import tracemalloc

    members = _moved_family(family)
    for m in members:
        # normals are computed once per mesh and kept with it (Mesh.normals: the line-up
        # GLB and the member's own GLB share them), like the hashes
        _ = m.mesh.geometry_hash, m.mesh.topology_id, m.source_mesh.geometry_hash
        _ = m.mesh.normals

    def peak(ms: list[LineupMember]) -> int:
        with (tmp_path / "p.glb").open("wb") as fh:
            tracemalloc.start()
            try:
                gltf.write_lineup_glb(fh, ms, displacement_colors=True)
                return tracemalloc.get_traced_memory()[1]
            finally:
                tracemalloc.stop()

    one, four = peak(members[:1]), peak(members[:4])
    size_one = len(lineup_to_glb(members[:1]))
    assert size_one > 250_000
    assert four - one < 500_000


def test_displacement_scale_is_the_largest_p99_else_the_largest_move():
    """The colour scale: the members' largest 99th percentile of displacement; when
    fewer than 1 % of the vertices moved (every p99 is 0) the largest displacement."""
    from lineup.gltf import displacement_scale
    from lineup.mesh import LineupMember

    base = cars.car("sedan")
    V = base.vertices.copy()
    V[0] += [0.0, 0.5, 0.0]  # one vertex of thousands moved: every p99 is 0
    one = LineupMember("one", base.with_vertices(V), base)
    d_max, scale = displacement_scale([one], displacement_colors=True)
    assert d_max == [pytest.approx(0.5)] and scale == pytest.approx(0.5)
    shifted = LineupMember("all", base.with_vertices(base.vertices + [0.0, 0.1, 0.0]), base)
    _, scale = displacement_scale([one, shifted], displacement_colors=True)
    assert scale == pytest.approx(0.1)
    assert displacement_scale([one], displacement_colors=False) == ([pytest.approx(0.5)], 0.0)
    with pytest.raises(LineupInputError) as ei:
        displacement_scale([one, LineupMember("bare", base)], displacement_colors=True)
    assert ei.value.code == "missing-source"


def test_normals_are_computed_once_per_member(family, monkeypatch, tmp_path):
    """The line-up GLB and each member's own GLB (a renamed mesh, as the worker writes
    it) read one normals array per member, and the members of one connectivity get
    theirs in one pass over the faces (lineup.normals.prime_normals) -- the same bits
    each would have alone."""
    import lineup.normals as normals_mod

    calls: list[int] = []
    real = normals_mod.shared_vertex_normals
    monkeypatch.setattr(normals_mod, "shared_vertex_normals",
                        lambda sets, F: calls.append(len(sets)) or real(sets, F))
    members = _moved_family(family)
    with (tmp_path / "l.glb").open("wb") as fh:
        gltf.write_lineup_glb(fh, members)
    for m in members:
        named = m.mesh.with_vertices(m.mesh.vertices, name=m.name)
        with (tmp_path / f"{m.name}.glb").open("wb") as fh:
            gltf.write_mesh_glb(fh, named)
        doc, binary = decode_glb((tmp_path / f"{m.name}.glb").read_bytes())
        got = primitive_arrays(doc, binary, 0)["NORMAL"]
        np.testing.assert_array_equal(got, real([m.mesh.vertices], m.mesh.faces)[0])
    assert calls == [len(members)]

