"""One distribution of the client: ``pip install ./lineup_client`` into a clean venv
gives the client alone, httpx only, and the root wheel does not carry it.

No index is used: the clean venv sees, through one ``.pth`` file, only httpx's own
dependency closure and setuptools (the build backend), taken from this interpreter's
environment. ``pip install --no-index`` then fails if the client's ``pyproject.toml``
asked for anything else, and the installed client is run in a process where numpy,
torch, FastAPI and the rest of Lineup cannot be imported.
"""

from __future__ import annotations

import importlib.metadata as md
import shutil
import subprocess
import sys
import textwrap
import tomllib
import venv
import zipfile
from pathlib import Path

import pytest
from packaging.requirements import Requirement

REPO = Path(__file__).resolve().parents[2]


def _closure(names: list[str]) -> set[str]:
    """Distribution names ``names`` need (markers evaluated, no extras)."""
    seen: set[str] = set()
    todo = list(names)
    while todo:
        name = todo.pop()
        key = name.lower().replace("_", "-")
        if key in seen:
            continue
        seen.add(key)
        for spec in md.distribution(name).requires or []:
            req = Requirement(spec)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                todo.append(req.name)
    return seen


def _expose(dists: set[str], into: Path) -> None:
    """Symlink each distribution's top-level files/packages and its dist-info."""
    into.mkdir()
    for name in dists:
        dist = md.distribution(name)
        for f in dist.files or []:
            top = f.parts[0]
            if top.startswith("..") or top == "__pycache__":
                continue
            src = Path(dist.locate_file(top))
            dst = into / top
            if src.exists() and not dst.exists():
                dst.symlink_to(src)


SMOKE = textwrap.dedent("""
    import base64, importlib.util, json, socket, sys, time
    import httpx, lineup_client
    from lineup_client import LineupClient, RetryPolicy, verify_webhook
    from lineup_client.webhooks import signature

    leaked = [m for m in ("numpy", "scipy", "torch", "fastapi", "celery", "redis",
                          "lineup", "service", "worker", "tqdm")
              if importlib.util.find_spec(m) is not None]
    assert not leaked, leaked
    assert lineup_client.__file__.startswith(sys.prefix), lineup_client.__file__
    secret = "whsec_" + base64.b64encode(b"k" * 24).decode()
    body, ts = json.dumps({"type": "job.failed", "data": {"id": "j_1"}}).encode(), int(time.time())
    hdrs = {"webhook-id": "msg_1", "webhook-timestamp": str(ts),
            "webhook-signature": signature(secret, "msg_1", ts, body)}
    assert verify_webhook(secret, hdrs, body)["type"] == "job.failed"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0)); port = s.getsockname()[1]
    retry = RetryPolicy(max_retries=2, backoff_base=0.01)
    try:
        LineupClient(f"http://127.0.0.1:{port}", "k", retry=retry).get_job("j_1")
    except httpx.ConnectError:
        print("SMOKE-OK", lineup_client.__version__)
""")


@pytest.mark.slow
def test_pip_install_of_the_client_alone(tmp_path: Path) -> None:
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True, system_site_packages=False).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(subprocess.check_output(
        [py, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], text=True).strip())
    # the venv's bundled setuptools (65 on 3.11) would shadow ours and needs `wheel`
    subprocess.run([py, "-m", "pip", "uninstall", "-y", "-q", "setuptools"], check=False,
                   capture_output=True, timeout=120)
    _expose(_closure(["httpx"]) | {"setuptools"}, tmp_path / "deps")
    (site / "deps.pth").write_text(str(tmp_path / "deps") + "\n")
    # pip builds in the source tree (build/, *.egg-info): build a copy, not the checkout
    src = tmp_path / "src" / "lineup_client"
    shutil.copytree(REPO / "lineup_client", src,
                    ignore=shutil.ignore_patterns("__pycache__", "build", "*.egg-info"))
    out = subprocess.run(
        [py, "-m", "pip", "install", "--no-index", "--no-build-isolation",
         "--disable-pip-version-check", "-q", str(src)],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    shown = subprocess.run([py, "-m", "pip", "show", "lineup-client"], capture_output=True,
                           text=True, cwd=tmp_path).stdout
    assert "Requires: httpx" in shown, shown
    run = subprocess.run([py, "-I", "-c", SMOKE], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert run.returncode == 0 and "SMOKE-OK 0.2.0" in run.stdout, run.stdout + run.stderr
    # the package's files only: no pyproject/README/tests copied into site-packages
    files = {p.name for p in (site / "lineup_client").iterdir()}
    assert {"__init__.py", "client.py", "aio.py", "webhooks.py", "py.typed"} <= files
    assert not {"pyproject.toml", "README.md"} & files
    assert sys.version_info >= (3, 10)


def _root_packages() -> list[str]:
    """The packages of the root wheel, found the way setuptools finds them."""
    from setuptools import find_packages

    project = tomllib.loads((REPO / "pyproject.toml").read_text())
    find = project["tool"]["setuptools"]["packages"]["find"]
    return find_packages(where=str(REPO), include=find["include"],
                         exclude=find.get("exclude", ()))


def test_the_root_wheel_leaves_the_client_to_its_own_distribution() -> None:
    packages = _root_packages()
    assert not [p for p in packages if p.split(".")[0] == "lineup_client"], packages
    assert {"lineup", "lineup.cli", "jobs", "service", "worker", "lineup_server"} <= set(
        packages)
    assert not [p for p in packages if p.split(".")[0] == "tests"]


@pytest.mark.slow
def test_root_wheel_contents_and_entry_point(tmp_path: Path) -> None:
    """A real build (of a copy: pip writes build/ and *.egg-info beside the sources)."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    skip = shutil.ignore_patterns("__pycache__", "build", "*.egg-info")
    for pkg in {p.split(".")[0] for p in _root_packages()} | {"lineup_client"}:
        shutil.copytree(REPO / pkg, src / pkg, ignore=skip)
    out = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
         "--disable-pip-version-check", "-q", "-w", str(tmp_path / "whl"), str(src)],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    (wheel,) = (tmp_path / "whl").glob("lineup-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        tops = {n.split("/")[0] for n in names if not n.startswith("lineup-")}
        entry = next(zf.read(n).decode() for n in names if n.endswith("entry_points.txt"))
        meta = next(zf.read(n).decode() for n in names if n.endswith("/METADATA"))
    assert tops == {"lineup", "lineup_server", "jobs", "service", "worker"}, tops
    assert "lineup = lineup_server.cli:main" in entry
    base = [line for line in meta.splitlines()
            if line.startswith("Requires-Dist:") and "extra ==" not in line]
    for heavy in ("torch", "fastapi", "celery", "matplotlib", "uvicorn", "redis"):
        assert not [line for line in base if f" {heavy}" in line], (heavy, base)
    for extra in ("server", "neural", "cad", "render", "all", "s3", "test"):
        assert f"Provides-Extra: {extra}" in meta
