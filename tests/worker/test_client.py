"""lineup_client against the real app (uvicorn on loopback) and a real worker."""

from __future__ import annotations

import io
import subprocess
import threading
from collections.abc import Iterator

import numpy as np
import pytest
import trimesh

from jobs.config import Settings
from lineup_server.embedded import free_port
from tests.gltf_validator import assert_valid_glb, require_validator
from tests.waiting import wait_until

pytestmark = pytest.mark.integration

KEY_A, KEY_B = "client-key-a-0123456789", "client-key-b-0123456789"


@pytest.fixture(scope="module")
def base_url(worker: subprocess.Popen[bytes], wsettings: Settings) -> Iterator[str]:
    import uvicorn

    import service.main as main

    s = wsettings.model_copy(update={"api_keys": f"{KEY_A}=client-a,{KEY_B}=client-b"})
    app = main.create_app(s)
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_config=None,
                                           lifespan="on"))
    th = threading.Thread(target=server.run, daemon=True)
    th.start()

    def started() -> bool:
        assert th.is_alive(), "uvicorn exited while starting"
        return bool(server.started)

    wait_until(started, 30, message="uvicorn to start")
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    th.join(10)


def _obj(V: np.ndarray, F: np.ndarray) -> bytes:
    buf = io.StringIO()
    for v in V:
        buf.write(f"v {v[0]:.9g} {v[1]:.9g} {v[2]:.9g}\n")
    for f in F:
        buf.write(f"f {f[0] + 1} {f[1] + 1} {f[2] + 1}\n")
    return buf.getvalue().encode()


def test_upload_lineup_wait_download(base_url: str) -> None:
    from lineup_client import LineupAPIError, LineupClient

    s = trimesh.creation.icosphere(subdivisions=3)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    seen: list[float] = []
    with LineupClient(base_url, KEY_A) as lc:
        protos = [lc.upload_mesh(_obj(V * sc, F), filename=f"p{i}.obj", name=f"p{i}")
                  for i, sc in enumerate(([1, 1, 1], [1.8, 0.9, 1.0]))]
        style = lc.upload_mesh(_obj(V * (1 + 0.03 * np.sin(8 * V[:, :1])), F),
                               filename="style.obj")
        again = lc.upload_mesh(_obj(V * [1, 1, 1], F), filename="again.obj")
        assert again["id"] == protos[0]["id"]  # content-addressed
        assert {m["id"] for m in lc.list_meshes()} >= {p["id"] for p in protos}
        job = lc.create_lineup(
            style["id"], prototypes=[p["id"] for p in protos],
            weights={"content_band": [0, 20], "style_band": [20, None]},
        )
        assert job["status"] in ("queued", "running", "succeeded")
        done = lc.wait(job, timeout=120, poll_interval=0.1,
                       progress=lambda j: seen.append(j["progress"]))
        assert done["status"] == "succeeded" and seen and seen[-1] == 1.0
        glb = lc.download_result(done)
        assert glb[:4] == b"glTF"
        member = next(iter(done["result"]["members"]))
        assert lc.download_result(done, member=member)[:4] == b"glTF"
        # the other tenant sees none of it
        with LineupClient(base_url, KEY_B) as other:
            with pytest.raises(LineupAPIError) as ei:
                other.get_job(done["id"])
            assert ei.value.status == 404 and ei.value.problem["status"] == 404
        with pytest.raises(LineupAPIError) as ei:
            lc.get_job("j_unknown")
        assert ei.value.status == 404 and ei.value.code
    require_validator()
    assert_valid_glb(glb)


def test_errors_carry_problem_details(base_url: str) -> None:
    from lineup_client import LineupAPIError, LineupClient

    with LineupClient(base_url, "not-a-key") as bad:
        with pytest.raises(LineupAPIError) as ei:
            bad.list_meshes()
        assert ei.value.status == 401
    with LineupClient(base_url, KEY_A) as lc:
        with pytest.raises(LineupAPIError) as ei:
            lc.upload_mesh(b"\x00garbage\xff" * 10, filename="x.ply")
        assert 400 <= ei.value.status < 500 and ei.value.detail
        assert ei.value.problem["type"].startswith("/problems/")


def test_live_events_async_client_and_webhook_refusal(base_url: str) -> None:
    import asyncio

    from lineup_client import AsyncLineupClient, LineupAPIError, LineupClient

    s = trimesh.creation.icosphere(subdivisions=3)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    with LineupClient(base_url, KEY_A) as lc:
        mesh = lc.upload_mesh(_obj(V * [1.0, 1.3, 0.9], F), filename="ev.obj")
        job = lc.create_basis(mesh["id"], k=24)
        assert job["estimated_seconds"] is not None
        snaps = list(lc.events(job, timeout=120))  # the server's SSE stream, to its end
        assert snaps[0]["id"] == job["id"] and snaps[-1]["status"] == "succeeded"
        assert [x["progress"] for x in snaps] == sorted(x["progress"] for x in snaps)
        # the default networks refuse loopback destinations: a problem, not a webhook
        with pytest.raises(LineupAPIError) as ei:
            lc.create_webhook("http://127.0.0.1:9/hook")
        assert ei.value.status == 422 and ei.value.code == "webhook-destination-refused"

    async def go() -> dict:
        async with AsyncLineupClient(base_url, KEY_A) as alc:
            j = await alc.create_basis(mesh["id"], k=25)
            return await alc.wait(j, timeout=120)

    assert asyncio.run(go())["status"] == "succeeded"
