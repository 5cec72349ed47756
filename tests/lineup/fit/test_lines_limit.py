"""``bench/fit_lines.py``'s measures of the line model's limit, on known answers."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from lineup.meshio import load_mesh

BENCH = Path(__file__).resolve().parents[3] / "bench" / "fit_lines.py"


def _limits():  # noqa: ANN202
    spec = importlib.util.spec_from_file_location("fit_lines", BENCH)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.limits


def test_a_member_lies_on_its_line_and_a_third_car_does_not(umetani_paths) -> None:  # noqa: ANN001
    """With two members every vertex's spread is one segment, so each member's vertex
    is exactly on its line (and plane), the line step started there on the member's
    own surface stays put, and the modes (one) explain its line coordinate exactly.
    A car that is not a member is off its line."""
    ms = [load_mesh(p) for p in umetani_paths[:3]]
    limits = _limits()
    pair = [ms[0].vertices, ms[1].vertices]
    r = limits(pair, ms[0].vertices, ms[0].faces)
    assert r["k"] == 1
    for name in ("line", "plane", "modes"):
        assert r[name] < 1e-7, (name, r[name])
    # the line step started exactly on the surface: all but a few vertices stay put to
    # rounding; where the line touches the surface at the vertex (the signed distance
    # there is +-1e-16, its sign rounding noise) a few move within one sample step
    # (measured: 32 of 6146, 0.008 % over all)
    assert r["crossing"] < 0.05
    other = limits(pair, ms[2].vertices, ms[2].faces)
    assert other["line"] > 0.1  # % of the diagonal
    assert other["plane"] <= other["line"] + 1e-12
    assert np.isfinite(list(other.values())).all()
