"""Writing meshes: one format's writer from the dispatch table, vertex order kept."""

from __future__ import annotations

from pathlib import Path

from ..errors import MeshError
from ..exports import export_lineup, scene_format
from ..mesh import LineupMember, Mesh
from ..surface import surface_of
from .formats import WRITE_FORMATS, WRITERS, obj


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
    """Write ``mesh`` to ``path``; the format comes from the extension (an OBJ that
    wears materials gets its ``.mtl`` and texture images beside it; ``.usdz``,
    ``.usd``/``.usda`` and ``.step``/``.stp`` are one-member scenes of
    :mod:`lineup.exports`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fmt = scene_format(path.suffix)
    if fmt in ("usd", "usdz", "step"):  # a one-member scene (lineup.exports)
        path.write_bytes(export_lineup([LineupMember(mesh.name, mesh)], fmt))
        return path
    if path.suffix.lower() == ".obj" and surface_of(mesh) is not None:
        # the materials and textures beside it, as OBJ keeps them
        text, files = obj.write_mtl(mesh, path.stem)
        if text:
            (path.with_suffix(".mtl")).write_text(text)
            for name, data in files.items():
                (path.parent / name).write_bytes(data)
        path.write_bytes(obj.write(mesh, path.with_suffix(".mtl").name if text else None))
        return path
    path.write_bytes(export_mesh(mesh, path.suffix))
    return path
