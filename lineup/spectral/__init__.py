"""Spectral mesh processing and eigenspace mixing (the method of spectral-lineups.txt).

Modules: :mod:`.laplacian` (operators), :mod:`.basis` (eigenbases), :mod:`.weights`
(the mix weight spec), :mod:`.mixing` (projections, Eq. 12), :mod:`.filters`
(Chebyshev filters for the fast route), :mod:`.cache` (stored bases),
:mod:`.multilevel` (large families on a coarse level) and :mod:`.lineup` (one style ->
a family). See docs/spectral.md.
"""

from .basis import Basis, compute_basis
from .cache import BasisCache
from .laplacian import (
    Operator,
    combinatorial_laplacian,
    cotangent_stiffness,
    mass_matrix,
    operator,
)
from .lineup import prepare_prototypes, style_lineup
from .mixing import Remixer, lowpass, mean_mesh, mix, mix_from_bases, project, reconstruct
from .weights import MixWeights

__all__ = [
    "Basis",
    "BasisCache",
    "MixWeights",
    "Operator",
    "Remixer",
    "combinatorial_laplacian",
    "compute_basis",
    "cotangent_stiffness",
    "lowpass",
    "mass_matrix",
    "mean_mesh",
    "mix",
    "mix_from_bases",
    "operator",
    "prepare_prototypes",
    "project",
    "reconstruct",
    "style_lineup",
]
