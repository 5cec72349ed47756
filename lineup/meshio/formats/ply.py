"""Stanford PLY: a text header of ``element`` lines, then ASCII or binary data.

The reader passes face indices through as stored, so an out-of-range index is caught
by :func:`lineup.meshio.validate` rather than while parsing.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ...errors import MeshError
from ...mesh import Mesh
from .common import Reader, load_with_trimesh


def sniff(data: bytes) -> None:
    """Nothing cheap to check before the header (:func:`header_counts` reads it)."""


def _header(data: bytes) -> tuple[int, int, int]:
    """``(end of header, vertices, faces)`` from the ``element`` lines."""
    end = data.find(b"end_header", 0, 65536)
    if not data.startswith(b"ply") or end < 0:
        raise MeshError(
            "could not parse the .ply file: no 'ply' magic or no 'end_header' in the "
            "first 64 KiB",
            code="unparseable-mesh",
        )
    counts = {}
    for line in data[:end].splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == b"element":
            try:
                counts[parts[1].decode("ascii", "replace")] = int(parts[2])
            except ValueError:  # not digits, or more of them than any count (4300+)
                shown = line[:60].decode("ascii", "replace")
                raise MeshError(
                    f"the PLY header line '{shown}' has no element count (a whole "
                    "number of at most 19 digits)",
                    code="unparseable-mesh",
                ) from None
    return end, counts.get("vertex", 0), counts.get("face", 0)


def header_counts(data: bytes) -> tuple[int, int]:
    """The ``element vertex`` and ``element face`` counts of the header.

    Raises
    ------
    MeshError
        ``unparseable-mesh`` without the ``ply`` magic, without ``end_header`` in the
        first 64 KiB, or with an ``element`` line that has no count.
    """
    _, n_v, n_f = _header(data)
    return n_v, n_f


def read(data: bytes, max_vertices: int, max_faces: int) -> Any:
    """The trimesh object of a PLY file whose header fits the bytes that follow it.

    The truncation check comes after the caps
    (:func:`~lineup.meshio.limits.check_header_size`): a header announcing too much is a
    413, whatever follows it.
    """
    end, n_v, n_f = _header(data)
    if b"binary" in data[:end] and n_v * 12 + n_f * 13 > len(data) - end:
        raise MeshError(
            f"truncated PLY: the header announces {n_v} vertices and {n_f} faces, "
            f"which need more than the {len(data) - end} bytes that follow it",
            code="unparseable-mesh",
        )
    return load_with_trimesh(data, "ply")


def write(mesh: Mesh, colors: np.ndarray | None = None) -> bytes:
    """Binary little-endian PLY: float32 positions in order, optional uchar colours."""
    header = [
        "ply",
        "format binary_little_endian 1.0",
        f"comment {mesh.name} (lineup, vertex order preserved)",
        f"element vertex {mesh.n_vertices}",
        "property float x",
        "property float y",
        "property float z",
    ]
    vdtype = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
        vdtype += [("r", "u1"), ("g", "u1"), ("b", "u1")]
    header += [
        f"element face {mesh.n_faces}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    vert = np.empty(mesh.n_vertices, dtype=vdtype)
    vert["x"], vert["y"], vert["z"] = mesh.vertices.T.astype(np.float32)
    if colors is not None:
        c = np.asarray(colors)[:, :3].astype(np.uint8)
        vert["r"], vert["g"], vert["b"] = c.T
    face = np.empty(mesh.n_faces, dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face["n"] = 3
    face["i"] = mesh.faces.astype(np.int32)
    return ("\n".join(header) + "\n").encode() + vert.tobytes() + face.tobytes()


READER = Reader(sniff, header_counts, read)
