"""What the CLI commands accept as a mesh: a file, or the name of a built-in car."""

from __future__ import annotations

from pathlib import Path

from .errors import MeshError
from .mesh import Mesh
from .meshio import load_mesh


def load_input_mesh(spec: str) -> Mesh:
    """A mesh file, or the name of a built-in car when no such file exists."""
    from . import cars  # lazy: lineup.cars pulls in scipy.interpolate (~1-2 s)

    path = Path(spec)
    if path.exists() or path.suffix:
        return load_mesh(path)
    if spec in cars.PROTOTYPE_NAMES + cars.STYLE_NAMES:
        return cars.car(spec)
    raise MeshError(
        f"{spec!r} is neither a mesh file nor a built-in car "
        f"({', '.join(cars.PROTOTYPE_NAMES + cars.STYLE_NAMES)})",
        code="not-found",
    )
