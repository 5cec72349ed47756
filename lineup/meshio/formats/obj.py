"""Wavefront OBJ: text ``v`` / ``f`` lines, read by trimesh, written by hand.

Quads and larger polygons are fan-triangulated by trimesh deterministically from the
face lines alone, so two files with the same ``f`` lines give the same triangle list
and therefore the same :attr:`~lineup.mesh.Mesh.topology_id`. ``maintain_order`` keeps
the ``v`` lines' order (no re-indexing by texture/normal tuples).
"""

from __future__ import annotations

import io
import re
from typing import Any

import numpy as np

from ...mesh import Mesh
from ...surface import surface_of
from ..sniff import require_text
from .common import Reader, load_with_trimesh, write_text
from .obj_plain import parse_plain_obj


def sniff(data: bytes) -> None:
    """OBJ is text: binary data is refused before parsing."""
    require_text(data, "obj")


def _line_count(data: bytes, prefixes: tuple[bytes, ...]) -> int:
    return sum(data.count(b"\n" + p) + data.startswith(p) for p in prefixes)


def header_counts(data: bytes) -> tuple[int, int]:
    """``v`` and ``f`` lines (a polygon line is at least one triangle: a lower bound)."""
    return _line_count(data, (b"v ", b"v\t")), _line_count(data, (b"f ", b"f\t"))


_APPEARANCE = re.compile(rb"(?m)^[ \t]*(?:usemtl|vt|vn)\b[^\n]*")
_CORNER_REFS = re.compile(rb"(?<=\d)/[-\d/]*")


def geometry_only(data: bytes) -> bytes:
    """The OBJ with only what trimesh must see: ``usemtl``, ``vt`` and ``vn`` lines
    blanked to ``#`` (trimesh finds the word ``usemtl`` even in a comment) and the
    ``/vt/vn`` parts of the face corners removed. trimesh splits a file at each material
    into meshes of their own, and re-indexes the vertices by ``(v, vt)`` in some files
    (the same number of ``vt`` and ``v`` lines) -- either way the ``v`` order, the
    correspondence, would be lost. What a mesh wears is read beside it from the original
    text (:mod:`.obj_surface`)."""
    if b"usemtl" not in data and b"vt" not in data:
        return data  # nothing trimesh would re-index by (no copy of a large file)
    return _CORNER_REFS.sub(b"", _APPEARANCE.sub(b"#", data))


def read(data: bytes, max_vertices: int, max_faces: int) -> Any:
    """The trimesh object of a checked OBJ file (a ``Scene`` for several objects)."""
    return load_with_trimesh(geometry_only(data), "obj")


def write(mesh: Mesh, mtllib: str | None = None) -> bytes:
    """OBJ text, vertices in order, 9 significant digits (float32 round-trip exact).

    With a :class:`~lineup.surface.Surface`: one ``vt`` per distinct UV (float32
    round-trip exact), ``f v/vt`` corners, ``usemtl`` per run of faces (and
    ``mtllib mtllib`` when given: :func:`write_mtl` writes it) -- the ``v`` lines and
    the triangles are the same as without.
    """
    header = f"# {mesh.name}: {mesh.n_vertices} vertices, {mesh.n_faces} faces (lineup)\n"
    surf = surface_of(mesh)
    if surf is None:
        return write_text(mesh, header, "v %.9g %.9g %.9g", "f %d %d %d", base=1)
    buf = io.StringIO()
    buf.write(header)
    if mtllib and surf.materials:
        buf.write(f"mtllib {mtllib}\n")
    np.savetxt(buf, mesh.vertices, fmt="v %.9g %.9g %.9g")
    F = mesh.faces + 1
    if surf.uv is not None:
        flat = surf.uv.reshape(-1, 2)
        uniq, inverse = np.unique(flat.view(np.uint64).reshape(-1), return_inverse=True)
        np.savetxt(buf, uniq.view(np.float32).reshape(-1, 2), fmt="vt %.9g %.9g")
        T = inverse.reshape(-1, 3) + 1
        rows = np.stack([F, T], axis=2).reshape(len(F), 6)
        fmt = "f %d/%d %d/%d %d/%d"
    else:
        rows, fmt = F, "f %d %d %d"
    for start, stop, m in surf.material_runs():
        if m is not None:
            buf.write(f"usemtl {surf.materials[m].name}\n")
        np.savetxt(buf, rows[start:stop], fmt=fmt)
    return buf.getvalue().encode()


def write_mtl(mesh: Mesh, stem: str) -> tuple[str, dict[str, bytes]]:
    """The MTL text of ``mesh``'s materials and its texture files (``stem-name.png``)."""
    surf = surface_of(mesh)
    out, files = io.StringIO(), {}
    for mat in surf.materials if surf is not None else ():
        r, g, b, a = mat.base_color
        ns = max(0.0, 2.0 / max(mat.roughness, 1e-3) ** 4 - 2.0)  # the reader's inverse
        out.write(f"newmtl {mat.name}\nKd {r:.9g} {g:.9g} {b:.9g}\nd {a:.9g}\nNs {ns:.6g}\n")
        if mat.texture is not None:
            ext = "png" if mat.texture.mime == "image/png" else "jpg"
            name = f"{stem}-{mat.texture.name}.{ext}"
            files[name] = mat.texture.data
            out.write(f"map_Kd {name}\n")
    return out.getvalue(), files


READER = Reader(sniff, header_counts, read, parse_plain_obj)
