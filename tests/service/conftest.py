"""Fixtures of the API tests: a real Redis, a unique namespace, two tenants, real workers.

* ``api_settings``: one namespace per test session (``lineup-apitest-<random>``), so
  nothing here ever sees another run's keys; every key is deleted at the end.
* ``client`` / ``A`` / ``B``: a ``TestClient`` over the real app (lifespan included)
  and the headers of tenant A and tenant B.
* ``worker``: one real ``celery worker`` subprocess (solo pool) on the session's queues,
  from the one worker pool of tests/queue_fixtures.py, started by the first test that
  asks for it (tests that only check the HTTP side never pay).
* small meshes made in code (a tetrahedron, an icosphere family sharing one
  connectivity) -- the built-in cars are used where the product flow needs them.
"""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from jobs.config import Settings
from service.main import create_app
from tests.queue_fixtures import WorkerPool, make_settings, purge
from tests.service.helpers import A, obj_bytes, sphere_family, upload


@pytest.fixture(scope="session")
def api_settings(redis_up: None, tmp_path_factory: pytest.TempPathFactory
                 ) -> Iterator[Settings]:
    s = make_settings(tmp_path_factory.mktemp("api-store"), api=True)
    yield s
    purge(s)


@pytest.fixture(scope="session")
def app(api_settings: Settings):  # noqa: ANN201
    return create_app(api_settings)


@pytest.fixture(scope="session")
def client(app) -> Iterator[TestClient]:  # noqa: ANN001
    with TestClient(app, raise_server_exceptions=False) as c:
        yield c


# ------------------------------------------------------------------ workers


@pytest.fixture(scope="session")
def worker(pool: WorkerPool, api_settings: Settings) -> Iterator[subprocess.Popen[bytes]]:
    """One real worker process for the session namespace (stopped before it is purged)."""
    p = pool.start(api_settings, pool="solo")
    yield p
    pool.stop(p)


@pytest.fixture(scope="session")
def blobs(client: TestClient) -> list[dict[str, Any]]:
    """Three uploaded icosphere blobs of tenant A (162 vertices, shared topology)."""
    out = []
    for m in sphere_family(3):
        r = upload(client, A, obj_bytes(m), f"{m.name}.obj")
        assert r.status_code in (200, 201), r.text
        out.append(r.json())
    return out


@pytest.fixture(scope="session")
def builtin_set(client: TestClient) -> dict[str, Any]:
    r = client.get("/v1/prototype-sets/builtin", headers=A)
    assert r.status_code == 200, r.text
    return r.json()


# ------------------------------------------------------- a namespace with no worker


@pytest.fixture(scope="session")
def idle_client(redis_up: None, tmp_path_factory: pytest.TempPathFactory
                ) -> Iterator[TestClient]:
    """An app on a namespace of its own that no worker ever listens to.

    Tests that need a job to *stay* queued use it: on the session namespace a worker
    started by an earlier test (the ``worker`` fixture is session-wide) would take it.
    """
    s = make_settings(tmp_path_factory.mktemp("idle-store"), api=True, register_builtin=False)
    with TestClient(create_app(s), raise_server_exceptions=False) as c:
        yield c
    purge(s)


@pytest.fixture(scope="session")
def idle_blobs(idle_client: TestClient) -> list[dict[str, Any]]:
    """The icosphere family uploaded to the idle namespace (tenant A)."""
    out = []
    for m in sphere_family(3):
        r = upload(idle_client, A, obj_bytes(m), f"{m.name}.obj")
        assert r.status_code in (200, 201), r.text
        out.append(r.json())
    return out
