"""Result downloads in other forms: ``?compression=`` on the GLBs, ``?format=usdz|usd|step``.

No worker: a job on the idle namespace is marked succeeded by hand with a line-up GLB
the library wrote (what a worker stores), so every form is derived from a known scene.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from lineup.gltf import lineup_to_glb, read_glb_json
from lineup.gltf_compression import available
from lineup.mesh import LineupMember
from lineup.meshio import load_mesh
from lineup.surface import surface_of
from tests.service.helpers import A, B, sphere_family

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def family() -> list[Any]:
    return sphere_family(3)


@pytest.fixture(scope="module")
def done(idle_client: TestClient, idle_blobs, family) -> dict[str, Any]:  # noqa: ANN001
    """A queued mix of tenant A, then succeeded with a three-member line-up GLB."""
    body = {"content": idle_blobs[0]["id"], "style": idle_blobs[1]["id"],
            "weights": {"content_band": [0, 4], "style_band": [4, None]}}
    job = idle_client.post("/v1/mixes", json=body, headers=A).json()
    ctx = idle_client.app.state.ctx
    from tests.lineup.test_surface import _two_material_quad_strip

    members = [LineupMember(m.name, m, m) for m in family]
    members.append(LineupMember("strip", _two_material_quad_strip()))
    ctx.store.put_bytes(f"results/{job['id']}/lineup.glb", lineup_to_glb(members))
    keys = {}
    for m in members:
        keys[m.name] = f"results/{job['id']}/{m.name}.glb"
        ctx.store.put_bytes(keys[m.name], lineup_to_glb([m]))
    ctx.jobs.mark_succeeded(job["id"], {"glb": f"results/{job['id']}/lineup.glb",
                                        "members": keys})
    return job


@pytest.mark.skipif(not available("meshopt") or not available("draco"),
                    reason="needs the gltf-compression extra")
@pytest.mark.parametrize("compression", ["meshopt", "draco"])
def test_compressed_result_is_valid_and_keeps_each_member(
        idle_client: TestClient, done, family, compression: str) -> None:  # noqa: ANN001
    from tests.gltf_validator import assert_valid_glb

    url = f"/v1/jobs/{done['id']}/result.glb"
    plain = idle_client.get(url, headers=A)
    r = idle_client.get(url, params={"compression": compression}, headers=A)
    assert r.status_code == 200 and r.headers["content-type"] == "model/gltf-binary"
    assert assert_valid_glb(r.content)["issues"]["numErrors"] == 0
    used = read_glb_json(r.content).get("extensionsUsed", [])
    ext = {"meshopt": "EXT_meshopt_compression", "draco": "KHR_draco_mesh_compression"}
    assert ext[compression] in used
    assert len(r.content) < len(plain.content)
    # the second request is the cached file, byte for byte
    assert idle_client.get(url, params={"compression": compression}, headers=A).content \
        == r.content
    for m in family:
        got = idle_client.get(f"/v1/jobs/{done['id']}/members/{m.name}.glb",
                              params={"compression": compression}, headers=A)
        assert got.status_code == 200
        back = load_mesh(got.content, "glb")
        np.testing.assert_array_equal(back.faces, m.faces)
        diag = float(np.linalg.norm(np.ptp(m.vertices, axis=0)))
        # the library's placement moves the member; its shape is kept within the step
        d = (back.vertices - back.vertices.mean(0)) - (m.vertices - m.vertices.mean(0))
        assert float(np.abs(d).max()) <= 2.5e-5 * diag


def test_compression_is_for_glb_only_and_named(idle_client: TestClient, done) -> None:  # noqa: ANN001
    url = f"/v1/jobs/{done['id']}/members/blob0.glb"
    r = idle_client.get(url, params={"format": "obj", "compression": "meshopt"}, headers=A)
    assert r.status_code == 422 and r.json()["code"] == "invalid-compression"
    r = idle_client.get(url, params={"compression": "zip"}, headers=A)
    assert r.status_code == 422 and "compression" in r.text


def test_another_tenant_sees_no_compressed_form(idle_client: TestClient, done) -> None:  # noqa: ANN001
    r = idle_client.get(f"/v1/jobs/{done['id']}/result.glb", params={"compression": "meshopt"},
                        headers=B)
    assert r.status_code == 404


@pytest.mark.slow
def test_cubic_stylization_of_a_textured_upload_keeps_uvs_and_texture(
        client: TestClient, worker) -> None:  # noqa: ANN001
    """Figure 8 through the service: a textured GLB upload, cubic-stylized by the worker;
    the result wears the upload's UVs (bit for bit) and its PNG."""
    from lineup.surface import Material, Surface, Texture, with_surface
    from tests.conftest import shared_mesh
    from tests.gltf_validator import assert_valid_glb
    from tests.lineup.test_surface import checker_png
    from tests.service.helpers import upload, wait_job

    spot = load_mesh(shared_mesh("common-3d-test-models/spot.obj"))
    uv = surface_of(spot).uv
    png = checker_png()
    worn = with_surface(spot, Surface(spot.n_faces, uv, (
        Material("checker", texture=Texture(png, "image/png", "checker")),),
        np.zeros(spot.n_faces, np.int32)))
    from lineup.gltf import mesh_to_glb

    r = upload(client, A, mesh_to_glb(worn), "spot.glb")
    assert r.status_code in (200, 201), r.text
    job = client.post("/v1/stylizations", json={
        "content": r.json()["id"], "style": "cube", "method": "cubic",
        "overrides": {"iterations": 5}}, headers=A)
    assert job.status_code == 202, job.text
    done = wait_job(client, job.json()["id"], A, timeout=150)
    assert done["status"] == "succeeded", done
    glb = client.get(done["result"]["glb"], headers=A).content
    assert assert_valid_glb(glb)["issues"]["numErrors"] == 0
    back = load_mesh(glb, "glb")
    assert back.n_vertices == spot.n_vertices and np.array_equal(back.faces, spot.faces)
    assert not np.allclose(back.vertices, spot.vertices.astype(np.float32))
    got = surface_of(back)
    assert np.array_equal(got.uv.view(np.uint32), uv.view(np.uint32))
    assert got.materials[0].texture.data == png


def _scene(idle_client: TestClient, done: dict[str, Any], fmt: str) -> bytes:
    r = idle_client.get(f"/v1/jobs/{done['id']}/result.glb", params={"format": fmt}, headers=A)
    assert r.status_code == 200, r.text
    return r.content


@pytest.mark.parametrize("fmt", ["usdz", "usd"])
def test_usd_result_passes_the_compliance_checker_one_prim_per_member(
        idle_client: TestClient, done, family, fmt: str, tmp_path) -> None:  # noqa: ANN001
    pxr = pytest.importorskip("pxr")
    from tests.usd_checker import assert_compliant

    data = _scene(idle_client, done, fmt)
    r = idle_client.get(f"/v1/jobs/{done['id']}/result.glb", params={"format": fmt}, headers=A)
    suffix = {"usdz": ".usdz", "usd": ".usda"}[fmt]
    assert r.headers["content-disposition"].endswith(f"{suffix}")
    assert_compliant(data, suffix)
    path = tmp_path / f"scene{suffix}"
    path.write_bytes(data)
    stage = pxr.Usd.Stage.Open(str(path))
    root = stage.GetDefaultPrim()
    members = [p for p in root.GetChildren() if p.GetName() != "Materials"]
    assert [p.GetName() for p in members] == [m.name for m in family] + ["strip"]
    for prim, m in zip(members, family, strict=False):
        geom = pxr.UsdGeom.Mesh(prim.GetChild("geom"))
        pts = np.asarray(geom.GetPointsAttr().Get())
        np.testing.assert_array_equal(pts, m.vertices.astype(np.float32))
        np.testing.assert_array_equal(
            np.asarray(geom.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3), m.faces)
    strip = pxr.UsdGeom.Mesh(members[-1].GetChild("geom"))
    st = pxr.UsdGeom.PrimvarsAPI(strip).GetPrimvar("st")
    assert st.GetInterpolation() == "faceVarying"
    from tests.lineup.test_surface import _two_material_quad_strip

    want = surface_of(_two_material_quad_strip())
    np.testing.assert_array_equal(np.asarray(st.Get()), want.uv.reshape(-1, 2))
    subsets = pxr.UsdGeom.Subset.GetGeomSubsets(strip)
    assert sorted(s.GetPrim().GetName() for s in subsets) == ["glass", "paint"]
    textures = [p for p in stage.Traverse()
                if p.GetAttribute("info:id").Get() == "UsdUVTexture"]
    assert len(textures) == (1 if fmt == "usdz" else 0)


def test_step_result_reads_back_with_the_same_triangles_and_bounds(
        idle_client: TestClient, done, family) -> None:  # noqa: ANN001
    from lineup.gltf import read_lineup_glb
    from lineup.step import available, read_step_triangulations

    if not available():
        pytest.skip("needs OCP (the cad extra)")
    data = _scene(idle_client, done, "step")
    text = data.decode("ascii", "replace")
    assert "AP242_MANAGED_MODEL_BASED_3D_ENGINEERING" in text
    assert "TRIANGULATED_SURFACE_SET" in text and "SI_UNIT($,.METRE.)" in text
    back = read_step_triangulations(data)
    glb = idle_client.get(f"/v1/jobs/{done['id']}/result.glb", headers=A).content
    members, T = read_lineup_glb(glb)
    assert len(back) == len(members)
    for (V, F), m, t in zip(back, members, T, strict=True):
        placed = m.mesh.vertices + t
        assert len(F) == m.mesh.n_faces
        np.testing.assert_array_equal(F, m.mesh.faces)  # vertex and face order kept
        # float64 in STEP: the float32 GLB values, placed by the float32 translation
        np.testing.assert_allclose(V.min(0), placed.min(0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(V.max(0), placed.max(0), rtol=0, atol=1e-12)


def test_scene_format_with_compression_is_refused(idle_client: TestClient, done) -> None:  # noqa: ANN001
    r = idle_client.get(f"/v1/jobs/{done['id']}/result.glb",
                        params={"format": "usdz", "compression": "draco"}, headers=A)
    assert r.status_code == 422 and r.json()["code"] == "invalid-compression"
