"""Meshes and files the lineup.meshio tests share (imported as ``tests.lineup.meshio.helpers``)."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from lineup.errors import LineupInputError, MeshError
from lineup.meshio import Mesh as LMesh

#: Words of a Python exception that must never reach a user's error message.
PYTHON_WORDS = ("Error:", "Traceback", "KeyError", "UnboundLocalError", "object has no",
                "local variable", "NoneType")


def tetra() -> LMesh:
    """The unit tetrahedron, outward faces."""
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return LMesh(V, F, "tetra")


def grid(n: int = 12, seed: int = 0) -> LMesh:
    """A jittered open grid with a scrambled vertex order (order must survive I/O)."""
    rng = np.random.default_rng(seed)
    ij = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2)
    V = np.c_[ij + rng.uniform(-0.2, 0.2, ij.shape), rng.normal(0, 0.1, len(ij))]
    idx = lambda i, j: i * n + j  # noqa: E731
    F = []
    for i in range(n - 1):
        for j in range(n - 1):
            F += [(idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)), (idx(i, j), idx(i + 1, j + 1),
                                                                  idx(i, j + 1))]
    perm = rng.permutation(len(V))
    inv = np.argsort(perm)
    return LMesh(V[perm], inv[np.asarray(F)], "grid")


def obj_text(V: np.ndarray, polys: list[list[int]]) -> bytes:
    """An OBJ file of ``V`` and polygons ``polys`` (0-based), full precision."""
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in V]
    lines += ["f " + " ".join(str(i + 1) for i in p) for p in polys]
    return ("\n".join(lines) + "\n").encode()


def error_code(exc_info: pytest.ExceptionInfo) -> str:
    """The ``code`` of the input error ``exc_info`` caught."""
    assert isinstance(exc_info.value, LineupInputError)
    return exc_info.value.code


def assert_user_terms(err: MeshError) -> None:
    """The message speaks of the file, never of a Python exception."""
    assert not any(w in err.detail for w in PYTHON_WORDS), err.detail


def glb_bytes(doc: dict, binary: bytes = b"") -> bytes:
    """A GLB container of ``doc`` and ``binary`` (chunks padded as the spec says)."""
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    binary += b"\0" * (-len(binary) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    if binary:
        body += struct.pack("<II", len(binary), 0x004E4942) + binary
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body


def gltf_with_uri(uri: str) -> bytes:
    """A one-triangle .gltf whose only buffer is ``uri``."""
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"uri": uri, "byteLength": 36}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 36}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
             "min": [0, 0, 0], "max": [1, 1, 0]}
        ],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}],
        "scenes": [{"nodes": [0]}],
        "scene": 0,
    }
    return json.dumps(doc).encode()


def instanced_glb(mesh: LMesh, n_nodes: int) -> bytes:
    """One glTF mesh, ``n_nodes`` nodes instancing it side by side."""
    pos = mesh.vertices.astype("<f4").tobytes()
    ind = mesh.faces.astype("<u4").tobytes()
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": len(pos) + len(ind)}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(pos)},
                        {"buffer": 0, "byteOffset": len(pos), "byteLength": len(ind)}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": mesh.n_vertices, "type": "VEC3",
             "min": mesh.vertices.min(0).tolist(), "max": mesh.vertices.max(0).tolist()},
            {"bufferView": 1, "componentType": 5125, "count": 3 * mesh.n_faces,
             "type": "SCALAR"},
        ],
        "meshes": [{"name": "car", "primitives": [{"attributes": {"POSITION": 0},
                                                    "indices": 1}]}],
        "nodes": [{"mesh": 0, "translation": [3.0 * i, 0, 0]} for i in range(n_nodes)],
        "scenes": [{"nodes": list(range(n_nodes))}],
        "scene": 0,
    }
    return glb_bytes(doc, pos + ind)


def triangle_doc(**accessor) -> dict:
    """A one-triangle glTF document whose POSITION accessor has ``accessor``'s fields."""
    doc = {
        "asset": {"version": "2.0"},
        "accessors": [{"componentType": 5126, "count": 3, "type": "VEC3", **accessor}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}],
        "scenes": [{"nodes": [0]}],
    }
    return doc


def big_obj(path, side: int) -> int:
    """An OBJ of a side x side grid with normals, texture coordinates and full-precision
    coordinates: ~250 bytes per vertex, the kind of file an exporter writes."""
    ij = np.stack(np.meshgrid(np.arange(side), np.arange(side), indexing="ij"), -1)
    ij = ij.reshape(-1, 2).astype(float)
    V = np.c_[ij + 0.123456789012345, np.sin(ij[:, 0]) * 0.1]
    k = (np.arange(side - 1)[:, None] * side + np.arange(side - 1)[None, :]).ravel() + 1
    with open(path, "w") as fh:
        np.savetxt(fh, V, fmt="v %.17g %.17g %.17g")
        np.savetxt(fh, np.tile([0.57735026918962573] * 3, (len(V), 1)), fmt="vn %.17g %.17g %.17g")
        np.savetxt(fh, V[:, :2] / side, fmt="vt %.17g %.17g")
        tri = np.r_[np.c_[k, k + side, k + side + 1], np.c_[k, k + side + 1, k + 1]]
        np.savetxt(fh, np.repeat(tri, 3, axis=1), fmt="f %d/%d/%d %d/%d/%d %d/%d/%d")
    return path.stat().st_size


# the ``finish`` callables of lineup.meshio.ingest_mesh's tests: module-level, so that
# they pickle by reference into the parse child


def finish_where(mesh: LMesh) -> tuple[int, int, str, int]:
    """The mesh's counts and hash, and the process that saw it."""
    import os

    return mesh.n_vertices, mesh.n_faces, mesh.geometry_hash, os.getpid()


def finish_refusing(mesh: LMesh) -> None:
    """A finish that finds the file at fault."""
    raise MeshError(f"no surface left of {mesh.n_faces} faces", code="degenerate-faces",
                    faces=mesh.n_faces)


def finish_failing(mesh: LMesh) -> None:
    """A finish whose own resource fails (a store): not the file's fault."""
    raise OSError("the store is read-only")
