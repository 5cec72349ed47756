"""STL, ASCII or binary: three corners per triangle and no shared vertices.

With ``process=False`` every corner stays its own vertex, so an STL cannot carry a
family's vertex correspondence; it is read and written for geometry only.
"""

from __future__ import annotations

from typing import Any

from ...errors import MeshError
from ...mesh import Mesh
from ..sniff import looks_binary
from .common import Reader, load_with_trimesh


def is_ascii(data: bytes) -> bool:
    """ASCII STL starts with ``solid`` and is text (binary headers may say ``solid`` too)."""
    return data[:5].lower() == b"solid" and not looks_binary(data)


def sniff(data: bytes) -> None:
    """A binary STL (80-byte header, uint32 count, 50 bytes per triangle) must hold the
    triangles its header announces."""
    if is_ascii(data):
        return
    if len(data) < 84:
        raise MeshError("not an STL file: too short", code="unparseable-mesh")
    count = int.from_bytes(data[80:84], "little")
    if len(data) < 84 + 50 * count or count == 0:
        raise MeshError(
            f"not a binary STL file: header announces {count} triangles "
            f"({84 + 50 * count} bytes) but the file has {len(data)} bytes",
            code="unparseable-mesh",
        )


def header_counts(data: bytes) -> tuple[int, int]:
    """Three vertices per triangle: ``endfacet`` lines (ASCII) or the binary count."""
    n = data.count(b"endfacet") if is_ascii(data) else int.from_bytes(data[80:84], "little")
    return 3 * n, n


def read(data: bytes, max_vertices: int, max_faces: int) -> Any:
    """The trimesh object of a checked STL file."""
    return load_with_trimesh(data, "stl")


def write(mesh: Mesh) -> bytes:
    """Binary STL through trimesh (the format has no vertex order to keep)."""
    return mesh.to_trimesh().export(file_type="stl")


READER = Reader(sniff, header_counts, read)
