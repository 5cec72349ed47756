"""Object File Format (OFF): a counts line, then vertices and faces, as text."""

from __future__ import annotations

from typing import Any

from ...errors import MeshError
from ...mesh import Mesh
from ..sniff import require_text
from .common import Reader, load_with_trimesh, write_text


def sniff(data: bytes) -> None:
    """OFF is text: binary data is refused before parsing."""
    require_text(data, "off")


def header_counts(data: bytes) -> tuple[int, int]:
    """The vertex and face counts of the header (``OFF``, ``COFF``, ``NOFF``... or none).

    Raises
    ------
    MeshError
        ``unparseable-mesh`` when the first 64 KiB hold no counts.
    """
    tokens: list[bytes] = []
    for line in data[:65536].splitlines():
        tokens += line.split(b"#", 1)[0].split()
        if len(tokens) >= 4:
            break
    if tokens and tokens[0].upper().endswith(b"OFF"):  # OFF, COFF, NOFF...
        tokens = tokens[1:]
    try:
        return int(tokens[0]), int(tokens[1])
    except (IndexError, ValueError):
        raise MeshError(
            "not an OFF file: the header must give the vertex and face counts",
            code="unparseable-mesh",
        ) from None


def read(data: bytes, max_vertices: int, max_faces: int) -> Any:
    """The trimesh object of a checked OFF file."""
    return load_with_trimesh(data, "off")


def write(mesh: Mesh) -> bytes:
    """OFF text, vertices in order, 9 significant digits (float32 round-trip exact)."""
    header = f"OFF\n{mesh.n_vertices} {mesh.n_faces} 0\n"
    return write_text(mesh, header, "%.9g %.9g %.9g", "3 %d %d %d")


READER = Reader(sniff, header_counts, read)
