"""Fit the family's connectivity onto a car of any mesh (see docs/fit.md).

``fit_mesh(mesh, template, prototypes, params, progress) -> FitResult`` is the entry
point; the stages live in one flat module each: :mod:`.frame` (axes, unit, the
similarity), :mod:`.surface` (closest points, samples, decimation), :mod:`.targets`
(the symmetric ICP data term), :mod:`.morph` (the prototype set's morphable model),
:mod:`.cage` (the same family under a trilinear cage), :mod:`.landmarks`,
:mod:`.nonrigid` (bi-Laplacian ICP), :mod:`.project` (final projection and the
no-flip guard), :mod:`.quality` (the report), and
:mod:`.synthetic` (re-meshing operators that make inputs with a known answer).
"""

from .pipeline import FitParams, FitResult, fit_mesh
from .quality import FitReport

__all__ = ["FitParams", "FitReport", "FitResult", "fit_mesh"]
