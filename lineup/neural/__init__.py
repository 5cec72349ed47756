"""Neural mesh stylization with our own MeshNet (see ``docs/neural.md``).

``features``   per-face MeshNet input (centre, corners, normal, neighbour indices)
``meshnet``    the MeshNet network, its layers L1-L4, the shipped weights
``losses``     content, Gram style, edge, normal-consistency and Laplacian terms
``styles``     built-in style meshes (cube, octahedron, decahedron, icosahedron)
``preprocess`` resampling to ~2000 faces, unit-sphere normalisation and back
``stylize``    :func:`stylize` / :func:`stylize_many`, :class:`StylizeParams`
``metrics``    quality measures (Chamfer, Hausdorff, cubeness, flips, triangle quality)
``dataset``    the generated classification set (and the Manifold40 reader)
``train``      training loop and model-card writer
``cli``        ``lineup stylize`` and ``lineup train-meshnet``

Attributes are imported lazily so ``import lineup.neural`` does not load torch.
"""

from __future__ import annotations

from typing import Any

__all__ = ["StylizeParams", "StylizeResult", "stylize", "stylize_many", "STYLE_NAMES"]


def __getattr__(name: str) -> Any:
    if name == "StylizeParams":
        from .params import StylizeParams  # torch-free: validating settings needs no torch

        return StylizeParams
    if name in ("StylizeResult", "stylize", "stylize_many"):
        from . import stylize as _s  # lazy: torch, only when used

        return getattr(_s, name)
    if name == "STYLE_NAMES":
        from .styles import STYLE_NAMES  # lazy: torch, only when used

        return STYLE_NAMES
    raise AttributeError(name)
