"""The fit's quality measures (:mod:`lineup.fit.quality`) against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from lineup.fit.quality import MAX_UNSUPPORTED_SHARE, FitReport, judge, surface_distances
from lineup.fit.surface import Surface
from tests.lineup.fit.heldout import correspondence, held_out_fit

SQUARE_V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
SQUARE_F = np.array([[0, 1, 2], [0, 2, 3]])


def two_squares(h: float) -> tuple[np.ndarray, np.ndarray]:
    """The unit square at z = 0 and its copy at z = h, one mesh (the copy's faces last)."""
    return np.vstack([SQUARE_V, SQUARE_V + [0.0, 0.0, h]]), np.vstack([SQUARE_F, SQUARE_F + 4])


def test_the_fit_to_input_half_skips_the_unsupported_faces() -> None:
    # the input is the square at z = 0 (diagonal sqrt 2); the fit is it plus a copy h
    # above, every point of which is exactly h from the input: over area-uniform samples
    # half land on each square, so the Chamfer is (h / 2 + 0) / 2 / sqrt 2 and the
    # Hausdorff h / sqrt 2 -- and 0 when the copy is marked unsupported
    h = 0.1
    X, F = two_squares(h)
    ground = Surface(SQUARE_V, SQUARE_F)
    d = np.sqrt(2.0)
    every = surface_distances(X, F, ground, count=20_000)
    assert every["chamfer"] == pytest.approx(h / 4 / d, rel=0.03)  # 0.5 +- 0.0035 landed
    assert every["hausdorff"] == pytest.approx(h / d, rel=1e-9)
    held = surface_distances(X, F, ground, count=20_000, supported=np.array([1, 1, 0, 0], bool))
    assert held["chamfer"] == pytest.approx(0.0, abs=1e-12)
    assert held["hausdorff"] == pytest.approx(0.0, abs=1e-12)
    # the input-to-fit half still sees all of the fit: a fit missing the input's part is
    # not excused (the input is the two squares, diagonal sqrt(2 + h^2); the fit the
    # lower one alone)
    upper_missing = surface_distances(SQUARE_V, SQUARE_F, Surface(X, F), count=20_000)
    assert upper_missing["hausdorff"] == pytest.approx(h / np.sqrt(2.0 + h * h), rel=1e-9)


def report(**kw: float) -> FitReport:
    base = dict(chamfer=0.001, hausdorff=0.01, normal_deviation_deg=2.0,
                normal_deviation_p95_deg=8.0, flipped_faces=0, degenerate_faces=0,
                prior_chamfer=0.005, transform={}, unit="m", up_axis="y", forward_axis="z",
                input_vertices=10, input_faces=10, fit_faces=10, template_vertices=10)
    return FitReport(**{**base, **kw})


def test_too_little_input_under_the_fit_is_refused() -> None:
    assert judge(report(unsupported_share=0.35)).passed  # a scan without its underside
    r = judge(report(unsupported_share=MAX_UNSUPPORTED_SHARE + 0.01))
    assert not r.passed
    assert r.reasons == ["the input covers only 49 % of the fitted car's surface"]


@pytest.mark.slow
def test_a_scan_without_its_underside_is_fitted_not_refused(umetani_paths) -> None:  # noqa: ANN001
    # refused before the Chamfer left out the surface with no input under it: the
    # template's floor pan is a car's width from the nearest input (Hausdorff 19 %)
    r, case = held_out_fit(umetani_paths, 4, "subdivide,decimate:0.3,no_underside,shuffle,zup_mm")
    rep = r.report
    assert rep.passed and rep.flipped_faces == 0 and rep.degenerate_faces == 0
    assert rep.extended_vertices > 0 and 0.0 < rep.unsupported_share < MAX_UNSUPPORTED_SHARE
    assert rep.chamfer < 0.005
    # issue 19's targets on the vertices the input shows (the floor pan's own are a guess)
    truth = r.similarity.apply(case.truth)
    seen = Surface(r.similarity.apply(case.vertices), case.faces).closest(truth)[0] < (
        0.01 * np.linalg.norm(np.ptp(truth, axis=0)))
    e = correspondence(r, case)[seen]
    assert e.mean() < 0.005 and np.percentile(e, 95) < 0.015
