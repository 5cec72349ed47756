"""Redis outages and Redis data loss, against a real ``uvicorn`` API on a private
``redis-server`` (its own free port, AOF on): every route that needs Redis answers 503
problem+json with ``Retry-After`` on the same keep-alive connection, the log stays
JSON, and a Redis that comes back empty is noticed (410 ``job-lost``, built-in set
registered again, ``/readyz`` says so).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from redis import Redis

from jobs.config import Settings, env_for_subprocess
from lineup_server.embedded import EmbeddedRedis, free_port
from tests.waiting import wait_until

pytestmark = pytest.mark.integration

KEY = "outage-key-0123456789"
AUTH = {"Authorization": f"Bearer {KEY}"}
ROOT = Path(__file__).resolve().parents[2]
TET = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


class Api:
    def __init__(self, tmp: Path) -> None:
        self.redis = EmbeddedRedis(tmp / "redis", port=free_port())
        self.redis.start()
        self.settings = Settings(
            redis_url=self.redis.url, namespace=f"outage-{uuid.uuid4().hex[:8]}",
            cache_dir=tmp / "store", api_keys=f"{KEY}=tenant-o", json_logs=True,
            enable_test_tasks=True,
        )
        self.port = free_port()
        self.log = tmp / "api.log"
        self.proc = subprocess.Popen(  # noqa: S603 - fixed command
            # `lineup api`: the production entry point, with its JSON logging
            [sys.executable, "-c", "import sys; from service.cli import main; "
             f"sys.exit(main(['api', '--host', '127.0.0.1', '--port', '{self.port}']))"],
            env=env_for_subprocess(self.settings), cwd=ROOT, start_new_session=True,
            stdout=open(self.log, "ab"), stderr=subprocess.STDOUT,  # noqa: SIM115
        )
        self.url = f"http://127.0.0.1:{self.port}"

        def healthy() -> bool:
            if self.proc.poll() is not None:
                raise RuntimeError(self.log.read_text()[-3000:])
            return httpx.get(self.url + "/healthz", timeout=1).status_code == 200

        wait_until(healthy, 60, interval=0.2, ignore=(httpx.HTTPError,),
                   message=lambda: f"the API to start: {self.log.read_text()[-3000:]}")

    def redis_client(self) -> Redis:
        return Redis.from_url(self.redis.url)

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            self.proc.wait(15)
        self.redis.stop()


@pytest.fixture
def api(tmp_path: Path) -> Iterator[Api]:
    a = Api(tmp_path)
    try:
        yield a
    finally:
        a.stop()


def _requests(client: httpx.Client, job_id: str, mesh_id: str) -> list[tuple[str, Any]]:
    """One request of each kind that needs Redis."""
    mix = {"content": mesh_id, "style": mesh_id, "weights": {"content_band": [0, 2]}}
    return [
        ("GET /v1/jobs", lambda: client.get("/v1/jobs")),
        ("GET /v1/jobs/{id}", lambda: client.get(f"/v1/jobs/{job_id}")),
        ("DELETE /v1/jobs/{id}", lambda: client.delete(f"/v1/jobs/{job_id}")),
        ("GET /v1/meshes", lambda: client.get("/v1/meshes")),
        ("GET /v1/meshes/{id}", lambda: client.get(f"/v1/meshes/{mesh_id}")),
        ("POST /v1/meshes", lambda: client.post(
            "/v1/meshes", files={"file": ("t.obj", TET, "text/plain")})),
        ("POST /v1/mixes", lambda: client.post("/v1/mixes", json=mix)),
        ("POST /v1/meshes/{id}/basis", lambda: client.post(
            f"/v1/meshes/{mesh_id}/basis", json={"k": 3})),
        ("GET /v1/prototype-sets", lambda: client.get("/v1/prototype-sets")),
        ("POST /v1/preview", lambda: client.post("/v1/preview", json=mix)),
    ]


def test_redis_down_is_a_503_on_one_keep_alive_connection(api: Api) -> None:
    with httpx.Client(base_url=api.url, headers=AUTH, timeout=30) as client:
        up = client.post("/v1/meshes", files={"file": ("tet.obj", TET, "text/plain")})
        assert up.status_code == 201, up.text
        mesh_id = up.json()["id"]
        job = client.post(f"/v1/meshes/{mesh_id}/basis", json={"k": 3})
        assert job.status_code == 202, job.text
        job_id = job.json()["id"]
        api.redis.stop()  # SIGTERM; the private server is gone
        seen: dict[str, int] = {}
        for _ in range(3):  # several rounds: no answer may close the connection
            for name, send in _requests(client, job_id, mesh_id):
                r = send()  # an httpx.TransportError here is a dropped connection
                seen[name] = r.status_code
                assert r.status_code == 503, (name, r.status_code, r.text[:300])
                assert r.headers["content-type"].startswith("application/problem+json")
                assert int(r.headers["retry-after"]) >= 1
                body = r.json()
                assert body["code"] == "redis-unavailable" and "Redis" in body["detail"]
        ready = client.get("/readyz")
        assert ready.status_code == 503 and ready.json()["checks"]["redis"] is False
        assert client.get("/healthz").status_code == 200  # the process itself is fine
        api.redis.start()  # back, with its AOF: the job is still there
        wait_until(lambda: client.get("/readyz").status_code == 200, 30, interval=0.2,
                   message="/readyz to be 200 again")
        assert client.get(f"/v1/jobs/{job_id}").status_code == 200
    lines = [ln for ln in api.log.read_text().splitlines() if ln.strip()]
    not_json = [ln for ln in lines if not ln.startswith("{")]
    assert not not_json, not_json[:5]
    assert all(json.loads(ln) for ln in lines)
    assert not any("Traceback" in ln for ln in lines)


def test_redis_data_loss_is_noticed(api: Api) -> None:
    """A Redis that comes back empty: ids issued before answer 410 job-lost (an id that
    never existed stays 404), /readyz names the loss, the built-in set is back."""
    with httpx.Client(base_url=api.url, headers=AUTH, timeout=30) as client:
        assert client.get("/readyz").json()["redis_data_lost_at"] is None
        mesh_id = client.post("/v1/meshes", files={"file": ("t.obj", TET, "text/plain")}
                              ).json()["id"]
        job_id = client.post(f"/v1/meshes/{mesh_id}/basis", json={"k": 3}).json()["id"]
        time.sleep(1.1)  # ids carry whole seconds: the old one must predate the new epoch
        api.redis_client().flushall()  # a restart without persistence, in effect
        ready = client.get("/readyz")
        assert ready.status_code == 200 and ready.json()["redis_data_lost_at"] is not None
        lost = client.get(f"/v1/jobs/{job_id}")
        assert lost.status_code == 410, lost.text
        assert lost.json()["code"] == "job-lost" and "lost its data" in lost.json()["detail"]
        fresh = f"j_{int(time.time()) + 5:010x}{uuid.uuid4().hex[:14]}"
        assert client.get(f"/v1/jobs/{fresh}").status_code == 404
        sets = client.get("/v1/prototype-sets")
        assert sets.status_code == 200 and "builtin" in {s["name"] for s in sets.json()["items"]}
