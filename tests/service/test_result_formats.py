"""Result downloads in other forms: ``?compression=`` on the GLBs.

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
    members = [LineupMember(m.name, m, m) for m in family]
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
