"""Helpers of the API tests (tenants, mesh makers, polling); fixtures are in conftest.

The Redis URL and the settings factory are tests/queue_fixtures.py's (``REDIS_URL``,
``make_settings(..., api=True)``)."""

from __future__ import annotations

import io
from typing import Any

import numpy as np
import trimesh
from fastapi.testclient import TestClient

from lineup.meshio import Mesh, export_mesh
from tests.queue_fixtures import KEY_A, KEY_B
from tests.waiting import wait_until

A = {"Authorization": f"Bearer {KEY_A}"}
B = {"Authorization": f"Bearer {KEY_B}"}

TERMINAL = ("succeeded", "failed", "canceled")


def wait_job(client: TestClient, job_id: str, headers: dict[str, str],
             timeout: float = 90.0) -> dict[str, Any]:
    """Poll GET /v1/jobs/{id} until the job is terminal; returns the last body."""
    last: dict[str, Any] = {}

    def terminal() -> dict[str, Any] | None:
        r = client.get(f"/v1/jobs/{job_id}", headers=headers)
        assert r.status_code == 200, r.text
        last.clear()
        last.update(r.json())
        return last if last["status"] in TERMINAL else None

    return wait_until(terminal, timeout, interval=0.1,
                      message=lambda: f"job {job_id} to end (still {last.get('status')}: {last})")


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
