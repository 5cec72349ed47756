"""Compressed and quantized glTF decoded into plain float accessors, before trimesh.

* ``EXT_meshopt_compression`` / ``KHR_meshopt_compression`` buffer views: meshoptimizer's
  own codecs (the ``meshopt`` package) -- attributes, triangles and index sequences, with
  the octahedral / quaternion / exponential (/ colour) filters undone. Order preserving:
  element ``i`` of the decoded view is element ``i`` of the encoder's input.
* ``KHR_draco_mesh_compression`` primitives: Google's Draco decoder (``DracoPy``); each
  glTF attribute is found by the Draco unique id the extension maps it to, the indices
  are Draco's faces. The vertex order is the decoder's point order, which is the file's
  order (what every viewer shows); Draco's *edgebreaker* encoder renumbers vertices
  relative to the mesh it was given, so a Draco file made elsewhere keeps its own order,
  not necessarily its source's (files written with Draco's sequential encoder -- Lineup's
  own ``compression="draco"`` -- keep the source's).
* ``KHR_mesh_quantization``: integer attributes become float32 (normalized ones as the
  specification maps them). A quantized mesh owned by one leaf node gets that node's
  transform (the dequantization) baked into its positions, so a mesh read "in its own
  coordinates" is in real units, not in the quantization grid.

Sizes are checked before anything is decoded: the decoded size of every view and
primitive comes from the counts the document declares (which the census has already
held against the vertex and face caps), the compressed bytes must lie inside their
buffer, and the decoded total is capped (:func:`decoded_budget`); after decoding, the
decoder's counts must equal the declared ones.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ....errors import DecoderMissingError, MeshError
from .document import _read_accessor, densify_sparse, invalid, items, ref, view_bytes

EXTRA = "lineup[gltf-compression]"
MESHOPT_EXTENSIONS = ("EXT_meshopt_compression", "KHR_meshopt_compression")
DRACO = "KHR_draco_mesh_compression"
QUANTIZATION = "KHR_mesh_quantization"
#: what this module decodes (document.check_extensions lets these through)
DECODED_EXTENSIONS = (*MESHOPT_EXTENSIONS, DRACO, QUANTIZATION)

_COMPONENTS = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_FILTERS = ("NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL", "COLOR")
_MODES = ("ATTRIBUTES", "TRIANGLES", "INDICES")


def decoded_budget(max_vertices: int, max_faces: int) -> int:
    """Most bytes the decoded views and primitives of one file may take: 256 bytes per
    allowed vertex (every attribute a glTF vertex may carry, generously) and 12 per
    allowed triangle."""
    return 256 * max_vertices + 12 * max_faces


def _module(name: str, what: str) -> Any:
    try:
        return __import__(name)
    except ImportError:
        raise DecoderMissingError(
            f"the glTF uses {what}; decoding it needs the {name!r} package, which is not "
            f"installed here: pip install '{EXTRA}' (or export the file without that "
            "compression)"
        ) from None


def uses(doc: dict[str, Any]) -> set[str]:
    """The decodable extensions the document names or uses."""
    named = set(doc.get("extensionsUsed", []) or []) | set(doc.get("extensionsRequired", []) or [])
    for view in items(doc, "bufferViews"):
        named |= set(view.get("extensions", {}) or {})
    for mesh in items(doc, "meshes"):
        for prim in mesh.get("primitives", []):
            if isinstance(prim, dict) and isinstance(prim.get("extensions"), dict):
                named |= set(prim["extensions"])
    return named & set(DECODED_EXTENSIONS)


def is_fallback(buf: dict[str, Any]) -> bool:
    """A meshopt fallback buffer: no data of its own (every view on it is compressed)."""
    ext = buf.get("extensions") or {}
    return any(isinstance(ext.get(e), dict) and ext[e].get("fallback") for e in MESHOPT_EXTENSIONS)


class _Out:
    """Decoded arrays appended to the document as new buffers (one per array)."""

    def __init__(self, doc: dict[str, Any], buffers: list[bytes], budget: int) -> None:
        self.doc, self.buffers, self.left = doc, buffers, budget

    def reserve(self, nbytes: int, what: str) -> None:
        if nbytes > self.left:
            raise MeshError(
                f"{what} would decode to {nbytes} bytes, past what this file may decode to "
                "under the vertex and face limits",
                code="mesh-too-large",
            )
        self.left -= nbytes

    def view(self, data: bytes, stride: int | None = None) -> int:
        self.doc["buffers"].append({"byteLength": len(data)})
        self.buffers.append(data)
        view: dict[str, Any] = {"buffer": len(self.buffers) - 1, "byteLength": len(data)}
        if stride:
            view["byteStride"] = stride
        self.doc["bufferViews"].append(view)
        return len(self.doc["bufferViews"]) - 1


def decode(doc: dict[str, Any], buffers: list[bytes], *, max_vertices: int, max_faces: int
           ) -> tuple[dict[str, Any], list[bytes]]:
    """``(doc, buffers)`` with every compressed view and primitive decoded and every
    quantized attribute made float32 (a new document; the input is not changed)."""
    used = uses(doc)
    if not used:
        return doc, buffers
    import copy

    doc = copy.deepcopy(doc)
    doc.setdefault("buffers", [])
    doc.setdefault("bufferViews", [])
    out = _Out(doc, list(buffers), decoded_budget(max_vertices, max_faces))
    if used & set(MESHOPT_EXTENSIONS):
        _meshopt_views(out)
    if DRACO in used:
        _draco_primitives(out)
    quantized = _float_attributes(out)
    _bake_dequantization(out, quantized)
    for key in ("extensionsUsed", "extensionsRequired"):
        if key in doc:
            doc[key] = [e for e in doc[key] if e not in DECODED_EXTENSIONS]
    for buf in doc["buffers"]:
        if isinstance(buf, dict) and is_fallback(buf):
            buf.pop("extensions", None)
    return doc, out.buffers


# ------------------------------------------------------------------------------ meshopt


def _meshopt_ext(out: _Out, v: int, view: dict[str, Any], name: str, ext: Any
                 ) -> tuple[int, int, str, str, int, bytes]:
    """The checked ``(count, stride, mode, filter, declared, compressed bytes)`` of one
    meshopt-compressed buffer view."""
    if not isinstance(ext, dict):
        raise invalid(f"buffer view {v}: its {name} entry is not an object")
    count, stride = ext.get("count"), ext.get("byteStride")
    mode, filt = ext.get("mode"), ext.get("filter", "NONE")
    _check_meshopt_layout(v, name, count, stride, mode, filt)
    declared = view.get("byteLength")
    if not isinstance(declared, int) or count * stride > declared:
        raise invalid(
            f"buffer view {v}: {count} x {stride} decoded bytes do not fit its byteLength "
            f"{declared!r}"
        )
    b = ref(ext.get("buffer"), len(out.buffers), f"buffer view {v} ({name})")
    start, length = ext.get("byteOffset", 0), ext.get("byteLength")
    if not (isinstance(start, int) and isinstance(length, int) and start >= 0 and length >= 0
            and start + length <= len(out.buffers[b])):
        raise invalid(f"buffer view {v}: its compressed bytes are not inside buffer {b}")
    return count, stride, mode, filt, declared, out.buffers[b][start : start + length]


def _check_meshopt_layout(v: int, name: str, count: Any, stride: Any, mode: Any, filt: Any
                          ) -> None:
    if not (isinstance(count, int) and isinstance(stride, int) and count >= 0):
        raise invalid(f"buffer view {v}: {name} needs integer count and byteStride")
    if mode not in _MODES or filt not in _FILTERS:
        raise invalid(f"buffer view {v}: {name} mode {mode!r} / filter {filt!r} unknown")
    if mode == "ATTRIBUTES" and not (0 < stride <= 256 and stride % 4 == 0):
        raise invalid(f"buffer view {v}: attribute byteStride {stride} is not 4..256 in fours")
    if mode != "ATTRIBUTES" and stride not in (2, 4):
        raise invalid(f"buffer view {v}: index byteStride {stride} is not 2 or 4")
    if mode == "TRIANGLES" and count % 3:
        raise invalid(f"buffer view {v}: a triangle list of {count} indices")


def _meshopt_views(out: _Out) -> None:
    mo = None
    for v, view in enumerate(items(out.doc, "bufferViews")):
        exts = view.get("extensions") or {}
        name = next((e for e in MESHOPT_EXTENSIONS if e in exts), None)
        if name is None:
            continue
        count, stride, mode, filt, declared, data = _meshopt_ext(out, v, view, name, exts[name])
        out.reserve(count * stride, f"buffer view {v}")
        mo = mo or _module("meshopt", f"{name} (meshopt-compressed buffers)")
        try:
            rows = mo.decode_gltf_buffer(data, count, stride, mode,
                                         None if filt == "NONE" else filt) if count else b""
        except (ValueError, RuntimeError) as exc:
            raise invalid(f"buffer view {v}: the meshopt data does not decode ({exc})"[:300]
                          ) from None
        raw = np.ascontiguousarray(rows).tobytes() if count else b""
        new = out.view(raw)
        plain = out.doc["bufferViews"].pop(new)  # the new view's place is this view's
        view.clear()
        view.update(plain)
        if mode == "ATTRIBUTES":
            view["byteStride"] = stride
        if count * stride < declared:  # the rest of the view reads as zeros
            out.buffers[view["buffer"]] = raw + b"\0" * (declared - count * stride)
            out.doc["buffers"][view["buffer"]]["byteLength"] = declared
            view["byteLength"] = declared


# ------------------------------------------------------------------------------- Draco


def _draco_primitives(out: _Out) -> None:
    dp: list[Any] = []  # the module, imported at the first Draco primitive
    for m, mesh in enumerate(items(out.doc, "meshes")):
        for p, prim in enumerate(mesh.get("primitives", [])):
            ext = (prim.get("extensions") or {}).get(DRACO) if isinstance(prim, dict) else None
            if ext is not None:
                _draco_primitive(out, f"mesh {m} primitive {p}", prim, ext, dp)


def _draco_primitive(out: _Out, what: str, prim: dict[str, Any], ext: Any, dp: list[Any]
                     ) -> None:
    """One Draco primitive decoded into plain float32 / uint32 accessors."""
    accessors = items(out.doc, "accessors")
    if not isinstance(ext, dict) or not isinstance(ext.get("attributes"), dict):
        raise invalid(f"{what}: its {DRACO} entry has no 'attributes'")
    attrs = prim.get("attributes", {})
    if "POSITION" not in attrs or "indices" not in prim:
        raise invalid(f"{what}: a Draco primitive needs POSITION and indices")
    n = accessors[ref(attrs["POSITION"], len(accessors), f"{what} POSITION")]["count"]
    k = accessors[ref(prim["indices"], len(accessors), f"{what} indices")]["count"]
    need = 4 * k + sum(
        4 * _SIZES.get(accessors[ref(attrs[s], len(accessors), f"{what} {s}")]["type"], 16)
        * n for s in ext["attributes"] if s in attrs
    )
    out.reserve(need, what)  # the declared counts, capped by the census already
    v = ref(ext.get("bufferView"), len(out.doc["bufferViews"]), f"{what} ({DRACO})")
    b, start, length = view_bytes(out.doc, out.buffers, v)
    if not dp:
        dp.append(_module("DracoPy", f"{DRACO} (Draco-compressed geometry)"))
    try:
        decoded = dp[0].decode(out.buffers[b][start : start + length])
    except Exception as exc:  # DracoPy raises its own failure types
        raise invalid(f"{what}: the Draco data does not decode ({exc})"[:300]) from None
    faces = np.asarray(getattr(decoded, "faces", np.zeros((0, 3))), np.uint32)
    points = np.asarray(decoded.points)
    if len(points) != n or faces.size != k:
        raise invalid(
            f"{what}: Draco decoded {len(points)} points and {faces.size} indices; "
            f"the accessors declare {n} and {k}"
        )
    for semantic, uid in ext["attributes"].items():
        if semantic not in attrs:
            continue
        att = decoded.get_attribute_by_unique_id(uid) if isinstance(uid, int) else None
        if att is None:
            raise invalid(f"{what}: Draco has no attribute {uid!r} for {semantic}")
        data = np.ascontiguousarray(att["data"], np.float32).reshape(n, -1)
        acc = accessors[attrs[semantic]]
        acc.update(bufferView=out.view(data.tobytes()), byteOffset=0, componentType=5126)
        acc.pop("normalized", None)
        acc.pop("sparse", None)
        if _SIZES.get(acc.get("type")) != data.shape[1]:
            acc["type"] = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}[data.shape[1]]
    ind = accessors[prim["indices"]]
    ind.update(bufferView=out.view(faces.reshape(-1).tobytes()), byteOffset=0,
               componentType=5125)
    prim["extensions"].pop(DRACO)


# ------------------------------------------------------------------------- quantization


def _float_attributes(out: _Out) -> set[int]:
    """Integer vertex attributes (KHR_mesh_quantization) as float32; returns the meshes
    whose POSITION was quantized."""
    accessors = items(out.doc, "accessors")
    done: set[int] = set()
    quantized_meshes: set[int] = set()
    for m, mesh in enumerate(items(out.doc, "meshes")):
        for prim in mesh.get("primitives", []):
            if not isinstance(prim, dict):
                continue
            for semantic, a in (prim.get("attributes") or {}).items():
                if semantic.startswith("JOINTS_") or not isinstance(a, int):
                    continue
                acc = accessors[ref(a, len(accessors), f"mesh {m} {semantic}")]
                if acc.get("componentType") in (5126, None):
                    continue
                if semantic == "POSITION":
                    quantized_meshes.add(m)
                if a in done:
                    continue
                done.add(a)
                out.reserve(4 * acc.get("count", 0) * _SIZES.get(acc.get("type"), 16),
                            f"accessor {a}")
                raw = densify_sparse(out.doc, out.buffers, a) if "sparse" in acc else (
                    _read_accessor(out.doc, out.buffers, a))
                values = raw.astype(np.float32)
                if acc.get("normalized"):
                    info = np.iinfo(raw.dtype)
                    values = np.maximum(values / np.float32(info.max), -1.0)
                    values = values.astype(np.float32)
                acc.update(bufferView=out.view(np.ascontiguousarray(values).tobytes()),
                           byteOffset=0, componentType=5126)
                for key in ("normalized", "sparse", "min", "max"):
                    acc.pop(key, None)
    return quantized_meshes


def _local_matrix(node: dict[str, Any]) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], np.float64).reshape(4, 4).T  # column-major
    t = np.asarray(node.get("translation", [0, 0, 0]), np.float64)
    x, y, z, w = np.asarray(node.get("rotation", [0, 0, 0, 1]), np.float64)
    s = np.asarray(node.get("scale", [1, 1, 1]), np.float64)
    R = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    M = np.eye(4)
    M[:3, :3] = R * s
    M[:3, 3] = t
    return M


def _bake_dequantization(out: _Out, meshes: set[int]) -> None:
    """A quantized mesh instanced by exactly one node without children: that node's
    transform (the dequantization) goes into the positions, the node becomes identity."""
    doc = out.doc
    nodes = items(doc, "nodes")
    owners: dict[int, list[int]] = {}
    for i, node in enumerate(nodes):
        if isinstance(node.get("mesh"), int):
            owners.setdefault(node["mesh"], []).append(i)
    accessors = items(doc, "accessors")
    for m in sorted(meshes):
        own = owners.get(m, [])
        if len(own) != 1 or nodes[own[0]].get("children"):
            continue
        node = nodes[own[0]]
        M = _local_matrix(node)
        if np.allclose(M, np.eye(4)):
            continue
        positions = _own_positions(doc, m)
        if positions is None:
            continue
        for a in positions:
            _transform_accessor(out, accessors[a], M)
        for key in ("matrix", "translation", "rotation", "scale"):
            node.pop(key, None)


def _own_positions(doc: dict[str, Any], m: int) -> set[int] | None:
    """The POSITION accessors of mesh ``m``, or None when another mesh shares one."""
    positions = {prim["attributes"]["POSITION"] for prim in doc["meshes"][m]["primitives"]
                 if isinstance(prim, dict) and "POSITION" in prim.get("attributes", {})}
    shared = any(
        prim.get("attributes", {}).get("POSITION") in positions
        for k, mesh in enumerate(items(doc, "meshes")) if k != m
        for prim in mesh.get("primitives", []) if isinstance(prim, dict)
    )
    return None if shared else positions


def _transform_accessor(out: _Out, acc: dict[str, Any], M: np.ndarray) -> None:
    """Apply ``M`` to a float32 VEC3 accessor made by :func:`_float_attributes` (it owns
    its buffer, so the buffer is replaced)."""
    b = out.doc["bufferViews"][acc["bufferView"]]["buffer"]
    V = np.frombuffer(out.buffers[b], np.float32, count=3 * acc["count"]).reshape(-1, 3)
    W = (V.astype(np.float64) @ M[:3, :3].T + M[:3, 3]).astype(np.float32)
    out.buffers[b] = W.tobytes() + out.buffers[b][W.nbytes:]
