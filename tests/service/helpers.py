"""Helpers of the API tests (constants, mesh makers, polling); fixtures are in conftest."""

from __future__ import annotations

import io
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from fastapi.testclient import TestClient
from redis import Redis

from jobs.config import Settings
from lineup.meshio import Mesh, export_mesh

REDIS_URL = "redis://127.0.0.1:6379/0"
KEY_A = "key-tenant-a-0123456789"
KEY_B = "key-tenant-b-9876543210"
A = {"Authorization": f"Bearer {KEY_A}"}
B = {"Authorization": f"Bearer {KEY_B}"}


def _redis_up() -> bool:
    try:
        return bool(Redis.from_url(REDIS_URL, socket_connect_timeout=1).ping())
    except Exception:
        return False


def make_api_settings(data_dir: Path, **over: Any) -> Settings:
    base: dict[str, Any] = {
        "redis_url": REDIS_URL,
        "namespace": f"lineup-apitest-{uuid.uuid4().hex[:10]}",
        "cache_dir": data_dir,
        "api_keys": f"{KEY_A}=tenant-a,{KEY_B}=tenant-b",
        "register_builtin": True,
        # small bases: the built-in set's job must stay cheap on a 2-core box
        "prototype_basis_k": 16,
        "max_upload_bytes": 2_000_000,
        "max_json_bytes": 64 * 1024,
        "max_vertices": 20_000,
        "visibility_timeout": 30,
        "task_time_limit": 25,
        "task_soft_time_limit": 20,
        "unacked_restore_interval": 5,
        "json_logs": False,
        "log_level": "WARNING",
    }
    base.update(over)
    return Settings(_env_file=None, **base)  # type: ignore[call-arg]


def wait_job(client: TestClient, job_id: str, headers: dict[str, str],
             timeout: float = 90.0) -> dict[str, Any]:
    """Poll GET /v1/jobs/{id} until the job is terminal; returns the last body."""
    deadline = time.monotonic() + timeout
    while True:
        r = client.get(f"/v1/jobs/{job_id}", headers=headers)
        assert r.status_code == 200, r.text
        body = r.json()
        if body["status"] in ("succeeded", "failed", "canceled"):
            return body
        if time.monotonic() > deadline:
            raise AssertionError(f"job {job_id} still {body['status']} after {timeout} s: {body}")
        time.sleep(0.1)


# ------------------------------------------------------------------ meshes


def tetra_obj() -> bytes:
    return (
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"
        b"f 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n"
    )


def sphere_family(n: int = 3, subdivisions: int = 2, seed: int = 0) -> list[Mesh]:
    """``n`` smooth deformations of one icosphere: one connectivity, different shapes."""
    base = trimesh.creation.icosphere(subdivisions=subdivisions)
    V0 = np.asarray(base.vertices)
    F = np.asarray(base.faces)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        scale = 1.0 + 0.3 * rng.standard_normal(3) ** 2
        bump = 0.05 * np.sin((i + 2) * V0[:, [1]]) * V0
        out.append(Mesh(V0 * scale + bump, F, f"blob{i}"))
    return out


def obj_bytes(mesh: Mesh) -> bytes:
    return export_mesh(mesh, "obj")


def upload(client: TestClient, headers: dict[str, str], data: bytes, filename: str,
           **form: str) -> Any:
    return client.post(
        "/v1/meshes", files={"file": (filename, io.BytesIO(data))}, data=form or None,
        headers=headers,
    )


def cancel_queued(client: TestClient) -> None:
    """Cancel every queued job of both tenants (a later worker then skips them)."""
    for h in (A, B):
        r = client.get("/v1/jobs", params={"status": "queued", "limit": 500}, headers=h)
        for j in r.json()["items"]:
            client.delete(f"/v1/jobs/{j['id']}", headers=h)
