"""``lineup serve`` as a real process: its own redis-server and real workers (so these
tests are ``integration``, like every test that reaches a Redis)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from lineup_server.embedded import free_port
from tests.processes import clean_env, stop_process, wait_http
from tests.waiting import wait_until


@pytest.mark.slow
@pytest.mark.integration
def test_lineup_serve_embedded_prints_a_working_local_key(tmp_path: Path) -> None:
    port = free_port()
    data = tmp_path / "data"
    env = clean_env(LINEUP_REGISTER_BUILTIN="false", LINEUP_LOG_LEVEL="WARNING")
    cmd = [sys.executable, "-m", "lineup_server", "serve", "--port", str(port),
           "--data-dir", str(data)]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE,  # noqa: S603
                            stderr=subprocess.DEVNULL, text=True)
    stdout = proc.stdout
    assert stdout is not None

    def key_line() -> str | None:  # one line of its output per call
        line = stdout.readline()
        assert line, "serve ended its output without printing the local API key"
        return line.rsplit(" ", 1)[-1].strip() if line.startswith("Local API key") else None

    try:
        key = wait_until(key_line, 90, interval=0, message="serve to print the local API key")
        base = f"http://127.0.0.1:{port}"
        assert wait_http(f"{base}/readyz", proc).json()["status"] == "ready"
        r = httpx.get(f"{base}/v1/jobs", headers={"Authorization": f"Bearer {key}"})
        assert r.status_code == 200
        again = subprocess.run(cmd + ["--print-key"], cwd=tmp_path, env=env,  # noqa: S603
                               capture_output=True, text=True, timeout=60, check=True)
        assert again.stdout.strip() == key
        assert oct((data / "api-keys").stat().st_mode & 0o777) == "0o600"
    finally:
        stop_process(proc)
    assert proc.returncode is not None
    # everything it started is gone with it: nobody answers on its port any more
    with pytest.raises(httpx.HTTPError):
        httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1)


@pytest.mark.slow
@pytest.mark.integration
def test_readme_demo_serve_uploads_a_style_and_downloads_the_lineup(tmp_path: Path) -> None:
    """The README's first command: `lineup serve --demo` (here with --exit-after-demo)."""
    from lineup.cars import prototype_family
    from lineup.meshio import load_scene_meshes
    from tests.gltf_validator import assert_valid_glb, require_validator

    out = tmp_path / "demo"
    cmd = [sys.executable, "-m", "lineup_server", "serve", "--port", str(free_port()),
           "--data-dir", str(tmp_path / "data"), "--demo", str(out), "--exit-after-demo"]
    env = clean_env(LINEUP_LOG_LEVEL="WARNING")
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True,  # noqa: S603
                          timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "demo: wrote" in done.stdout
    glb = (out / "lineup.glb").read_bytes()
    require_validator()
    assert_valid_glb(glb)
    members = load_scene_meshes(glb, "glb")
    protos = prototype_family()
    assert sorted(members) == sorted(protos)  # one node per built-in prototype
    for name, mesh in members.items():
        assert (out / f"{name}.glb").is_file()
        assert mesh.n_vertices == protos[name].n_vertices  # vertex order kept, no merging
