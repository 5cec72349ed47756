"""Shared fixtures: where ../shared lives, and the meshes tests read from it.

The research-only Umetani cars are read from ``../shared`` (never copied into the
repo). ``LINEUP_SHARED_DIR`` overrides the location.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# the queue fixtures (real Redis, session namespaces, real worker processes) serve the
# tests of jobs/, worker/ and the API alike; the plugin also marks every test that
# reaches Redis through them ``integration``
pytest_plugins = ["tests.queue_fixtures"]

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("LINEUP_SHARED_DIR", REPO.parent / "shared")).resolve()
DATA = SHARED / "data"
UMETANI_DIR = DATA / "umetani_cars_xuyanwen2012"


def shared_mesh(relpath: str) -> Path:
    """Path of a mesh under ../shared/data; skips the test if the data is absent."""
    path = DATA / relpath
    if not path.is_file():
        pytest.skip(f"shared data not available: {path}")
    return path


@pytest.fixture(scope="session")
def umetani_paths() -> list[Path]:
    paths = sorted(UMETANI_DIR.glob("*.obj"))
    if len(paths) < 2:
        pytest.skip(f"Umetani cars not found in {UMETANI_DIR}")
    return paths


# CI sets LINEUP_STRICT_SKIPS=1: there every tool the tests need (Redis, node_modules,
# Chromium, a compose tool, ../shared) is installed by .ci/run, so a skip would only
# hide a broken install. Tests that are legitimately optional (e.g. GPU timing) carry
# @pytest.mark.optional.
STRICT_SKIPS = os.environ.get("LINEUP_STRICT_SKIPS") == "1"


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "optional: may skip even in strict CI mode")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):  # noqa: ANN201
    outcome = yield
    rep = outcome.get_result()
    if STRICT_SKIPS and rep.skipped and item.get_closest_marker("optional") is None:
        rep.outcome = "failed"
        rep.longrepr = f"skipped in strict CI mode (LINEUP_STRICT_SKIPS=1): {rep.longrepr}"


@pytest.hookimpl(trylast=True)  # after ``-m`` / ``-k`` have deselected
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Files holding a ``slow`` test run first, each file's tests in their own order.

    Why: the suite runs on two xdist workers grouped by file (``-n 2 --dist loadfile``,
    the README's command); a minute-long file handed out last would leave one worker
    idle while the other finishes it. Within a file nothing moves, so module fixtures
    and any order a file relies on are kept."""
    slow_files = {item.path for item in items if item.get_closest_marker("slow")}
    order = {item.nodeid: i for i, item in enumerate(items)}
    items.sort(key=lambda item: (item.path not in slow_files, order[item.nodeid]))
