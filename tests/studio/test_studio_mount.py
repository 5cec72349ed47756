"""``service.studio_mount.mount_studio``: what is served, from where, and what is not.

Fast (no browser, no Redis): a bare FastAPI app with only the studio mounted, driven
by Starlette's TestClient. The three.js files are compared byte for byte with the ones
in ``node_modules``, so the test shows they are served from there, not from a copy.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from service.studio_mount import REPO_NODE_MODULES, STUDIO_DIR, mount_studio

THREE = REPO_NODE_MODULES / "three"


def _client(**kwargs: object) -> TestClient:
    app = FastAPI()
    mount_studio(app, **kwargs)  # type: ignore[arg-type]
    return TestClient(app)


def _fake_modules(tmp_path: Path) -> Path:
    """A minimal node_modules/three with the two served folders and a secret beside them."""
    nm = tmp_path / "node_modules"
    (nm / "three" / "build").mkdir(parents=True)
    (nm / "three" / "examples" / "jsm" / "loaders").mkdir(parents=True)
    (nm / "three" / "build" / "three.module.js").write_text("export const REVISION = 'x';\n")
    (nm / "three" / "examples" / "jsm" / "loaders" / "GLTFLoader.js").write_text("// gltf\n")
    (nm / "three" / "package.json").write_text('{"name": "three"}')
    (nm / "secret.txt").write_text("not for the web")
    return nm


def test_index_and_own_files_are_served(tmp_path: Path) -> None:
    c = _client(node_modules=_fake_modules(tmp_path))
    r = c.get("/studio", follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"].endswith("/studio/")
    page = c.get("/studio/")
    assert page.status_code == 200
    assert page.text == (STUDIO_DIR / "index.html").read_text()
    for name in ("studio.js", "studio.css", "api.js", "viewer.js", "plot.js"):
        r = c.get(f"/studio/{name}")
        assert r.status_code == 200, name
        assert r.content == (STUDIO_DIR / name).read_bytes()
    assert "javascript" in c.get("/studio/studio.js").headers["content-type"]


def test_import_map_targets_are_served(tmp_path: Path) -> None:
    """Every URL in the page's import map resolves to a file of the npm package."""
    nm = _fake_modules(tmp_path)
    c = _client(node_modules=nm)
    html = c.get("/studio/").text
    block = re.search(r'<script type="importmap">(.*?)</script>', html, re.S)
    assert block is not None
    imports = json.loads(block.group(1))["imports"]
    assert set(imports) == {"three", "three/addons/"}
    main = c.get("/studio/" + imports["three"].removeprefix("./"))
    assert main.status_code == 200
    assert main.content == (nm / "three/build/three.module.js").read_bytes()
    addons = imports["three/addons/"].removeprefix("./")
    addon = c.get(f"/studio/{addons}loaders/GLTFLoader.js")
    assert addon.status_code == 200
    assert addon.content == (nm / "three/examples/jsm/loaders/GLTFLoader.js").read_bytes()


def test_nothing_else_of_node_modules_is_exposed(tmp_path: Path) -> None:
    c = _client(node_modules=_fake_modules(tmp_path))
    for url in (
        "/studio/vendor/three/package.json",
        "/studio/vendor/secret.txt",
        "/studio/vendor/three/build/../package.json",
        "/studio/vendor/three/build/../../secret.txt",
        "/studio/vendor/three/build/%2e%2e/%2e%2e/secret.txt",
        "/studio/../pyproject.toml",
    ):
        r = c.get(url)
        assert r.status_code == 404, (url, r.status_code)
        assert "not for the web" not in r.text


def test_missing_node_modules_gives_an_explanatory_page(tmp_path: Path) -> None:
    c = _client(node_modules=tmp_path / "nowhere")
    r = c.get("/studio/")
    assert r.status_code == 503
    assert r.headers["content-type"].startswith("text/html")
    assert "npm ci" in r.text and str(tmp_path / "nowhere") in r.text
    v = c.get("/studio/vendor/three/build/three.module.js")
    assert v.status_code == 503 and "npm ci" in v.text
    # the studio's own files are still there (the page is replaced, not the folder)
    assert c.get("/studio/studio.css").status_code == 200


def test_env_variable_names_node_modules(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    nm = _fake_modules(tmp_path)
    monkeypatch.setenv("LINEUP_NODE_MODULES", str(nm))
    c = _client()
    assert c.get("/studio/vendor/three/build/three.module.js").text.startswith("export const")


@pytest.mark.skipif(not (THREE / "package.json").is_file(), reason="node_modules/three missing")
def test_real_three_is_served_from_node_modules() -> None:
    c = _client()
    r = c.get("/studio/vendor/three/build/three.module.js")
    assert r.status_code == 200
    assert r.content == (THREE / "build" / "three.module.js").read_bytes()
    # the addons the studio imports exist in the installed version
    for addon in (
        "loaders/GLTFLoader.js",
        "controls/OrbitControls.js",
        "renderers/CSS2DRenderer.js",
    ):
        assert c.get(f"/studio/vendor/three/examples/jsm/{addon}").status_code == 200, addon
    # three.module.js imports its core by a relative URL that must resolve too
    assert c.get("/studio/vendor/three/build/three.core.js").status_code == 200


def test_studio_modules_import_only_what_is_served() -> None:
    """Every import of the studio's modules is the import map's, or a sibling file."""
    served = {p.name for p in STUDIO_DIR.iterdir()}
    for js in STUDIO_DIR.glob("*.js"):
        for spec in re.findall(r"^import .*? from '([^']+)';", js.read_text(), re.M):
            if spec.startswith("./"):
                assert spec[2:] in served, (js.name, spec)
            else:
                assert spec == "three" or spec.startswith("three/addons/"), (js.name, spec)
                if spec.startswith("three/addons/") and (THREE / "package.json").is_file():
                    assert (THREE / "examples/jsm" / spec.removeprefix("three/addons/")).is_file()
