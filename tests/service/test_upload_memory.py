"""An upload the API parses in the memory-capped child is finished there too (issue 20):
hashed, reported, encoded and stored by the child, so the API process holds only its
record -- within the bound of 4 x the upload + 200 MB of RSS growth even for 300 nodes
instancing one car (1.82 M vertices from 234 KB; +696 MB before).

The record and the blob are the ones an in-process upload makes (same id, hashes,
report, vertex order), identical uploads still get one 201, storage quotas still refuse
before anything is stored, and the child's memory cap is a problem in the user's terms
(422 ``mesh-too-complex``).
"""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import sys
import threading
import uuid
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from jobs.config import Settings, env_for_subprocess
from jobs.store import mesh_charge
from lineup.cars import car
from lineup.meshio import MeshLimits, load_mesh
from lineup.store import FsspecStore, get_mesh, open_store
from lineup_server.embedded import free_port
from service.api.routes import meshes as mesh_routes
from service.main import create_app
from tests.lineup.meshio.helpers import instanced_glb
from tests.queue_fixtures import REDIS_URL, make_settings, purge
from tests.service.helpers import A, upload
from tests.waiting import wait_until

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
MIB = 2**20
KEY = "upload-memory-key-0123456789"

CAR = car("gt")
#: 40 instances: 243 280 vertices from 32 KB, parsed in the child by its estimate
GLB40 = instanced_glb(CAR, 40)


def _bound(n_bytes: int) -> int:
    return 4 * n_bytes + 200 * MIB


# ----------------------------------------------------------- the real API process


class _PeakRss(threading.Thread):
    """The peak RSS of a process while the block runs, from /proc: sampled every 5 ms
    and, where the kernel lets us reset it (``clear_refs``), its own high-water mark."""

    def __init__(self, pid: int) -> None:
        super().__init__(daemon=True)
        self.pid, self.peak, self._halt = pid, 0, threading.Event()

    def _status(self, field: str) -> int:
        with open(f"/proc/{self.pid}/status") as fh:
            return next(int(ln.split()[1]) * 1024 for ln in fh if ln.startswith(field))

    def __enter__(self) -> _PeakRss:
        self.base = self._status("VmRSS:")
        try:
            with open(f"/proc/{self.pid}/clear_refs", "w") as fh:
                fh.write("5")  # VmHWM := VmRSS
            self.hwm = True
        except OSError:
            self.hwm = False
        self.peak = self.base
        self.start()
        return self

    def run(self) -> None:
        while not self._halt.wait(0.005):
            self.peak = max(self.peak, self._status("VmRSS:"))

    def __exit__(self, *exc: object) -> None:
        self._halt.set()
        self.join(5)
        if self.hwm:
            self.peak = max(self.peak, self._status("VmHWM:"))

    @property
    def growth(self) -> int:
        return self.peak - self.base


@pytest.fixture
def api(redis_up: None, tmp_path: Path) -> Iterator[tuple[str, int, Settings]]:
    """``lineup api`` as a real process (production limits: 2 M vertices, 50 MB files)."""
    if not Path("/proc/self/status").exists():
        pytest.skip("reads the API's RSS from /proc")
    s = Settings(_env_file=None, redis_url=REDIS_URL,  # type: ignore[call-arg]
                 namespace=f"lineup-test-upmem-{uuid.uuid4().hex[:8]}",
                 cache_dir=tmp_path / "store", api_keys=f"{KEY}=tenant-m",
                 register_builtin=False, api_reaper=False, log_level="WARNING")
    port = free_port()
    log = tmp_path / "api.log"
    proc = subprocess.Popen(  # noqa: S603 - fixed command
        [sys.executable, "-c", "import sys; from service.cli import main; "
         f"sys.exit(main(['api', '--host', '127.0.0.1', '--port', '{port}']))"],
        env=env_for_subprocess(s), cwd=ROOT, start_new_session=True,
        stdout=open(log, "ab"), stderr=subprocess.STDOUT,  # noqa: SIM115
    )
    url = f"http://127.0.0.1:{port}"

    def healthy() -> bool:
        if proc.poll() is not None:
            raise RuntimeError(log.read_text()[-3000:])
        return httpx.get(url + "/healthz", timeout=1).status_code == 200

    try:
        wait_until(healthy, 60, interval=0.2, ignore=(httpx.HTTPError,),
                   message=lambda: f"the API to start: {log.read_text()[-3000:]}")
        yield url, proc.pid, s
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(15)
        purge(s)


@pytest.mark.slow
def test_the_300_instance_glb_stays_within_the_api_memory_bound(
    api: tuple[str, int, Settings]
) -> None:
    url, pid, s = api
    glb = instanced_glb(CAR, 300)
    small = (b"".join(b"v %r %r %r\n" % tuple(v) for v in CAR.vertices.tolist())
             + b"".join(b"f %d %d %d\n" % tuple(f) for f in (CAR.faces + 1).tolist()))
    with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {KEY}"},
                      timeout=300) as c:
        growth = {}
        for name, filename, data in (("small", "car.obj", small), ("glb", "cars.glb", glb),
                                     ("again", "cars.glb", glb)):
            with _PeakRss(pid) as rss:
                r = c.post("/v1/meshes", files={"file": (filename, data)})
            assert r.status_code == (200 if name == "again" else 201), r.text
            growth[name] = rss.growth
            assert rss.growth <= _bound(len(data)), (name, rss.growth / MIB)
        rec = r.json()
        print(f"\nAPI RSS growth: car OBJ ({len(small) / 1e3:.0f} KB) "
              f"+{growth['small'] / MIB:.0f} MB; 300-instance GLB ({len(glb) / 1e3:.0f} KB) "
              f"+{growth['glb'] / MIB:.0f} MB, again +{growth['again'] / MIB:.0f} MB "
              f"(bound {_bound(len(glb)) / MIB:.0f} MB)")
        assert (rec["n_vertices"], rec["n_faces"]) == (300 * 6082, 300 * CAR.n_faces)
        # 3.65 M faces: past what half the child's 2 GiB pays for a repair report
        assert rec["repair"] is None
        # a stylization of it is refused at submit (its estimate), not in a worker
        job = c.post("/v1/stylizations", json={"content": rec["id"], "style": "cube"})
        assert job.status_code == 413 and job.json()["code"] == "job-too-large", job.text
    # what the child stored is the file's mesh exactly, in its vertex order
    ref = load_mesh(glb, "glb")
    stored = get_mesh(open_store(s.store_location), f"meshes/{ref.geometry_hash}.npz")
    assert np.array_equal(stored.vertices, ref.vertices)
    assert np.array_equal(stored.faces, ref.faces)
    assert rec["topology_id"] == ref.topology_id


# ------------------------------------------------------- in-process apps (TestClient)


def _app(tmp: Path, **over: object) -> tuple[TestClient, Settings]:
    s = make_settings(tmp, api=True, register_builtin=False, api_reaper=False,
                      max_vertices=2_000_000, **over)
    return TestClient(create_app(s), raise_server_exceptions=False), s


def test_a_child_finished_upload_is_the_record_and_blob_of_an_in_process_one(
    redis_up: None, tmp_path: Path
) -> None:
    """The 40-instance GLB through the child (a local store it can open) and through
    this process (an in-memory store only this process reaches): the same record but
    the repair report, which the child makes (486 k faces fit its cap) and the API
    process makes only up to 250 k faces."""
    c1, s1 = _app(tmp_path / "a")
    memory = FsspecStore(f"memory://upmem-{uuid.uuid4().hex[:8]}")
    assert memory.location is None and open_store(tmp_path).location == str(tmp_path)
    s2 = make_settings(tmp_path / "b", api=True, register_builtin=False, api_reaper=False,
                       max_vertices=2_000_000)
    c2 = TestClient(create_app(s2, store=memory), raise_server_exceptions=False)
    try:
        with c1, c2:
            child = upload(c1, A, GLB40, "cars.glb")
            here = upload(c2, A, GLB40, "cars.glb")
        assert (child.status_code, here.status_code) == (201, 201), (child.text, here.text)
        a, b = child.json(), here.json()
        assert a["repair"] is not None and a["repair"]["applied"] is False
        assert b["repair"] is None
        drop = {"repair", "created_at"}
        assert {k: v for k, v in a.items() if k not in drop} == \
            {k: v for k, v in b.items() if k not in drop}
        ref = load_mesh(GLB40, "glb")
        for store in (open_store(s1.store_location), memory):
            m = get_mesh(store, f"meshes/{ref.geometry_hash}.npz")
            assert np.array_equal(m.vertices, ref.vertices)
            assert np.array_equal(m.faces, ref.faces)
    finally:
        purge(s1)
        purge(s2)


def test_identical_child_finished_uploads_get_one_201(redis_up: None, tmp_path: Path) -> None:
    c, s = _app(tmp_path)
    try:
        with c, ThreadPoolExecutor(4) as pool:
            codes = list(pool.map(lambda _: upload(c, A, GLB40, "cars.glb").status_code,
                                  range(4)))
        assert sorted(codes) == [200, 200, 200, 201], codes
    finally:
        purge(s)


def test_a_child_finished_upload_over_the_storage_quota_stores_nothing(
    redis_up: None, tmp_path: Path
) -> None:
    charge = mesh_charge(40 * 6082, 40 * CAR.n_faces)
    c, s = _app(tmp_path, tenant_max_stored_bytes=charge - 1)
    try:
        with c:
            r = upload(c, A, GLB40, "cars.glb")
            assert r.status_code == 413, r.text
            p = r.json()
            assert p["code"] == "storage-quota-exceeded" and p["needed"] == charge
            assert "DELETE /v1/meshes/" in p["detail"]
            assert list(open_store(s.store_location).list("meshes/")) == []
            # under the quota: stored; a repeat at the quota is the same mesh (200)
            c.app.state.ctx.settings = s.model_copy(
                update={"tenant_max_stored_bytes": charge})
            assert upload(c, A, GLB40, "cars.glb").status_code == 201
            assert upload(c, A, GLB40, "cars.glb").status_code == 200
    finally:
        purge(s)


def test_the_childs_memory_cap_is_a_problem_in_the_users_terms(
    redis_up: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(mesh_routes, "MeshLimits",
                        functools.partial(MeshLimits, parse_memory_bytes=48 * MIB))
    c, s = _app(tmp_path)
    try:
        with c:
            r = upload(c, A, GLB40, "cars.glb")
        # 422 as before the child finished uploads (docs/api.md): the file's parse, not
        # its size, passed the cap
        assert r.status_code == 422, r.text
        p = r.json()
        assert p["code"] == "mesh-too-complex", p
        assert "48 MiB" in p["detail"] and "simplify or split it" in p["detail"]
        assert list(open_store(s.store_location).list("meshes/")) == []
    finally:
        purge(s)
