"""The studio's pure JavaScript helpers, run in node and checked against Python.

* ``viewer.viridis`` (the heat-map colours) against matplotlib's own viridis: the JS
  table is 21 stops of it with linear interpolation, so it must agree at the stops (to
  the 3 decimals stored) and within a small bound between them;
* ``viewer.displacement`` (|p_i - q_i| per vertex) against ``numpy.linalg.norm``;
* ``plot.lossSeries`` (the loss curve accumulated from polled job snapshots):
  duplicates dropped, sorted by iteration, restarted per content mesh, a full list wins;
* ``api.itemsOf`` (list answers).

Fast (one node start, < 2 s); skips when node or node_modules/three is missing.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
SCRIPT = Path(__file__).with_name("unit.mjs")

pytestmark = pytest.mark.skipif(
    shutil.which("node") is None or not (REPO / "node_modules/three/package.json").is_file(),
    reason="node or node_modules/three missing (run `npm ci`)",
)

T = np.linspace(0.0, 1.0, 201)
rng = np.random.default_rng(7)
P = rng.normal(size=(50, 3))
Q = rng.normal(size=(50, 3))


@pytest.fixture(scope="module")
def out() -> dict:
    arg = {"t": [*T.tolist(), -0.5, 1.5], "p": P.ravel().tolist(), "q": Q.ravel().tolist()}
    proc = subprocess.run(
        ["node", str(SCRIPT), json.dumps(arg)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return json.loads(proc.stdout.splitlines()[-1])


def test_viridis_matches_matplotlib(out: dict) -> None:
    import matplotlib

    ref = matplotlib.colormaps["viridis"](T)[:, :3]
    js = np.array(out["viridis"][: len(T)])
    stops = np.arange(0, len(T), 10)  # t = 0, 0.05, ..., 1: the table's own stops
    assert np.abs(js[stops] - ref[stops]).max() <= 5e-4 + 1e-12
    # between stops a chord of a smooth curve: 0.013 at most (dense check in matplotlib)
    assert np.abs(js - ref).max() < 0.015
    # outside [0, 1] the map clamps to its ends
    assert out["viridis"][-2] == out["viridis"][0]
    assert out["viridis"][-1] == out["viridis"][len(T) - 1]


def test_displacement_is_the_vertex_distance(out: dict) -> None:
    ref = np.linalg.norm(P.astype(np.float32) - Q.astype(np.float32), axis=1)
    np.testing.assert_allclose(out["displacement"], ref, rtol=1e-6, atol=1e-6)


def test_loss_series_accumulation(out: dict) -> None:
    assert out["accumulated"] == [[0, 10], [3, 6], [5, 4]]
    assert out["afterMemberSwitch"] == [[0, 7]]
    assert out["sameMember"] == [[0, 7], [1, 5]]
    # a full list replaces the samples; records without a loss are skipped
    assert out["fullList"] == [[0, 3], [1, 2]]
    assert out["noInfo"] == 0
    assert out["toSeries"] == [[0, 1], [7, 0.5]]


def test_items_of_list_answers(out: dict) -> None:
    assert out["itemsOf"] == [2, 3, 1, 0]
