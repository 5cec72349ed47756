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
    packages = {p.rstrip("*") for p in include}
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
