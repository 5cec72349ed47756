"""Writing meshes: one format's writer from the dispatch table, vertex order kept."""

from __future__ import annotations

from pathlib import Path

from ..errors import MeshError
from ..mesh import Mesh
from .formats import WRITE_FORMATS, WRITERS


def export_mesh(mesh: Mesh, file_type: str) -> bytes:
    """Serialise one mesh, vertex order kept exactly.

    OBJ, OFF and PLY are written by hand (trivial formats; we control ordering and
    precision: OBJ/OFF use 9 significant digits, i.e. float32 round-trip exact; PLY is
    binary float32). STL has no shared vertices at all. GLB goes through
    :mod:`lineup.gltf` so single members and line-ups share one writer.
    """
    ft = file_type.lower().lstrip(".")
    writer = WRITERS.get(ft)
    if writer is None:
        raise MeshError(
            f"cannot write {ft!r}; supported: {', '.join(WRITE_FORMATS)}",
            code="unsupported-format",
        )
    return writer(mesh)


def save_mesh(mesh: Mesh, path: str | Path) -> Path:
    """Write ``mesh`` to ``path``; the format comes from the extension."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(export_mesh(mesh, path.suffix))
    return path
