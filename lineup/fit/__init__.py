"""Fit the family's connectivity onto a car of any mesh (see docs/fit.md).

``fit_mesh(mesh, template, prototypes, params, progress) -> FitResult`` is the entry
point; the stages live in one flat module each: :mod:`.frame` (axes, unit, the
similarity), :mod:`.surface` (closest points, samples, decimation), :mod:`.targets`
(the symmetric ICP data term), :mod:`.morph` (the prototype set's morphable model),
:mod:`.cage` (the same family under a trilinear cage), :mod:`.landmarks`,
:mod:`.axles` (axle stations; a member-centred prior's wheelbase matched to them),
:mod:`.nonrigid` (bi-Laplacian ICP), :mod:`.project` (final projection and the
no-flip guard), :mod:`.quality` (the report), and
:mod:`.synthetic` (re-meshing operators that make inputs with a known answer).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .pipeline import FitParams, FitResult, fit_mesh
    from .quality import FitReport

__all__ = ["FitParams", "FitReport", "FitResult", "fit_mesh"]

#: where each public name lives: imported on first use (PEP 562), so that importing
#: ``lineup.fit.cli`` -- every ``lineup`` command's parser -- does not import the
#: pipeline and its scipy.spatial (~0.2 s of a CLI run that fits nothing)
_LAZY = {"FitParams": "pipeline", "FitResult": "pipeline", "fit_mesh": "pipeline",
         "FitReport": "quality"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
