"""A held-out Umetani car fitted as the bench fits it: the car re-meshed by a recipe,
fitted onto the next car with the other five as the prior (shared by the tests of the
stages that such a fit exercises end to end)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lineup.fit import FitResult, fit_mesh, synthetic
from lineup.meshio import load_mesh


def held_out_fit(paths: list[Path], car: int, recipe: str
                 ) -> tuple[FitResult, synthetic.Case]:
    """Umetani car ``car`` re-meshed by ``recipe`` and fitted onto car ``car + 1``
    (skips where the six cars are not all there)."""
    ms = [load_mesh(p) for p in paths]
    if len(ms) < 6:
        pytest.skip("needs all six Umetani cars")
    case = synthetic.remesh(ms[car], recipe)
    r = fit_mesh(case.mesh, ms[(car + 1) % 6], [m for i, m in enumerate(ms) if i != car])
    return r, case


def correspondence(result: FitResult, case: synthetic.Case) -> np.ndarray:
    """Each fitted vertex's distance to its true place, a fraction of the diagonal."""
    truth = result.similarity.apply(case.truth)
    return np.linalg.norm(result.mesh.vertices - truth, axis=1) / np.linalg.norm(
        np.ptp(truth, axis=0))
