"""The glTF JSON document: parsed with a depth bound, every reference bounds-checked.

trimesh trusts the document; here it is read once, with a **depth bound**
(:data:`MAX_JSON_DEPTH`: deeper documents are refused by name, not a
``RecursionError``), **extensions we cannot decode refused by name**
(:data:`UNSUPPORTED_EXTENSIONS`; Draco, meshopt and quantized attributes are decoded
by :mod:`.decode` -- trimesh would hand back zero-filled placeholders), and **every
buffer, buffer view and accessor checked** against the bytes that are really there,
with messages naming the accessor and what it is used for. A ``.gltf`` buffer without
``uri`` (a ``KeyError`` in trimesh) and external URIs are refused here too. The census
(:mod:`.census`) and the normalisation (:mod:`.normalize`) build on these readers.
"""

from __future__ import annotations

import base64
import binascii
import json
import struct
from typing import Any

import numpy as np

from ....errors import MeshError, describe_unreadable_text

#: Deepest JSON nesting accepted (real glTF documents stay under 10; extras rarely 20).
MAX_JSON_DEPTH = 64

#: Extensions whose data cannot be read here: refused by name rather than read as
#: zero-filled placeholders. (Draco, meshopt and quantized attributes are decoded by
#: :mod:`.decode` before trimesh; without their optional decoders they are refused there,
#: naming the extra to install.)
UNSUPPORTED_EXTENSIONS: dict[str, str] = {}

GLB_MAGIC = b"glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942
_COMPONENT_DTYPES = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_INDEX_DTYPES = {5121: "u1", 5123: "<u2", 5125: "<u4"}


def invalid(detail: str, code: str = "unparseable-mesh") -> MeshError:
    """The :class:`MeshError` of a broken document (``unparseable-mesh`` by default)."""
    return MeshError(detail, code=code)


def split_document(data: bytes, file_type: str) -> tuple[dict[str, Any], bytes | None]:
    """The JSON document and, for a GLB, its binary chunk (``None`` when absent)."""
    if file_type == "glb":
        if len(data) < 20 or data[:4] != GLB_MAGIC:
            raise invalid("not a GLB file: missing 'glTF' magic header")
        length, ctype = struct.unpack_from("<II", data, 12)
        if ctype != CHUNK_JSON or 20 + length > len(data):
            raise invalid("not a GLB file: the first chunk is not a complete JSON chunk")
        text, pos = data[20 : 20 + length], 20 + length
        binary = None
        if pos + 8 <= len(data):
            blen, btype = struct.unpack_from("<II", data, pos)
            if btype == CHUNK_BIN:
                if pos + 8 + blen > len(data):
                    raise invalid(
                        f"truncated GLB: the binary chunk announces {blen} bytes, "
                        f"{len(data) - pos - 8} are there"
                    )
                binary = data[pos + 8 : pos + 8 + blen]
    else:
        text, binary = data, None
    doc = _parse_json(text)
    if not isinstance(doc, dict) or "asset" not in doc:
        raise invalid("not a glTF file: a glTF document is a JSON object with an 'asset' entry")
    return doc, binary


def _parse_json(text: bytes) -> Any:
    try:
        doc = json.loads(text)
    except RecursionError:
        raise invalid(
            f"the glTF JSON is nested too deeply (more than {MAX_JSON_DEPTH} levels)",
            code="gltf-too-deep",
        ) from None
    except (UnicodeDecodeError, ValueError) as exc:
        reason = describe_unreadable_text(exc, "its JSON")
        raise invalid(f"not a glTF file: {reason}"[:300]) from None
    _check_depth(doc)
    return doc


def _check_depth(doc: Any) -> None:
    """Iterative (no recursion of our own) depth check of the parsed JSON."""
    stack: list[tuple[Any, int]] = [(doc, 1)]
    while stack:
        node, depth = stack.pop()
        if depth > MAX_JSON_DEPTH:
            raise invalid(
                f"the glTF JSON is nested too deeply (more than {MAX_JSON_DEPTH} levels)",
                code="gltf-too-deep",
            )
        if isinstance(node, dict):
            stack.extend((v, depth + 1) for v in node.values() if isinstance(v, dict | list))
        elif isinstance(node, list):
            stack.extend((v, depth + 1) for v in node if isinstance(v, dict | list))


def items(doc: dict[str, Any], key: str) -> list[Any]:
    """The top-level array ``key`` of the document (empty when absent), checked."""
    value = doc.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise invalid(f"glTF '{key}' must be an array of objects")
    return value


def ref(value: Any, n: int, what: str) -> int:
    """``value`` as an index into an array of ``n``; ``what`` names the referrer."""
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < n:
        raise invalid(f"{what} refers to {value!r}, which does not exist (there are {n})")
    return value


def check_extensions(doc: dict[str, Any]) -> None:
    """Refuse, by name, extensions whose data we cannot decode."""
    named = set(doc.get("extensionsUsed", []) or []) | set(doc.get("extensionsRequired", []) or [])
    for key in ("meshes", "bufferViews"):
        for item in items(doc, key):
            for prim in item.get("primitives", []) if key == "meshes" else [item]:
                if isinstance(prim, dict) and isinstance(prim.get("extensions"), dict):
                    named |= set(prim["extensions"])
    for ext, what in UNSUPPORTED_EXTENSIONS.items():
        if ext in named:
            raise invalid(
                f"the glTF uses {ext} ({what}), which Lineup cannot decode: "
                "export the file without that compression",
                code="unsupported-gltf-feature",
            )


def read_buffers(doc: dict[str, Any], binary: bytes | None, file_type: str) -> list[bytes]:
    """The bytes of every buffer: the GLB binary chunk or a ``data:`` URI, never a file."""
    out = []
    for i, buf in enumerate(items(doc, "buffers")):
        uri = buf.get("uri")
        if uri is None:
            if file_type == "glb" and i == 0 and binary is not None:
                out.append(binary)
                continue
            ext = buf.get("extensions") or {}
            if any(isinstance(ext.get(e), dict) and ext[e].get("fallback")
                   for e in ("EXT_meshopt_compression", "KHR_meshopt_compression")):
                out.append(b"")  # a meshopt fallback: its views are decoded instead
                continue
            raise invalid(
                f"buffer {i} has no 'uri' and the file has no binary chunk for it: a .gltf "
                "buffer needs a data: URI (only the first buffer of a .glb may omit it)"
            )
        if not isinstance(uri, str) or not uri.startswith("data:"):
            raise MeshError(
                f"external reference {uri!r} (buffer {i}) is not allowed: embed buffers in "
                "the file (use .glb or data: URIs)",
                code="external-reference",
            )
        head, _, payload = uri.partition(",")
        if not head.endswith(";base64"):
            raise invalid(f"buffer {i}: only base64 data: URIs are supported")
        try:
            out.append(base64.b64decode(payload, validate=True))
        except (binascii.Error, ValueError):
            raise invalid(f"buffer {i}: the data: URI is not valid base64") from None
        declared = buf.get("byteLength")
        if isinstance(declared, int) and declared > len(out[-1]):
            raise invalid(
                f"buffer {i} declares {declared} bytes but its data: URI holds {len(out[-1])}"
            )
    return out


def view_bytes(doc: dict[str, Any], buffers: list[bytes], v: int) -> tuple[int, int, int]:
    """``(buffer, start, length)`` of buffer view ``v``, checked against the buffer."""
    views = items(doc, "bufferViews")
    view = views[v]
    b = ref(view.get("buffer"), len(buffers), f"buffer view {v}")
    start, length = view.get("byteOffset", 0), view.get("byteLength")
    if not isinstance(start, int) or not isinstance(length, int) or start < 0 or length < 0:
        raise invalid(f"buffer view {v} has an invalid byteOffset/byteLength")
    if start + length > len(buffers[b]):
        raise invalid(
            f"buffer view {v} spans bytes {start}..{start + length} of buffer {b}, "
            f"which has {len(buffers[b])} bytes (truncated file?)"
        )
    return b, start, length


def _accessor_layout(acc: dict[str, Any], i: int) -> tuple[np.dtype, int, int]:
    """``(dtype, components, count)`` of accessor ``i``."""
    ctype, atype, count = acc.get("componentType"), acc.get("type"), acc.get("count")
    if ctype not in _COMPONENT_DTYPES:
        raise invalid(f"accessor {i} has an unknown componentType {ctype!r}")
    if atype not in _TYPE_SIZES:
        raise invalid(f"accessor {i} has an unknown type {atype!r}")
    if not isinstance(count, int) or isinstance(count, bool) or count < 0:
        raise invalid(f"accessor {i} has an invalid count {count!r}")
    return np.dtype(_COMPONENT_DTYPES[ctype]), _TYPE_SIZES[atype], count


def check_accessor(doc: dict[str, Any], buffers: list[bytes], i: int) -> None:
    """Accessor ``i`` fits its buffer view (one without a view reads as zeros)."""
    acc = items(doc, "accessors")[i]
    dtype, comps, count = _accessor_layout(acc, i)
    if "bufferView" not in acc:
        return  # zeros by the specification (or a sparse accessor's base)
    v = ref(acc["bufferView"], len(items(doc, "bufferViews")), f"accessor {i}")
    _, _, length = view_bytes(doc, buffers, v)
    stride = items(doc, "bufferViews")[v].get("byteStride") or dtype.itemsize * comps
    offset = acc.get("byteOffset", 0)
    if not isinstance(offset, int) or offset < 0 or not isinstance(stride, int) or stride <= 0:
        raise invalid(f"accessor {i} has an invalid byteOffset or its view an invalid byteStride")
    need = offset + (count - 1) * stride + dtype.itemsize * comps if count else 0
    if need > length:
        raise invalid(
            f"accessor {i} needs {need} bytes of buffer view {v}, which has {length} "
            "(truncated or inconsistent file)"
        )


def _read_accessor(doc: dict[str, Any], buffers: list[bytes], i: int) -> np.ndarray:
    """Dense ``(count, components)`` data of accessor ``i`` (base view or zeros)."""
    acc = items(doc, "accessors")[i]
    dtype, comps, count = _accessor_layout(acc, i)
    if "bufferView" not in acc:
        return np.zeros((count, comps), dtype)
    b, start, length = view_bytes(doc, buffers, acc["bufferView"])
    stride = items(doc, "bufferViews")[acc["bufferView"]].get("byteStride") or (
        dtype.itemsize * comps
    )
    raw = np.frombuffer(buffers[b], np.uint8, count=length, offset=start)
    offset = acc.get("byteOffset", 0)
    rows = np.lib.stride_tricks.as_strided(
        raw[offset:], (count, dtype.itemsize * comps), (stride, 1), writeable=False
    )
    return np.ascontiguousarray(rows).view(dtype).reshape(count, comps)


def densify_sparse(doc: dict[str, Any], buffers: list[bytes], i: int) -> np.ndarray:
    """glTF 2.0 §3.6.2.3: start from the base view (or zeros), write ``values`` at
    ``indices``; indices must be strictly increasing and below ``count``."""
    acc = items(doc, "accessors")[i]
    sparse = acc["sparse"]
    dtype, comps, count = _accessor_layout(acc, i)
    base = _read_accessor(doc, buffers, i).copy()
    try:
        n = sparse["count"]
        idx_spec, val_spec = sparse["indices"], sparse["values"]
        idx_dtype = np.dtype(_INDEX_DTYPES[idx_spec["componentType"]])
        ib, istart, ilen = view_bytes(doc, buffers, idx_spec["bufferView"])
        vb, vstart, vlen = view_bytes(doc, buffers, val_spec["bufferView"])
    except (KeyError, TypeError, IndexError):
        raise invalid(f"accessor {i} has an incomplete 'sparse' object") from None
    ioff, voff = idx_spec.get("byteOffset", 0), val_spec.get("byteOffset", 0)
    if ioff + n * idx_dtype.itemsize > ilen or voff + n * comps * dtype.itemsize > vlen:
        raise invalid(f"accessor {i}: its sparse indices/values do not fit their buffer views")
    idx = np.frombuffer(buffers[ib], idx_dtype, count=n, offset=istart + ioff).astype(np.int64)
    vals = np.frombuffer(buffers[vb], dtype, count=n * comps, offset=vstart + voff)
    if n and (idx.max() >= count or np.any(np.diff(idx) <= 0)):
        raise invalid(
            f"accessor {i}: sparse indices must be strictly increasing and below its count "
            f"{count}"
        )
    base[idx] = vals.reshape(n, comps)
    return base
