"""Compressed GLB output: meshopt (``EXT_meshopt_compression`` + ``KHR_mesh_quantization``)
and Draco (``KHR_draco_mesh_compression``), for :mod:`lineup.gltf`.

Both keep what the uncompressed writer guarantees: **vertex ``i`` of the file is vertex
``i`` of the mesh** and the triangles keep their order (the topology id survives).

meshopt (recommended, ``compression="meshopt"``)
    Positions are quantized to 16-bit normalized integers over the member's bounding
    *cube* (one scale for all three axes, so normals need no correction):
    ``q = round((v - lo) / r * 65535)`` with ``r`` the largest extent; the mesh sits on
    a child node whose ``translation = lo`` and ``scale = r`` undo it. The step is
    ``r / 65535``, so a coordinate is off by at most ``r / 131070`` -- under
    ``7.7e-6`` of the bounding-box diagonal (``r <= diagonal``). Normals are 8-bit
    snorm through meshopt's octahedral filter, colours 16-bit unorm, indices 16-bit
    when the member has fewer than 65536 vertices. Every buffer view is compressed
    with meshopt's codecs (attributes and index-sequence modes: order preserving) into the
    GLB's binary chunk; the views themselves point into a *fallback* buffer without
    data, so both extensions are required.
Draco (``compression="draco"``)
    Positions and normals through Draco (the ``DracoPy`` wrapper) with its
    order-preserving (sequential) encoder -- Draco's edgebreaker would renumber the
    vertices, which breaks the correspondence -- and enough position bits for an error
    under :data:`DRACO_MAX_ERROR` of the diagonal (:func:`draco_bits`). Colours stay a
    plain 16-bit accessor beside the Draco primitive.

The encoders are the optional extra ``lineup[gltf-compression]`` (``meshopt``,
``DracoPy``), imported when first used; :func:`require` names the extra to install.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np

from .errors import LineupInputError

Compression = Literal["none", "meshopt", "draco"]
COMPRESSIONS: tuple[str, ...] = ("none", "meshopt", "draco")

EXT_MESHOPT = "EXT_meshopt_compression"
KHR_QUANTIZATION = "KHR_mesh_quantization"
KHR_DRACO = "KHR_draco_mesh_compression"

#: The optional extra that installs the encoders and decoders.
EXTRA = "lineup[gltf-compression]"
_MODULES = {"meshopt": ("meshopt", "meshopt"), "draco": ("DracoPy", "DracoPy")}

#: Largest Draco position error, as a fraction of the bounding-box diagonal.
DRACO_MAX_ERROR = 2.5e-5
#: Bits of Draco's normal quantization (about 0.1 degree).
DRACO_NORMAL_BITS = 12
#: Draco's compression level (0-10; the sequential encoder gains little above 7).
DRACO_LEVEL = 7

_U16 = 65535


class CompressionUnavailableError(LineupInputError):
    """A compression was asked for whose encoder is not installed (406: this server
    cannot produce that representation)."""

    code = "compression-unavailable"
    status = 406


def check_compression(compression: str) -> str:
    """``compression`` if it is one of :data:`COMPRESSIONS`, else a clear error."""
    if compression not in COMPRESSIONS:
        raise LineupInputError(
            f"compression must be one of {', '.join(COMPRESSIONS)}; got {compression!r}",
            code="invalid-compression",
        )
    return compression


def require(kind: str) -> Any:
    """The encoder module of ``kind`` (``meshopt`` or ``draco``), or an error naming the
    extra to install."""
    module, dist = _MODULES[kind]
    try:
        return __import__(module)
    except ImportError:
        raise CompressionUnavailableError(
            f"{kind} compression needs the {dist!r} package, which is not installed here: "
            f"pip install '{EXTRA}' (or ask for compression=none)"
        ) from None


def available(kind: str) -> bool:
    """Whether the encoder of ``kind`` can be imported."""
    try:
        require(kind)
    except CompressionUnavailableError:
        return False
    return True


# ----------------------------------------------------------------------- quantization


def position_quantization(vertices: np.ndarray) -> tuple[np.ndarray, float]:
    """``(lo, r)``: the bounding box's low corner and the cube's edge (>0)."""
    V = np.asarray(vertices, dtype=np.float64)
    if not len(V):
        return np.zeros(3), 1.0
    lo, hi = V.min(axis=0), V.max(axis=0)
    r = float(np.max(hi - lo))
    if not math.isfinite(r) or r <= 0.0:
        r = 1.0
    # lo and r as the float32 a viewer multiplies with, so the bound holds as written
    return lo.astype(np.float32).astype(np.float64), float(np.float32(r))


def quantize_positions(vertices: np.ndarray, lo: np.ndarray, r: float) -> np.ndarray:
    """``(n, 4)`` uint16 rows (x, y, z, 0): the 8-byte stride meshopt's codec needs."""
    q = np.rint((np.asarray(vertices, np.float64) - lo) / r * _U16)
    out = np.zeros((len(q), 4), np.uint16)
    out[:, :3] = np.clip(q, 0, _U16)
    return out


def dequantize_positions(q: np.ndarray, lo: np.ndarray, r: float) -> np.ndarray:
    return lo + r * (np.asarray(q, np.float64)[:, :3] / _U16)


def quantize_colors(colors_linear: np.ndarray) -> np.ndarray:
    """``(n, 4)`` uint16 unorm RGBA (alpha 1) of linear colours in [0, 1]."""
    c = np.clip(np.asarray(colors_linear, np.float64)[:, :3], 0.0, 1.0)
    out = np.full((len(c), 4), _U16, np.uint16)
    out[:, :3] = np.rint(c * _U16)
    return out


def draco_bits(vertices: np.ndarray, max_error: float = DRACO_MAX_ERROR) -> int:
    """Fewest position bits whose error (half a step of ``r / (2^b - 1)``, ``r`` the
    largest extent, Draco's default range) is under ``max_error`` of the diagonal."""
    V = np.asarray(vertices, np.float64)
    if not len(V):
        return 11
    ext = V.max(axis=0) - V.min(axis=0)
    r, diag = float(ext.max()), float(np.linalg.norm(ext))
    if r <= 0 or diag <= 0:
        return 11
    steps = r / (2.0 * max_error * diag)
    return int(min(30, max(11, math.ceil(math.log2(steps + 1.0)))))


# ----------------------------------------------------------------------- encoders


def meshopt_attributes(rows: np.ndarray) -> bytes:
    """Rows (each a multiple of 4 bytes) through meshopt's vertex codec (order kept)."""
    return require("meshopt").encode_gltf_buffer(np.ascontiguousarray(rows), "ATTRIBUTES")


def meshopt_indices(indices: np.ndarray) -> bytes:
    """Triangle indices through meshopt's index *sequence* codec: every index kept where
    it was (the triangle codec may rotate a triangle's corners, which would change the
    faces array and so the topology id)."""
    return require("meshopt").encode_gltf_buffer(np.ascontiguousarray(indices), "INDICES")


def meshopt_normals(normals: np.ndarray) -> np.ndarray:
    """Unit normals as ``(n, 4)`` int8 rows through the octahedral filter (8 bits)."""
    mo = require("meshopt")
    n4 = np.zeros((len(normals), 4), np.float32)
    n4[:, :3] = normals
    return mo.encode_filter_oct(n4, 4, 8).view(np.int8).reshape(-1, 4)


def draco_encode(
    vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray
) -> tuple[bytes, dict[str, int], np.ndarray, np.ndarray]:
    """One Draco primitive: ``(bytes, {semantic: unique id}, min, max)`` of the decoded
    positions (what an accessor's ``min``/``max`` must describe)."""
    dp = require("draco")
    V = np.ascontiguousarray(vertices, np.float32)
    data = dp.encode(
        V,
        np.ascontiguousarray(faces, np.uint32),
        quantization_bits=draco_bits(vertices),
        compression_level=DRACO_LEVEL,
        preserve_order=True,
        normals=np.ascontiguousarray(normals, np.float64),
        normal_quantization_bits=DRACO_NORMAL_BITS,
    )
    decoded = dp.decode(data)
    ids: dict[str, int] = {}
    for att in decoded.attributes:
        semantic = {0: "POSITION", 1: "NORMAL"}.get(int(att["attribute_type"]))
        if semantic is not None:
            ids[semantic] = int(att["unique_id"])
    P = np.asarray(decoded.points, np.float32).reshape(-1, 3)
    if P.shape != V.shape or "POSITION" not in ids:  # pragma: no cover - Draco's promise
        raise RuntimeError("the Draco encoder did not keep the vertex order")
    lo = P.min(axis=0) if len(P) else np.zeros(3, np.float32)
    hi = P.max(axis=0) if len(P) else np.zeros(3, np.float32)
    return data, ids, lo, hi
