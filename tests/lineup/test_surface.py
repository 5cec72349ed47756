"""UVs, materials, textures and part names survive (issue 23): the paper's Figure 8.

Spot (Keenan Crane, CC0) carries 3225 texture coordinates over 2930 vertices; a checker
PNG made here is its texture through an MTL. Cubic stylization moves the vertices and
keeps the user's mesh, so its GLB must carry the very same UVs (bit for bit), the PNG
embedded byte for byte, and pass the Khronos validator; read back, the seam copies the
writer added fold onto the 2930 vertices again.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from lineup.gltf import lineup_to_glb, mesh_to_glb, read_glb_json, recompress_glb
from lineup.gltf_compression import available
from lineup.mesh import LineupMember, Mesh
from lineup.meshio import export_mesh, load_mesh, load_scene_meshes, save_mesh
from lineup.surface import Material, Surface, Texture, split_seams, surface_of, with_surface
from tests.conftest import shared_mesh


def checker_png(size: int = 64, cells: int = 8) -> bytes:
    from PIL import Image

    ij = np.add.outer(np.arange(size) // (size // cells), np.arange(size) // (size // cells)) % 2
    rgb = np.stack([ij * 200 + 40, ij * 60 + 90, (1 - ij) * 180 + 50], -1).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, "PNG")
    return buf.getvalue()


def _obj_pairs(text: str) -> tuple[int, np.ndarray]:
    """Distinct (v, vt) corner pairs of an OBJ's triangles, and its vt values (float32)."""
    pairs, vts = set(), []
    for line in text.splitlines():
        if line.startswith("vt "):
            vts.append([float(x) for x in line.split()[1:3]])
        elif line.startswith("f "):
            pairs |= {tuple(t.split("/")[:2]) for t in line.split()[1:]}
    return len(pairs), np.asarray(vts, np.float32)


@pytest.fixture(scope="module")
def spot(tmp_path_factory: pytest.TempPathFactory) -> Path:
    src = shared_mesh("common-3d-test-models/spot.obj")
    d = tmp_path_factory.mktemp("spot")
    (d / "spot.obj").write_text("mtllib spot.mtl\nusemtl checker\n" + src.read_text())
    (d / "checker.png").write_bytes(checker_png())
    (d / "spot.mtl").write_text("newmtl checker\nKd 1 1 1\nNs 50\nmap_Kd checker.png\n")
    return d / "spot.obj"


def _corner_uv_of_glb(glb: bytes) -> tuple[np.ndarray, int]:
    """Per-corner UVs as the GLB stores them (TEXCOORD_0 at each index), file vertices."""
    doc = read_glb_json(glb)
    length = int.from_bytes(glb[12:16], "little")
    binary = glb[20 + length + 8:]
    prim = doc["meshes"][0]["primitives"][0]

    def acc(i: int, dtype: str, k: int) -> np.ndarray:
        a = doc["accessors"][i]
        v = doc["bufferViews"][a["bufferView"]]
        return np.frombuffer(binary, dtype, a["count"] * k, v.get("byteOffset", 0)).reshape(-1, k)

    uv = acc(prim["attributes"]["TEXCOORD_0"], "<f4", 2)
    idx = acc(prim["indices"], "<u4", 1).reshape(-1, 3)
    return uv[idx], len(uv)


def test_figure8_cubic_spot_keeps_its_uvs_and_texture(spot: Path) -> None:
    from lineup.cubic import CubicParams, cubic_stylize
    from tests.gltf_validator import assert_valid_glb

    mesh = load_mesh(spot)
    surf = surface_of(mesh)
    assert surf is not None and surf.uv is not None
    pairs, vts = _obj_pairs(spot.read_text())
    assert mesh.n_vertices == 2930 and len(vts) == 3225
    png = (spot.parent / "checker.png").read_bytes()
    assert surf.materials[0].texture is not None and surf.materials[0].texture.data == png

    out = cubic_stylize(mesh, CubicParams(iterations=8)).mesh
    assert not np.allclose(out.vertices, mesh.vertices)  # it did move
    assert np.array_equal(out.faces, mesh.faces) and surface_of(out) is surf

    glb = mesh_to_glb(out)
    assert assert_valid_glb(glb)["issues"]["numErrors"] == 0
    stored, n_file = _corner_uv_of_glb(glb)
    # one file vertex per distinct (v, vt) corner pair of the OBJ: the seam split
    assert n_file == pairs
    assert np.array_equal(stored.view(np.uint32), surf.uv.view(np.uint32))
    doc = read_glb_json(glb)
    (image,) = doc["images"]
    view = doc["bufferViews"][image["bufferView"]]
    length = int.from_bytes(glb[12:16], "little")
    start = 20 + length + 8 + view["byteOffset"]
    assert image["mimeType"] == "image/png" and glb[start : start + view["byteLength"]] == png
    mat = doc["materials"][doc["meshes"][0]["primitives"][0]["material"]]
    assert mat["pbrMetallicRoughness"]["baseColorTexture"]["index"] == 0

    back = load_mesh(glb, "glb")
    assert back.n_vertices == mesh.n_vertices and np.array_equal(back.faces, mesh.faces)
    assert back.topology_id == mesh.topology_id
    np.testing.assert_array_equal(back.vertices, out.vertices.astype(np.float32))
    worn = surface_of(back)
    assert worn is not None and np.array_equal(worn.uv.view(np.uint32), surf.uv.view(np.uint32))
    assert worn.materials[0].texture.data == png


def test_obj_round_trip_writes_mtl_and_texture(spot: Path, tmp_path: Path) -> None:
    mesh = load_mesh(spot)
    path = save_mesh(mesh, tmp_path / "out.obj")
    assert {p.name for p in tmp_path.iterdir()} == {"out.obj", "out.mtl", "out-checker.png"}
    back = load_mesh(path)
    a, b = surface_of(mesh), surface_of(back)
    assert np.array_equal(back.faces, mesh.faces)
    assert np.array_equal(a.uv.view(np.uint32), b.uv.view(np.uint32))
    assert b.materials[0].texture.data == a.materials[0].texture.data
    assert b.materials[0].roughness == pytest.approx(a.materials[0].roughness, rel=1e-6)


@pytest.mark.skipif(not available("meshopt") or not available("draco"),
                    reason="needs the gltf-compression extra")
@pytest.mark.parametrize("compression", ["meshopt", "draco"])
def test_compressed_glb_keeps_uvs_and_texture(spot: Path, compression: str) -> None:
    from tests.gltf_validator import assert_valid_glb

    mesh = load_mesh(spot)
    mesh = mesh.with_vertices(mesh.vertices.astype(np.float32))  # what a GLB stores
    plain = mesh_to_glb(mesh)
    packed = recompress_glb(plain, compression)
    assert packed == mesh_to_glb(mesh, compression=compression)
    assert assert_valid_glb(packed)["issues"]["numErrors"] == 0
    back = load_mesh(packed, "glb")
    assert np.array_equal(back.faces, mesh.faces)
    # UVs are float32 in both encodings: exact
    assert np.array_equal(surface_of(back).uv.view(np.uint32),
                          surface_of(mesh).uv.view(np.uint32))


def _two_material_quad_strip() -> Mesh:
    """Four triangles, materials A B A B (interleaved: four runs), one UV seam."""
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]], float)
    F = np.array([[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]])
    uv = np.array([[[0, 0], [.5, 0], [.5, 1]], [[0, 0], [.5, 1], [0, 1]],
                   [[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], np.float32)
    tex = Texture(checker_png(16, 4), "image/png", "paint")
    mats = (Material("paint", (0.8, 0.1, 0.1, 1.0), 0.6, 0.3, tex), Material("glass"))
    surf = Surface(4, uv, mats, np.array([0, 1, 0, 1]), ("body", "window"),
                   np.array([0, 1, 0, 1]))
    return with_surface(Mesh(V, F, "strip"), surf)


def test_material_runs_are_primitives_in_face_order() -> None:
    from tests.gltf_validator import assert_valid_glb

    mesh = _two_material_quad_strip()
    split = split_seams(mesh.n_vertices, mesh.faces, surface_of(mesh).uv)
    assert np.array_equal(split.source[: mesh.n_vertices], np.arange(mesh.n_vertices))
    # vertex 1 has uv (.5, 0) and (0, 0); 2: (.5, 1), (1, 1); 5: (1, 1), (1, 1) -> 2 copies
    assert split.copies == 2
    glb = mesh_to_glb(mesh)
    assert assert_valid_glb(glb)["issues"]["numErrors"] == 0
    doc = read_glb_json(glb)
    prims = doc["meshes"][0]["primitives"]
    assert [doc["materials"][p["material"]]["name"] for p in prims] == [
        "paint", "glass", "paint", "glass"]
    assert len(doc["materials"]) == 2 and len(doc["images"]) == 1
    back = load_mesh(glb, "glb")
    assert back.topology_id == mesh.topology_id
    worn = surface_of(back)
    assert [m.name for m in worn.materials] == ["paint", "glass"]
    assert np.array_equal(worn.face_material, [0, 1, 0, 1])
    assert worn.materials[0].base_color == pytest.approx((0.8, 0.1, 0.1, 1.0))
    assert np.array_equal(worn.uv, surface_of(mesh).uv)
    # OBJ keeps usemtl runs and parts through export as well
    text = export_mesh(mesh, "obj").decode()
    assert text.count("usemtl") == 4 and text.count("\nvt ") == 6


def test_lineup_members_wear_their_prototypes_materials() -> None:
    from tests.gltf_validator import assert_valid_glb

    proto = _two_material_quad_strip()
    plain = Mesh(proto.vertices + [0, 0, 1], proto.faces, "plain")
    styled = proto.with_vertices(proto.vertices * 1.1, "strip-styled")
    members = [LineupMember("strip", styled, proto), LineupMember("plain", plain, plain)]
    glb = lineup_to_glb(members)
    assert assert_valid_glb(glb)["issues"]["numErrors"] == 0
    doc = read_glb_json(glb)
    names = {m["name"]: [doc["materials"][p["material"]]["name"] for p in m["primitives"]]
             for m in doc["meshes"]}
    assert names == {"strip": ["paint", "glass", "paint", "glass"], "plain": ["body"]}
    scene = load_scene_meshes(glb, "glb")
    assert scene["strip"].topology_id == proto.topology_id
    np.testing.assert_array_equal(scene["strip"].vertices, styled.vertices.astype(np.float32))


def test_textured_glb_from_elsewhere_keeps_its_uvs() -> None:
    """A textured GLB written by trimesh (another pipeline's file): its UVs are read raw."""
    import trimesh
    from PIL import Image

    box = trimesh.creation.box()
    uv = np.random.default_rng(0).random((len(box.vertices), 2))
    box.visual = trimesh.visual.TextureVisuals(
        uv=uv, image=Image.open(io.BytesIO(checker_png(16, 4))))
    glb = box.export(file_type="glb")
    doc = read_glb_json(glb)
    prim = doc["meshes"][0]["primitives"][0]
    a = doc["accessors"][prim["attributes"]["TEXCOORD_0"]]
    v = doc["bufferViews"][a["bufferView"]]
    length = int.from_bytes(glb[12:16], "little")
    raw = np.frombuffer(glb, "<f4", a["count"] * 2, 20 + length + 8 + v.get("byteOffset", 0)
                        + a.get("byteOffset", 0)).reshape(-1, 2)
    mesh = load_mesh(glb, "glb")
    worn = surface_of(mesh)
    assert worn is not None and worn.materials[0].texture is not None
    assert np.array_equal(worn.uv, raw[mesh.faces])


def test_obj_bytes_keep_uvs_material_runs_and_groups_fast_and_slow_paths() -> None:
    from lineup.meshio.formats.obj_surface import _fast, _slow

    mesh = _two_material_quad_strip()
    text = export_mesh(mesh, "obj")
    back = load_mesh(text, "obj")  # bytes: no MTL is looked for, the names are kept
    worn = surface_of(back)
    assert [m.name for m in worn.materials] == ["paint", "glass"]
    assert np.array_equal(worn.face_material, [0, 1, 0, 1])
    assert np.array_equal(worn.uv, surface_of(mesh).uv)
    fast, slow = _fast(text), _slow(text, 10)
    assert fast is not None
    for a, b in zip(fast, slow, strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    # a quad with vt and two groups: the line-by-line path, fanned like trimesh
    quad = (b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
            b"o left\nf 1/1 2/2 3/3 4/4\no right\nf 2/1 5/2 3/4\n")
    assert _fast(quad) is None
    q = load_mesh(quad, "obj")
    qs = surface_of(q)
    assert qs.parts == ("left", "right") and np.array_equal(qs.face_part, [0, 0, 1])
    # trimesh splits the quad as (1, 2, 3), (3, 4, 1): the second triangle's corners
    assert np.array_equal(qs.uv[1], [[1, 1], [0, 1], [0, 0]])


def test_a_fitted_mesh_wears_its_templates_surface() -> None:
    from lineup.fit.pipeline import fitted_mesh

    template = _two_material_quad_strip()

    class _Report:
        def to_dict(self) -> dict:
            return {}

    user = Mesh(np.random.default_rng(1).random((9, 3)), np.array([[0, 1, 2]]), "car")
    fitted = fitted_mesh(user, template, template.vertices * 2.0, _Report())
    assert np.array_equal(fitted.faces, template.faces)
    assert surface_of(fitted) is surface_of(template)


def test_spectral_lineup_members_wear_their_prototypes_surfaces(tmp_path: Path) -> None:
    """Through style_lineup: each member is its prototype's mesh with new positions, so
    it wears that prototype's UVs and materials (and a prototype without one, none)."""
    from lineup.spectral import BasisCache, MixWeights, style_lineup
    from lineup.store import LocalStore
    from tests.service.helpers import sphere_family

    a, b, style = sphere_family(3)
    rng = np.random.default_rng(3)
    worn = Surface(a.n_faces, rng.random((a.n_faces, 3, 2)).astype(np.float32),
                   (Material("paint", (0.7, 0.1, 0.1, 1.0)),), np.zeros(a.n_faces))
    members = style_lineup(style, {"a": with_surface(a, worn), "b": b},
                           MixWeights(content_band=(0, 8), style_band=(8, None)),
                           route="exact", cache=BasisCache(LocalStore(tmp_path)))
    assert surface_of(members[0].mesh) is worn and surface_of(members[1].mesh) is None
    assert not np.allclose(members[0].mesh.vertices, a.vertices)
    doc = read_glb_json(lineup_to_glb(members))
    assert [doc["materials"][m["primitives"][0]["material"]]["name"] for m in doc["meshes"]] \
        == ["paint", "body"]


def test_members_wear_the_style_cars_materials_by_choice(tmp_path: Path) -> None:
    """``materials="style"``: every member wears the style's surface (its per-corner UVs
    index faces every member shares); the geometry is the line-up's, untouched."""
    from lineup.spectral import BasisCache, MixWeights, style_lineup
    from lineup.store import LocalStore
    from lineup.surface import wear_materials
    from tests.service.helpers import sphere_family

    a, b, style = sphere_family(3)
    rng = np.random.default_rng(4)
    paint = Surface(a.n_faces, rng.random((a.n_faces, 3, 2)).astype(np.float32),
                    (Material("proto-paint", (0.1, 0.1, 0.7, 1.0)),), np.zeros(a.n_faces))
    livery = Surface(a.n_faces, rng.random((a.n_faces, 3, 2)).astype(np.float32),
                     (Material("livery", (0.9, 0.6, 0.0, 1.0)),), np.zeros(a.n_faces))
    members = style_lineup(with_surface(style, livery), {"a": with_surface(a, paint), "b": b},
                           MixWeights(content_band=(0, 8), style_band=(8, None)),
                           route="exact", cache=BasisCache(LocalStore(tmp_path)))
    assert wear_materials(members, style, "prototype") is members
    dressed = wear_materials(members, with_surface(style, livery), "style")
    assert [surface_of(m.mesh) for m in dressed] == [livery, livery]
    for before, after in zip(members, dressed, strict=True):
        assert after.name == before.name and after.extras == before.extras
        assert after.mesh.vertices is before.mesh.vertices  # positions untouched
    # a style without a surface leaves the members plain
    assert [surface_of(m.mesh) for m in wear_materials(members, style, "style")] == [None, None]
