"""``/v1/meshes``: every input format, content addressing, downloads keep vertex order."""

from __future__ import annotations

import base64
import json
import os

import numpy as np
import pytest
import trimesh

from lineup.meshio import Mesh, export_mesh, load_mesh
from tests.service.helpers import A, B, obj_bytes, sphere_family, tetra_obj, upload

PROBLEM = "application/problem+json"


def _family_mesh(i: int = 0) -> Mesh:
    return sphere_family(3, seed=7)[i]


def _gltf_embedded(mesh: Mesh) -> bytes:
    """A .gltf (JSON) with its buffer as a data: URI -- allowed."""
    v = mesh.vertices.astype("<f4")
    f = mesh.faces.astype("<u4")
    blob = v.tobytes() + f.tobytes()
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "buffers": [{"byteLength": len(blob), "uri": "data:application/octet-stream;base64,"
                     + base64.b64encode(blob).decode()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": v.nbytes},
            {"buffer": 0, "byteOffset": v.nbytes, "byteLength": f.nbytes},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": len(v), "type": "VEC3",
             "min": v.min(axis=0).tolist(), "max": v.max(axis=0).tolist()},
            {"bufferView": 1, "componentType": 5125, "count": f.size, "type": "SCALAR"},
        ],
    }
    return json.dumps(doc).encode()


@pytest.mark.parametrize("fmt", ["obj", "ply", "stl", "off", "glb", "gltf"])
def test_upload_every_format_reports_the_mesh(client, fmt: str) -> None:
    mesh = _family_mesh(1)
    data = _gltf_embedded(mesh) if fmt == "gltf" else export_mesh(mesh, fmt)
    r = upload(client, A, data, f"blob.{fmt}")
    assert r.status_code in (200, 201), r.text
    body = r.json()
    # STL stores each triangle's corners separately: 3 vertices per face, by design
    n = 3 * mesh.n_faces if fmt == "stl" else mesh.n_vertices
    assert body["n_vertices"] == n
    assert body["n_faces"] == mesh.n_faces
    assert body["components"] == (mesh.n_faces if fmt == "stl" else 1)
    assert body["watertight"] is (fmt != "stl")
    lo, hi = np.asarray(body["bounds"])
    np.testing.assert_allclose(lo, mesh.vertices.min(axis=0), atol=1e-6)
    np.testing.assert_allclose(hi, mesh.vertices.max(axis=0), atol=1e-6)
    assert r.headers["location"] == f"/v1/meshes/{body['id']}"


def test_same_file_twice_is_one_mesh_201_then_200(client) -> None:
    data = obj_bytes(_family_mesh(2))
    first = upload(client, A, data, "same.obj")
    second = upload(client, A, data, "same-again.obj")
    assert (first.status_code, second.status_code) == (201, 200)
    assert first.json()["id"] == second.json()["id"]
    # a different name does not make another mesh; the first record is kept
    assert second.json()["name"] == "same"


def test_topology_id_matches_library_and_list_filters_by_it(client) -> None:
    fam = sphere_family(2, seed=11)
    ids = [upload(client, A, obj_bytes(m), f"{m.name}.obj").json() for m in fam]
    assert ids[0]["topology_id"] == ids[1]["topology_id"] == fam[0].topology_id
    t = upload(client, A, tetra_obj(), "tet.obj").json()
    r = client.get("/v1/meshes", params={"topology_id": fam[0].topology_id}, headers=A)
    got = {m["id"] for m in r.json()["items"]}
    assert {ids[0]["id"], ids[1]["id"]} <= got
    assert t["id"] not in got
    assert all(m["topology_id"] == fam[0].topology_id for m in r.json()["items"])


@pytest.mark.parametrize("fmt", ["obj", "ply", "glb", "off"])
def test_download_keeps_vertex_order(client, fmt: str) -> None:
    mesh = _family_mesh(0)
    # shuffle the vertex order: a download that re-sorted or merged would not match
    perm = np.random.default_rng(3).permutation(mesh.n_vertices)
    inv = np.argsort(perm)
    shuffled = Mesh(mesh.vertices[perm], inv[mesh.faces], "shuffled")
    body = upload(client, A, obj_bytes(shuffled), "shuffled.obj").json()
    r = client.get(f"/v1/meshes/{body['id']}/download", params={"format": fmt}, headers=A)
    assert r.status_code == 200, r.text
    back = load_mesh(r.content, fmt)
    np.testing.assert_array_equal(back.faces, shuffled.faces)
    # OBJ/OFF: 9 significant digits; PLY/GLB: float32
    np.testing.assert_allclose(back.vertices, shuffled.vertices, rtol=0, atol=1e-6)


def test_download_glb_is_valid_gltf(client) -> None:
    from tests.gltf_validator import assert_valid_glb

    body = upload(client, A, obj_bytes(_family_mesh(0)), "valid.obj").json()
    r = client.get(f"/v1/meshes/{body['id']}/download", headers=A)
    assert r.headers["content-type"] == "model/gltf-binary"
    assert_valid_glb(r.content)


def test_get_list_delete_and_other_tenant_sees_nothing(client) -> None:
    body = upload(client, A, obj_bytes(sphere_family(1, seed=99)[0]), "mine.obj").json()
    mid = body["id"]
    assert client.get(f"/v1/meshes/{mid}", headers=A).json() == body
    assert mid in {m["id"] for m in client.get("/v1/meshes", headers=A).json()["items"]}
    # tenant B: not listed, not readable, not downloadable, not deletable -- all 404
    assert mid not in {m["id"] for m in client.get("/v1/meshes", headers=B).json()["items"]}
    for method, path in [("GET", f"/v1/meshes/{mid}"), ("GET", f"/v1/meshes/{mid}/download"),
                         ("DELETE", f"/v1/meshes/{mid}")]:
        r = client.request(method, path, headers=B)
        assert r.status_code == 404 and r.headers["content-type"] == PROBLEM
    assert client.get(f"/v1/meshes/{mid}", headers=A).status_code == 200  # B's delete did nothing
    assert client.delete(f"/v1/meshes/{mid}", headers=A).status_code == 204
    assert client.get(f"/v1/meshes/{mid}", headers=A).status_code == 404


def test_same_file_two_tenants_two_ids(client) -> None:
    data = obj_bytes(sphere_family(1, seed=5)[0])
    a = upload(client, A, data, "x.obj").json()
    b = upload(client, B, data, "x.obj").json()
    assert a["id"] != b["id"]  # ids never reveal that another tenant has the file
    assert a["topology_id"] == b["topology_id"]


def test_builtin_meshes_readable_not_deletable(client, builtin_set) -> None:
    mid = builtin_set["members"][0]["mesh_id"]
    for h in (A, B):
        r = client.get(f"/v1/meshes/{mid}", headers=h)
        assert r.status_code == 200 and r.json()["builtin"] is True
    r = client.delete(f"/v1/meshes/{mid}", headers=A)
    assert r.status_code == 403 and r.json()["code"] == "builtin-read-only"
    listed = client.get("/v1/meshes", params={"builtin": "true"}, headers=B).json()["items"]
    assert mid in {m["id"] for m in listed}


def test_gltf_external_uri_is_never_resolved(client, tmp_path) -> None:
    """A .gltf naming a file on the server's disk (or a URL) is refused, not read."""
    mesh = _family_mesh(0)
    secret = tmp_path / "secret.bin"
    v = mesh.vertices.astype("<f4")
    f = mesh.faces.astype("<u4")
    secret.write_bytes(v.tobytes() + f.tobytes())
    doc = json.loads(_gltf_embedded(mesh))
    for uri in (str(secret), "file://" + str(secret), "../../../../" + str(secret),
                "http://127.0.0.1:1/x.bin"):
        doc["buffers"][0]["uri"] = uri
        r = upload(client, A, json.dumps(doc).encode(), "ext.gltf")
        assert r.status_code == 422, (uri, r.text)
        assert r.json()["code"] in ("external-reference", "unparseable-mesh"), r.json()
        assert "external" in r.json()["detail"] or "reference" in r.json()["detail"]


def test_stl_triangle_soup_reports_components(client) -> None:
    box = trimesh.creation.box()
    data = box.export(file_type="stl")
    body = upload(client, A, data, "box.stl").json()
    assert body["n_faces"] == 12


def test_format_from_field_content_type_or_first_bytes(client) -> None:
    import io

    mesh = _family_mesh(2)
    glb, ply, obj = export_mesh(mesh, "glb"), export_mesh(mesh, "ply"), obj_bytes(mesh)
    cases = [
        {"files": {"file": ("blob", io.BytesIO(glb), "model/gltf-binary")}},  # content type
        {"files": {"file": ("blob", io.BytesIO(ply), "application/octet-stream")}},  # "ply"
        {"files": {"file": ("blob", io.BytesIO(obj), "application/octet-stream")}},  # "v "
        {"files": {"file": ("blob", io.BytesIO(ply))}, "data": {"format": "ply"}},  # field
    ]
    ids = set()
    for kw in cases:
        r = client.post("/v1/meshes", headers=A, **kw)
        assert r.status_code in (200, 201), r.text
        ids.add(r.json()["topology_id"])
    assert ids == {mesh.topology_id}  # every route to the format found the same mesh
    r = client.post("/v1/meshes", headers=A,
                    files={"file": ("blob", io.BytesIO(b"\x00\x01garbage"))})
    assert r.status_code == 422 and r.json()["code"] == "unsupported-format"


def test_concurrent_identical_uploads_get_exactly_one_201(client, tmp_path) -> None:  # noqa: ANN001
    """50 concurrent uploads of one new mesh by one tenant: one creates it (201), the
    other 49 find it (200) -- the record is created by SET NX, not by a read-then-write."""
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(int.from_bytes(os.urandom(4), "little"))
    V = rng.normal(size=(4, 3))
    data = ("".join(f"v {x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in V)
            + "f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n").encode()

    last: list[str] = []

    def up(_: int) -> int:
        r = client.post("/v1/meshes", headers=A, files={"file": ("same.obj", data, "text/plain")})
        last[:] = [r.text[:300]]
        return r.status_code

    with ThreadPoolExecutor(16) as pool:
        codes = list(pool.map(up, range(50)))
    assert sorted(set(codes)) == [200, 201] and codes.count(201) == 1, (codes, last)


# ------------------------------------------------------------ repair on the way in


def _repair_case(name: str) -> tuple[bytes, str, Mesh]:
    from lineup import cars
    from lineup.meshio import messy

    suv = cars.car("suv")
    if name == "decimated":
        return export_mesh(messy.decimated(suv, 0.5), "obj"), "car.obj", suv
    if name == "soup":  # the test service caps uploads at 20k vertices: a small shell
        ball = _family_mesh(2)
        return export_mesh(ball, "stl"), "ball.stl", ball
    return obj_bytes(suv), "car.obj", suv


def test_a_decimated_car_is_accepted_with_its_repair_report(client) -> None:
    """Issue 19: fast_simplification's near-zero-area triangles are repaired on use,
    not refused; the record stores the mesh as uploaded and says what the repair does."""
    data, fname, _ = _repair_case("decimated")
    uploaded = load_mesh(data, "obj")
    r = upload(client, A, data, fname)
    assert r.status_code == 201, r.text
    body = r.json()
    rep = body["repair"]
    assert rep["applied"] is False and rep["degenerate_faces"] > 0
    assert body["n_vertices"] == uploaded.n_vertices == rep["vertices_before"]
    assert rep["vertices_after"] == uploaded.n_vertices - rep["welded_vertices"]
    assert "not repaired" in rep["summary"]
    # stored unchanged: the download keeps the uploaded vertices in their order
    got = load_mesh(client.get(f"/v1/meshes/{body['id']}/download?format=ply",
                               headers=A).content, "ply")
    assert np.allclose(got.vertices, uploaded.vertices, rtol=0, atol=1e-6)  # float32 PLY


def test_an_stl_soup_reports_the_weld_back_to_one_shell(client) -> None:
    data, fname, ball = _repair_case("soup")
    r = upload(client, A, data, fname)
    assert r.status_code == 201, r.text
    body = r.json()
    rep = body["repair"]
    assert body["n_vertices"] == 3 * ball.n_faces  # as uploaded
    assert rep["vertices_after"] == ball.n_vertices and rep["components_after"] == 1
    assert rep["watertight_after"] is True and rep["watertight_before"] is False
    assert body["components"] == ball.n_faces


def test_a_clean_upload_has_nothing_to_repair_and_bad_ones_stay_4xx(client) -> None:
    from lineup import cars
    from lineup.meshio import messy

    data, fname, _ = _repair_case("clean")
    rep = upload(client, A, data, fname).json()["repair"]
    assert rep["summary"].startswith("nothing to repair")
    r = upload(client, A, messy.with_nan(cars.car("suv")), "nan.obj")
    assert r.status_code == 422 and r.json()["code"] == "non-finite-vertices"
    cloud = upload(client, A, obj_bytes(messy.triangle_cloud(200)), "cloud.obj")
    assert cloud.status_code == 201, cloud.text
    assert cloud.json()["repair"]["components_after"] == 200


def test_the_fit_job_repairs_the_upload_and_reports_it(client, worker, builtin_set) -> None:  # noqa: ANN001
    """Stored as uploaded, repaired on use: the fit job's report carries the repair
    the record announced (applied this time), and the fit passes."""
    from lineup import cars
    from lineup.meshio import messy
    from tests.service.helpers import wait_job

    data = export_mesh(messy.decimated(cars.car("rally"), 0.5), "obj")
    rec = upload(client, A, data, "rally-decimated.obj").json()
    announced = rec["repair"]
    assert announced["applied"] is False and announced["degenerate_faces"] > 0
    r = client.post(f"/v1/meshes/{rec['id']}/fit", json={"prototype_set": "builtin"},
                    headers=A)
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["id"], A, timeout=240)
    assert job["status"] == "succeeded", job.get("error")
    done = job["result"]["extra"]["report"]["repair"]
    assert done["applied"] is True
    skip = {"applied", "summary", "seconds"}
    assert {k: v for k, v in done.items() if k not in skip} == \
        {k: v for k, v in announced.items() if k not in skip}


def test_a_glb_assembly_is_fitted_to_its_skin_and_the_report_names_its_bodies(
        client, worker, builtin_set) -> None:  # noqa: ANN001
    """A glTF scene of a car and an engine block inside it: one mesh record; the fit
    job sets the block aside, all of it, and says so per node."""
    from lineup import cars
    from lineup.meshio import messy
    from tests.service.helpers import wait_job

    car = cars.car("sedan")  # every face of it seen from outside (tests/lineup/fit)
    engine = messy.interior_parts(car, ("engine",))
    scene = trimesh.Scene()
    scene.add_geometry(car.to_trimesh(), node_name="shell", geom_name="shell-mesh")
    scene.add_geometry(engine.to_trimesh(), node_name="engine-block", geom_name="block")
    rec = upload(client, A, scene.export(file_type="glb"), "assembly.glb").json()
    assert rec["n_faces"] == car.n_faces + engine.n_faces
    r = client.post(f"/v1/meshes/{rec['id']}/fit", json={"prototype_set": "builtin"},
                    headers=A)
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["id"], A, timeout=240)
    assert job["status"] == "succeeded", job.get("error")
    interior = job["result"]["extra"]["report"]["interior"]
    assert interior["interior_faces"] == engine.n_faces
    assert {b["body"]: b["interior_faces"] for b in interior["bodies"]} == {
        "shell": 0, "engine-block": engine.n_faces}
