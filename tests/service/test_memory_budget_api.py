"""A job whose memory estimate is over what a worker gives one job is a 413 at submit,
with the estimate and what to change (issue 20); under it the record carries the
estimate the worker caps the job by."""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient

from jobs.budget import memory_estimate
from jobs.runtime import get_job_store
from service.main import create_app
from tests.queue_fixtures import make_settings, purge
from tests.service.helpers import A, obj_bytes, sphere_family, upload

MIB = 2**20


def test_a_job_over_the_worker_budget_is_a_413_naming_the_estimate(
    redis_up: None, tmp_path: Path
) -> None:
    # 1 GiB per job: a default basis fits, a dense one of every mode of this mesh does
    # not once the mesh is large enough -- here the budget is set just under the
    # estimate the model gives the dense request, from the model itself
    s = make_settings(tmp_path, api=True, register_builtin=False,
                      worker_memory_bytes=1024 * MIB)
    try:
        with TestClient(create_app(s), raise_server_exceptions=False) as c:
            mesh = sphere_family(1, subdivisions=4)[0]  # 2562 vertices
            mid = upload(c, A, obj_bytes(mesh), "blob.obj").json()["id"]
            ok = c.post(f"/v1/meshes/{mid}/basis", headers=A, json={"k": 50})
            assert ok.status_code == 202, ok.text
            rec = get_job_store(s).get(ok.json()["id"])
            stored = memory_estimate("basis", rec.params, mesh.n_vertices)
            assert rec.memory_estimate_bytes == stored.bytes < 1024 * MIB
        dense = memory_estimate("basis", {"k": 2562}, 2562)
        s2 = make_settings(tmp_path / "b", api=True, register_builtin=False,
                           worker_memory_bytes=dense.bytes - 1)
        with TestClient(create_app(s2), raise_server_exceptions=False) as c:
            mid = upload(c, A, obj_bytes(mesh), "blob.obj").json()["id"]
            r = c.post(f"/v1/meshes/{mid}/basis", headers=A, json={"k": 2562})
            assert r.status_code == 413, r.text
            p = r.json()
            assert r.headers["content-type"].startswith("application/problem+json")
            assert p["code"] == "job-too-large"
            assert p["limit_bytes"] == dense.bytes - 1
            assert p["estimated_bytes"] >= dense.bytes
            assert "dense" in p["detail"] and "fewer modes" in p["detail"]
            # nothing was stored or queued
            assert c.get("/v1/jobs", headers=A).json()["count"] == 0
        purge(s2)
    finally:
        purge(s)
