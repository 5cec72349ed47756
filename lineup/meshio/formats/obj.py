"""Wavefront OBJ: text ``v`` / ``f`` lines, read by trimesh, written by hand.

Quads and larger polygons are fan-triangulated by trimesh deterministically from the
face lines alone, so two files with the same ``f`` lines give the same triangle list
and therefore the same :attr:`~lineup.mesh.Mesh.topology_id`. ``maintain_order`` keeps
the ``v`` lines' order (no re-indexing by texture/normal tuples).
"""

from __future__ import annotations

from typing import Any

from ...mesh import Mesh
from ..sniff import require_text
from .common import Reader, load_with_trimesh, write_text


def sniff(data: bytes) -> None:
    """OBJ is text: binary data is refused before parsing."""
    require_text(data, "obj")


def _line_count(data: bytes, prefixes: tuple[bytes, ...]) -> int:
    return sum(data.count(b"\n" + p) + data.startswith(p) for p in prefixes)


def header_counts(data: bytes) -> tuple[int, int]:
    """``v`` and ``f`` lines (a polygon line is at least one triangle: a lower bound)."""
    return _line_count(data, (b"v ", b"v\t")), _line_count(data, (b"f ", b"f\t"))


def read(data: bytes, max_vertices: int, max_faces: int) -> Any:
    """The trimesh object of a checked OBJ file (a ``Scene`` for several objects)."""
    return load_with_trimesh(data, "obj")


def write(mesh: Mesh) -> bytes:
    """OBJ text, vertices in order, 9 significant digits (float32 round-trip exact)."""
    header = f"# {mesh.name}: {mesh.n_vertices} vertices, {mesh.n_faces} faces (lineup)\n"
    return write_text(mesh, header, "v %.9g %.9g %.9g", "f %d %d %d", base=1)


READER = Reader(sniff, header_counts, read)
