"""Scene formats beside GLB: one entry point for the CLI and the service's downloads.

``glb`` is :mod:`lineup.gltf` (``compression=`` none / meshopt / draco), ``usdz`` and
``usd`` are :mod:`lineup.usd` (a package with textures / one text layer), ``step`` is
:mod:`lineup.step` (tessellated AP242). :func:`convert_glb` turns a stored line-up GLB
of ours into the others, members, names, row layout, UVs and materials kept (as far as
each format carries them: see each module).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .errors import LineupInputError
from .mesh import LineupMember

#: Scene formats :func:`export_lineup` writes, and their media types.
MEDIA_TYPES: dict[str, str] = {
    "glb": "model/gltf-binary",
    "usdz": "model/vnd.usdz+zip",
    "usd": "model/vnd.usda",
    "step": "model/step",
}
SCENE_FORMATS: tuple[str, ...] = tuple(MEDIA_TYPES)
#: File suffix of each format (``.stp`` is read as step too).
SUFFIXES = {"glb": "glb", "usdz": "usdz", "usd": "usda", "step": "step"}


def scene_format(suffix: str) -> str | None:
    """The scene format of a file suffix (``.usdz``, ``.usd``/``.usda``, ``.step``/``.stp``,
    ``.glb``), else None."""
    s = suffix.lower().lstrip(".")
    return {"usda": "usd", "stp": "step"}.get(s, s if s in MEDIA_TYPES else None)


def export_lineup(members: Sequence[LineupMember], fmt: str, *,
                  translations: np.ndarray | None = None, spacing: float = 0.25,
                  **glb: Any) -> bytes:
    """``members`` as one file of ``fmt`` (``glb`` takes :func:`lineup.gltf.lineup_to_glb`'s
    keywords)."""
    if fmt == "glb":
        from .gltf import lineup_to_glb

        return lineup_to_glb(members, spacing=spacing, **glb)
    if fmt in ("usd", "usdz"):
        from .usd import lineup_to_usd

        return lineup_to_usd(members, usdz=fmt == "usdz", spacing=spacing,
                             translations=translations)
    if fmt == "step":
        from .step import lineup_to_step

        return lineup_to_step(members, spacing=spacing, translations=translations)
    raise LineupInputError(f"format must be one of {', '.join(SCENE_FORMATS)}; got {fmt!r}",
                           code="unsupported-format")


def convert_glb(data: bytes, fmt: str) -> bytes:
    """A stored (uncompressed) GLB of ours as ``fmt``, its row layout kept."""
    if fmt == "glb":
        return data
    from .gltf import read_lineup_glb

    members, T = read_lineup_glb(data)
    return export_lineup(members, fmt, translations=T)
