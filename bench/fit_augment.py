"""``bench/fit.py`` with the cage prior's members augmented by spectral mixes (issue 19;
measured, not landed: docs/fit.md, *More members from spectral mixes*).

For every ordered pair ``(A, B)`` of the prior's members (5 on the Umetani cars) the mix
``[0, K)`` of ``A`` + ``[K, top)`` of ``B`` (each in its own cotangent basis,
``mix_from_bases``) joins the members of :class:`lineup.fit.cage.CageModel` -- in the
cage fit's modes (``AUG_MODE=morph``), in the lines of the line step (``lines``) or in
both (``both``); ``anchored`` stays the members'. ``AUG_KIND=mid`` is the control: the
pairwise midpoints (no new direction) instead of the mixes. Every argument goes to
``bench/fit.py``.

Usage::

    AUG_MODE=morph AUG_K=100 [AUG_GAIN=1] [AUG_KIND=mix] \\
        python bench/fit_augment.py --methods ours --umetani 4,5 --styles gt
"""

from __future__ import annotations

import dataclasses
import os
import runpy
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from lineup.fit.cage import CageModel, VertexLines  # noqa: E402
from lineup.mesh import Mesh  # noqa: E402
from lineup.spectral.basis import Basis, compute_basis  # noqa: E402
from lineup.spectral.mixing import mix_from_bases  # noqa: E402
from lineup.spectral.weights import MixWeights  # noqa: E402

MODE = os.environ.get("AUG_MODE", "morph")
K = int(os.environ.get("AUG_K", "100"))
GAIN = float(os.environ.get("AUG_GAIN", "1.0"))
KIND = os.environ.get("AUG_KIND", "mix")
_bases: dict[bytes, Basis] = {}
#: id of the model the fit uses -> (the members' model, the augmented one)
_models: dict[int, tuple[CageModel, CageModel]] = {}


def _basis(V: np.ndarray, F: np.ndarray) -> Basis:
    key = V.tobytes()
    if key not in _bases:
        _bases[key] = compute_basis(Mesh(V, F, "member"), K + 1)
    return _bases[key]


def extra_members(members: list[np.ndarray], F: np.ndarray) -> list[np.ndarray]:
    """The 20 mixes of 5 members (or the control's 2 x 10 midpoints)."""
    pairs = [(a, b) for i, a in enumerate(members) for j, b in enumerate(members) if i != j]
    if KIND == "mid":
        return [0.5 * (a + b) for a, b in pairs]
    w = MixWeights(content_band=(0, K), style_band=(K, None), style_gain=GAIN)
    return [mix_from_bases(_basis(a, F), a, _basis(b, F), b, w) for a, b in pairs]


_from_members = CageModel.from_members.__func__  # type: ignore[attr-defined]
_from_model = VertexLines.from_model.__func__  # type: ignore[attr-defined]


def from_members(cls, members, faces, energy=0.999):  # noqa: ANN001, ANN201
    base = _from_members(cls, members, faces, energy)
    if base is None:
        return base
    plain = [np.asarray(m, dtype=np.float64) for m in members]
    aug = _from_members(cls, plain + extra_members(plain, faces), faces, energy)
    if aug is None:
        return base
    aug = dataclasses.replace(aug, anchored=base.anchored)
    chosen = aug if MODE in ("morph", "both") else base
    _models[id(chosen)] = (base, aug)
    return chosen


def from_model(cls, model):  # noqa: ANN001, ANN201
    base, aug = _models.get(id(model), (model, model))
    return _from_model(cls, aug if MODE in ("lines", "both") else base)


CageModel.from_members = classmethod(from_members)  # type: ignore[method-assign,assignment]
VertexLines.from_model = classmethod(from_model)  # type: ignore[method-assign,assignment]

if __name__ == "__main__":
    sys.argv = [str(REPO / "bench" / "fit.py"), *sys.argv[1:]]
    runpy.run_path(sys.argv[0], run_name="__main__")
