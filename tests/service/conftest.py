"""Fixtures of the API tests: a real Redis, a unique namespace, two tenants, real workers.

* ``api_settings``: one namespace per test session (``lineup-apitest-<random>``), so
  nothing here ever sees another run's keys; every key is deleted at the end.
* ``client`` / ``A`` / ``B``: a ``TestClient`` over the real app (lifespan included)
  and the headers of tenant A and tenant B.
* ``worker``: one real ``celery worker`` subprocess on the session's queues, started by
  the first test that asks for it (tests that only check the HTTP side never pay).
* small meshes made in code (a tetrahedron, an icosphere family sharing one
  connectivity) -- the built-in cars are used where the product flow needs them.
"""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from redis import Redis

from jobs.config import Settings
from service.main import create_app
from tests.service.helpers import (
    REDIS_URL,
    A,
    _redis_up,
    make_api_settings,
    obj_bytes,
    sphere_family,
    upload,
)


@pytest.fixture(scope="session")
def api_settings(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Settings]:
    if not _redis_up():
        pytest.skip(f"no Redis at {REDIS_URL}")
    s = make_api_settings(tmp_path_factory.mktemp("api-store"))
    yield s
    from jobs.store import JobStore

    JobStore(Redis.from_url(REDIS_URL), s.namespace).purge_namespace()


@pytest.fixture(scope="session")
def app(api_settings: Settings):  # noqa: ANN201
    return create_app(api_settings)


@pytest.fixture(scope="session")
def client(app) -> Iterator[TestClient]:  # noqa: ANN001
    with TestClient(app, raise_server_exceptions=False) as c:
        yield c


# ------------------------------------------------------------------ workers


class _Workers:
    def __init__(self, settings: Settings, log_dir: Path) -> None:
        self.settings = settings
        self.log_dir = log_dir
        self.procs: list[subprocess.Popen[bytes]] = []

    def start(self) -> subprocess.Popen[bytes]:
        from lineup_server.embedded import start_worker, wait_for_workers

        p = start_worker(
            self.settings, log_path=self.log_dir / f"worker-{len(self.procs)}.log",
            concurrency=1, pool="solo",
        )
        self.procs.append(p)
        wait_for_workers(self.settings, [p], timeout=90)
        return p

    def stop(self) -> None:
        from lineup_server.embedded import stop_worker

        for p in self.procs:
            stop_worker(p, timeout=10)


@pytest.fixture(scope="session")
def workers(api_settings: Settings, tmp_path_factory: pytest.TempPathFactory) -> Iterator[_Workers]:
    w = _Workers(api_settings, tmp_path_factory.mktemp("api-worker-logs"))
    yield w
    w.stop()


@pytest.fixture(scope="session")
def worker(workers: _Workers) -> subprocess.Popen[bytes]:
    """One real worker process for the session namespace."""
    return workers.start()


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
def idle_client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    """An app on a namespace of its own that no worker ever listens to.

    Tests that need a job to *stay* queued use it: on the session namespace a worker
    started by an earlier test (the ``worker`` fixture is session-wide) would take it.
    """
    if not _redis_up():
        pytest.skip(f"no Redis at {REDIS_URL}")
    s = make_api_settings(tmp_path_factory.mktemp("idle-store"), register_builtin=False)
    with TestClient(create_app(s), raise_server_exceptions=False) as c:
        yield c
    from jobs.store import JobStore

    JobStore(Redis.from_url(REDIS_URL), s.namespace).purge_namespace()


@pytest.fixture(scope="session")
def idle_blobs(idle_client: TestClient) -> list[dict[str, Any]]:
    """The icosphere family uploaded to the idle namespace (tenant A)."""
    out = []
    for m in sphere_family(3):
        r = upload(idle_client, A, obj_bytes(m), f"{m.name}.obj")
        assert r.status_code in (200, 201), r.text
        out.append(r.json())
    return out
