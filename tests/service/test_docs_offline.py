"""``/docs`` and ``/redoc`` work without internet: every asset is served by the app.

FastAPI's defaults load Swagger UI and ReDoc from a CDN (a blank page offline); here
the pages name only local paths, the assets are there, and headless Chromium with
every non-loopback request blocked renders both.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from lineup_server.embedded import free_port
from tests.waiting import wait_until

REPO = Path(__file__).resolve().parents[2]
NODE_MODULES = REPO / "node_modules"


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_pages_reference_only_local_assets(client: TestClient, page: str) -> None:
    r = client.get(page)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    refs = re.findall(r'(?:src|href)="([^"]+)"', r.text)
    assert refs and all(u.startswith("/") for u in refs), refs
    assert "http://" not in r.text and "https://" not in r.text
    assert "/openapi.json" in r.text
    for ref in refs:
        asset = client.get(ref)
        assert asset.status_code == 200, ref
        if ref.endswith(".js"):
            assert asset.headers["content-type"].split(";")[0] in (
                "text/javascript", "application/javascript")
            assert len(asset.content) > 500_000  # the real bundle, not a stub
        if ref.endswith(".css"):
            assert asset.headers["content-type"].startswith("text/css")


@pytest.fixture()
def live_app(app) -> Iterator[str]:  # noqa: ANN001 - the session's create_app()
    import uvicorn

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port,
                                           log_config=None, lifespan="off"))
    th = threading.Thread(target=server.run, daemon=True)
    th.start()

    def started() -> bool:
        assert th.is_alive(), "uvicorn exited while starting"
        return bool(server.started)

    wait_until(started, 30, message="uvicorn to start")
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    th.join(10)


@pytest.mark.browser
def test_both_pages_render_offline_in_chromium(live_app: str) -> None:
    if not Path("/usr/bin/chromium").exists() or shutil.which("node") is None or not (
        NODE_MODULES / "playwright-core" / "package.json"
    ).is_file():
        pytest.skip("needs /usr/bin/chromium, node and node_modules/playwright-core")
    out = subprocess.run(["node", str(Path(__file__).with_name("docs_offline.mjs")), live_app],
                         capture_output=True, text=True, timeout=180, cwd=REPO)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert "error" not in got, got
    # nothing the pages need leaves the machine; ReDoc's bundle itself asks for its
    # "powered by" logo image from its vendor's CDN (cosmetic: the page renders without)
    assert {u for u in got["blocked"] if not u.endswith("/redoc/logo-mini.svg")} == set()
    assert got["swaggerOperations"] >= 25 and got["swaggerTitle"].startswith("Lineup")
    assert got["redocSections"] >= 10
