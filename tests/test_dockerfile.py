"""The Docker image holds every package the project installs (a package missing from
its COPY lines installs fine and fails only when the container first imports it)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_every_installed_package_is_copied_into_the_image() -> None:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())
    include = project["tool"]["setuptools"]["packages"]["find"]["include"]
    # "lineup" and "lineup.*" both name the package lineup
    packages = {p.split(".")[0].rstrip("*") for p in include}
    assert "jobs" in packages and "service" in packages  # the list is the one we mean
    copied = set(re.findall(r"^COPY (\w+) \./\1$", (REPO / "Dockerfile").read_text(), re.M))
    assert packages <= copied, f"not copied into the image: {sorted(packages - copied)}"


def test_the_image_builds_the_studio_assets_with_npm_ci() -> None:
    """/studio needs node_modules/three in the image: a node build stage runs `npm ci`
    (the lock file's production packages only) and the Python stage copies its result
    and points LINEUP_NODE_MODULES at it."""
    import json

    text = (REPO / "Dockerfile").read_text()
    stage = re.search(r"^FROM node:\S+ AS (\S+)$", text, re.M)
    assert stage, "no node build stage"
    assert re.search(r"^COPY package\.json package-lock\.json \./$", text, re.M)
    assert re.search(r"^RUN npm ci --omit=dev\b", text, re.M)
    assert re.search(rf"^COPY --from={stage.group(1)} \S+/node_modules \./node_modules$",
                     text, re.M)
    assert re.search(r"LINEUP_NODE_MODULES=/app/node_modules", text)
    lock = json.loads((REPO / "package-lock.json").read_text())
    shipped = {name.removeprefix("node_modules/") for name, p in lock["packages"].items()
               if name and not p.get("dev")}
    assert shipped == {"three"}  # the test tools (validator, playwright) stay out


def test_torch_is_pinned_like_the_install_script() -> None:
    """One torch version for a checkout and the image: the Dockerfile's TORCH_VERSION
    is the one scripts/install.sh installs, from PyTorch's CPU index."""
    docker = (REPO / "Dockerfile").read_text()
    script = (REPO / "scripts" / "install.sh").read_text()
    pinned = re.search(r"^TORCH_VERSION=(\S+)$", script, re.M)
    arg = re.search(r"^ARG TORCH_VERSION=(\S+)$", docker, re.M)
    assert pinned and arg and arg.group(1) == pinned.group(1)
    assert re.search(r'^RUN pip install "torch==\$\{TORCH_VERSION\}" --index-url '
                     r"https://download\.pytorch\.org/whl/cpu$", docker, re.M)
    assert 'pip install -q "torch==${TORCH_VERSION}"' in script


def test_the_image_installs_the_server_extras_and_not_the_client() -> None:
    docker = (REPO / "Dockerfile").read_text()
    assert re.search(r'^RUN pip install "\.\[all,s3\]"$', docker, re.M)
    assert "COPY lineup_client" not in docker  # its own distribution, unused by the server
