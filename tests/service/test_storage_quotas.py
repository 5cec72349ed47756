"""Storage quotas per tenant (issue 20, item 2): meshes and bytes, refused with a problem
that names the quota and what to do; deleting gives the room back; another tenant is
not touched; a re-upload of a stored mesh is never refused."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from redis import Redis

from jobs.store import JobStore, mesh_charge
from service.main import create_app
from tests.queue_fixtures import REDIS_URL, make_settings, redis_reachable
from tests.service.helpers import A, B, obj_bytes, sphere_family, upload

pytestmark = pytest.mark.integration

FAMILY = sphere_family(4, subdivisions=1)
ONE = mesh_charge(FAMILY[0].n_vertices, FAMILY[0].n_faces)


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    if not redis_reachable():
        pytest.skip(f"no Redis at {REDIS_URL}")
    s = make_settings(tmp_path_factory.mktemp("quota"), api=True, register_builtin=False,
                          api_reaper=False, tenant_max_meshes=3,
                          tenant_max_stored_bytes=int(2.5 * ONE))
    with TestClient(create_app(s), raise_server_exceptions=False) as c:
        yield c
    JobStore(Redis.from_url(REDIS_URL), s.namespace).purge_namespace()


def _up(client: TestClient, headers: dict[str, str], i: int) -> object:
    return upload(client, headers, obj_bytes(FAMILY[i]), f"s{i}.obj")


def test_bytes_and_mesh_quotas(client: TestClient) -> None:
    first = _up(client, A, 0)
    assert first.status_code == 201, first.text
    assert _up(client, A, 1).status_code == 201
    # the third would pass 2.5 meshes' worth of bytes: 413 naming the quota and the way out
    r = _up(client, A, 2)
    assert r.status_code == 413, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    p = r.json()
    assert p["code"] == "storage-quota-exceeded" and p["quota"] == "bytes"
    assert "DELETE /v1/meshes/" in p["detail"] and p["limit"] == int(2.5 * ONE)
    # a stored mesh again is no new storage: never refused
    assert _up(client, A, 0).status_code == 200
    # tenant b has its own quota
    assert _up(client, B, 2).status_code == 201
    # deleting gives the room back
    assert client.delete(f"/v1/meshes/{first.json()['id']}", headers=A).status_code == 204
    assert _up(client, A, 2).status_code == 201


def test_mesh_count_quota(client: TestClient) -> None:
    tet = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n"
    made = []
    for i in range(3):
        body = tet.replace(b"v 0 0 1", f"v 0 0 {i + 2}".encode())
        r = upload(client, B, body, f"t{i}.obj")
        if r.status_code == 429:
            break
        assert r.status_code == 201, r.text
        made.append(r.json()["id"])
    # tenant b holds 1 sphere + tetrahedra up to 3 meshes: the next is a 429
    r = upload(client, B, tet.replace(b"v 0 0 1", b"v 0 0 9"), "t9.obj")
    assert r.status_code == 429, r.text
    p = r.json()
    assert p["code"] == "mesh-quota-exceeded" and p["quota"] == "meshes" and p["limit"] == 3
    assert "DELETE /v1/meshes/" in p["detail"]
    assert client.delete(f"/v1/meshes/{made[0]}", headers=B).status_code == 204
    assert upload(client, B, tet.replace(b"v 0 0 1", b"v 0 0 9"), "t9.obj").status_code == 201
