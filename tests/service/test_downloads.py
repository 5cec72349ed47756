"""Downloads name any file: RFC 6266 ``Content-Disposition`` with an RFC 5987 ``filename*``."""

from __future__ import annotations

from urllib.parse import unquote

import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.core.downloads import content_disposition
from tests.service.helpers import A, tetra_obj, upload


def _filename_star(header: str) -> str:
    value = header.split("filename*=", 1)[1]
    charset, _, encoded = value.split("'", 2)
    assert charset == "UTF-8"
    return unquote(encoded, encoding="utf-8")


@pytest.mark.parametrize(("name", "fallback"), [
    ("車.obj", '"_.obj"'),
    ('say "hi" \\ bye.ply', '"say \\"hi\\" \\\\ bye.ply"'),
    ("mesh-1.glb", '"mesh-1.glb"'),
    ("evil\r\nSet-Cookie: x=1.obj", '"evil__Set-Cookie: x=1.obj"'),
])
def test_content_disposition_has_an_ascii_fallback_and_the_utf8_name(
        name: str, fallback: str) -> None:
    header = content_disposition(name)
    header.encode("latin-1")  # what Starlette does with a header: must not raise
    assert header.isascii() and "\r" not in header and "\n" not in header
    assert header.startswith(f"attachment; filename={fallback}; filename*=UTF-8''")
    assert _filename_star(header) == name


def test_plain_name_is_readable_as_it_is() -> None:
    assert content_disposition("sedan.obj") == (
        "attachment; filename=\"sedan.obj\"; filename*=UTF-8''sedan.obj")


@pytest.mark.integration
@pytest.mark.parametrize("fmt", ["glb", "obj", "ply", "off", "stl"])
def test_a_mesh_named_in_cjk_downloads_in_every_format(client: TestClient, fmt: str) -> None:
    # a geometry no other test uploads: uploads are content-addressed, and a tetrahedron
    # another test sent first would keep that upload's name
    tall = tetra_obj().replace(b"v 0 0 1\n", b"v 0 0 3.25\n")
    r = upload(client, A, tall, "車.obj")
    assert r.status_code in (200, 201), r.text
    got = client.get(f"/v1/meshes/{r.json()['id']}/download", params={"format": fmt},
                     headers=A)
    assert got.status_code == 200, got.text
    assert _filename_star(got.headers["content-disposition"]) == f"車.{fmt}"
    assert got.content


@pytest.mark.integration
def test_a_textured_upload_downloads_as_a_glb_wearing_its_uvs_materials_and_texture(
        client: TestClient) -> None:
    """The GLB download is the mesh as uploaded, what it wears included: the UVs bit
    for bit, both materials in face order and the PNG's bytes (it came back bare: the
    route rebuilt the mesh from its vertices and faces only)."""
    from lineup.gltf import mesh_to_glb
    from lineup.meshio import load_mesh
    from lineup.surface import surface_of
    from tests.lineup.test_surface import _two_material_quad_strip

    strip = _two_material_quad_strip()
    # a geometry of its own (uploads are content-addressed: the first decides what
    # a geometry wears)
    strip = strip.with_vertices(strip.vertices * 1.375)
    sent = surface_of(strip)
    r = upload(client, A, mesh_to_glb(strip), "strip.glb")
    assert r.status_code in (200, 201), r.text
    got = client.get(f"/v1/meshes/{r.json()['id']}/download", params={"format": "glb"},
                     headers=A)
    assert got.status_code == 200, got.text
    back = load_mesh(got.content, "glb")
    assert np.array_equal(back.faces, strip.faces)
    np.testing.assert_array_equal(back.vertices, strip.vertices.astype(np.float32))
    worn = surface_of(back)
    assert worn is not None
    assert np.array_equal(worn.uv.view(np.uint32), sent.uv.view(np.uint32))
    assert [m.name for m in worn.materials] == ["paint", "glass"]
    assert np.array_equal(worn.face_material, sent.face_material)
    assert worn.materials[0].texture.data == sent.materials[0].texture.data
