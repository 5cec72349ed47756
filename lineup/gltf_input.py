"""glTF / GLB input checked and normalised *before* trimesh builds anything.

Why this module exists: trimesh trusts the document. A 325 KB GLB whose 2000 nodes all
instance one car mesh becomes 2000 copies of the car when the scene is flattened
(gigabytes, long before a vertex cap could look at the result); a document nested a
few thousand levels deep is a ``RecursionError``; an accessor without a buffer view
in a file without any ``bufferViews`` is an ``UnboundLocalError``; a ``.gltf`` buffer
without ``uri`` is a ``KeyError``; a sparse accessor is silently read as its base
values. Here the JSON is read once, with:

* a **depth bound** (:data:`MAX_JSON_DEPTH`): deeper documents are refused by name;
* **extensions we cannot decode refused by name** (:data:`UNSUPPORTED_EXTENSIONS`:
  Draco, meshopt): trimesh would otherwise hand back zero-filled placeholders;
* **every buffer, buffer view and accessor bounds-checked** against the bytes that are
  really there, with messages naming the accessor and what it is used for;
* a **census**: vertices and triangles counted through node instancing (what
  :meth:`trimesh.Scene.dump` would build) and per mesh, compared to the caps before a
  single array exists;
* **normalisation** into one self-contained GLB that trimesh reads safely: all
  buffers (``data:`` URIs decoded, external URIs refused) concatenated into one binary
  chunk, sparse accessors densified (glTF 2.0 §3.6.2.3: the base view, or zeros,
  with ``values`` written at ``indices``), accessors without a buffer view kept as the
  zeros the specification says they are.

Costs: the normalised GLB is one copy of the binary data; the census is linear in the
number of node instances, and stops as soon as a cap is passed.
"""

from __future__ import annotations

import base64
import binascii
import json
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import MeshError, MeshTooLargeError

#: Deepest JSON nesting accepted (real glTF documents stay under 10; extras rarely 20).
MAX_JSON_DEPTH = 64
#: Most node instances a scene may expand to (node paths from the scene roots).
MAX_NODE_INSTANCES = 100_000

#: Extensions whose data trimesh cannot decode here (no Draco or meshopt decoder is
#: installed): refused by name rather than read as zero-filled placeholders.
UNSUPPORTED_EXTENSIONS = {
    "KHR_draco_mesh_compression": "Draco-compressed geometry",
    "EXT_meshopt_compression": "meshopt-compressed buffers",
    "KHR_meshopt_compression": "meshopt-compressed buffers",
    "KHR_mesh_quantization": "quantized (integer) vertex positions",
}

_GLB_MAGIC = b"glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942
_COMPONENT_DTYPES = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_INDEX_DTYPES = {5121: "u1", 5123: "<u2", 5125: "<u4"}
_TRIANGLES, _TRIANGLE_STRIP, _TRIANGLE_FAN = 4, 5, 6


def _error(detail: str, code: str = "unparseable-mesh") -> MeshError:
    return MeshError(detail, code=code)


@dataclass(frozen=True)
class Census:
    """What flattening the scene would build, counted from the JSON alone.

    Attributes
    ----------
    vertices, faces
        Totals over all node instances (the single-mesh view of the file).
    largest_mesh_vertices, largest_mesh_faces
        The largest single glTF mesh (the per-mesh view of :func:`load_scene_meshes`).
    instances
        Number of node instances that carry a mesh.
    """

    vertices: int
    faces: int
    largest_mesh_vertices: int
    largest_mesh_faces: int
    instances: int


# --------------------------------------------------------------------------- reading


def split_document(data: bytes, file_type: str) -> tuple[dict[str, Any], bytes | None]:
    """The JSON document and, for a GLB, its binary chunk (``None`` when absent)."""
    if file_type == "glb":
        if len(data) < 20 or data[:4] != _GLB_MAGIC:
            raise _error("not a GLB file: missing 'glTF' magic header")
        length, ctype = struct.unpack_from("<II", data, 12)
        if ctype != _CHUNK_JSON or 20 + length > len(data):
            raise _error("not a GLB file: the first chunk is not a complete JSON chunk")
        text, pos = data[20 : 20 + length], 20 + length
        binary = None
        if pos + 8 <= len(data):
            blen, btype = struct.unpack_from("<II", data, pos)
            if btype == _CHUNK_BIN:
                if pos + 8 + blen > len(data):
                    raise _error(
                        f"truncated GLB: the binary chunk announces {blen} bytes, "
                        f"{len(data) - pos - 8} are there"
                    )
                binary = data[pos + 8 : pos + 8 + blen]
    else:
        text, binary = data, None
    doc = _parse_json(text)
    if not isinstance(doc, dict) or "asset" not in doc:
        raise _error("not a glTF file: a glTF document is a JSON object with an 'asset' entry")
    return doc, binary


def _parse_json(text: bytes) -> Any:
    try:
        doc = json.loads(text)
    except RecursionError:
        raise _error(
            f"the glTF JSON is nested too deeply (more than {MAX_JSON_DEPTH} levels)",
            code="gltf-too-deep",
        ) from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise _error(f"not a glTF file: the JSON does not parse ({exc})"[:300]) from None
    _check_depth(doc)
    return doc


def _check_depth(doc: Any) -> None:
    """Iterative (no recursion of our own) depth check of the parsed JSON."""
    stack: list[tuple[Any, int]] = [(doc, 1)]
    while stack:
        node, depth = stack.pop()
        if depth > MAX_JSON_DEPTH:
            raise _error(
                f"the glTF JSON is nested too deeply (more than {MAX_JSON_DEPTH} levels)",
                code="gltf-too-deep",
            )
        if isinstance(node, dict):
            stack.extend((v, depth + 1) for v in node.values() if isinstance(v, dict | list))
        elif isinstance(node, list):
            stack.extend((v, depth + 1) for v in node if isinstance(v, dict | list))


def _items(doc: dict[str, Any], key: str) -> list[Any]:
    value = doc.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise _error(f"glTF '{key}' must be an array of objects")
    return value


def _index(value: Any, n: int, what: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < n:
        raise _error(f"{what} refers to {value!r}, which does not exist (there are {n})")
    return value


def check_extensions(doc: dict[str, Any]) -> None:
    """Refuse, by name, extensions whose data we cannot decode."""
    named = set(doc.get("extensionsUsed", []) or []) | set(doc.get("extensionsRequired", []) or [])
    for key in ("meshes", "bufferViews"):
        for item in _items(doc, key):
            for prim in item.get("primitives", []) if key == "meshes" else [item]:
                if isinstance(prim, dict) and isinstance(prim.get("extensions"), dict):
                    named |= set(prim["extensions"])
    for ext, what in UNSUPPORTED_EXTENSIONS.items():
        if ext in named:
            raise _error(
                f"the glTF uses {ext} ({what}), which Lineup cannot decode: "
                "export the file without that compression",
                code="unsupported-gltf-feature",
            )


def _buffers(doc: dict[str, Any], binary: bytes | None, file_type: str) -> list[bytes]:
    out = []
    for i, buf in enumerate(_items(doc, "buffers")):
        uri = buf.get("uri")
        if uri is None:
            if file_type == "glb" and i == 0 and binary is not None:
                out.append(binary)
                continue
            raise _error(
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
            raise _error(f"buffer {i}: only base64 data: URIs are supported")
        try:
            out.append(base64.b64decode(payload, validate=True))
        except (binascii.Error, ValueError):
            raise _error(f"buffer {i}: the data: URI is not valid base64") from None
        declared = buf.get("byteLength")
        if isinstance(declared, int) and declared > len(out[-1]):
            raise _error(
                f"buffer {i} declares {declared} bytes but its data: URI holds {len(out[-1])}"
            )
    return out


def _view_bytes(doc: dict[str, Any], buffers: list[bytes], v: int) -> tuple[int, int, int]:
    """``(buffer, start, length)`` of buffer view ``v``, checked against the buffer."""
    views = _items(doc, "bufferViews")
    view = views[v]
    b = _index(view.get("buffer"), len(buffers), f"buffer view {v}")
    start, length = view.get("byteOffset", 0), view.get("byteLength")
    if not isinstance(start, int) or not isinstance(length, int) or start < 0 or length < 0:
        raise _error(f"buffer view {v} has an invalid byteOffset/byteLength")
    if start + length > len(buffers[b]):
        raise _error(
            f"buffer view {v} spans bytes {start}..{start + length} of buffer {b}, "
            f"which has {len(buffers[b])} bytes (truncated file?)"
        )
    return b, start, length


def _accessor_layout(acc: dict[str, Any], i: int) -> tuple[np.dtype, int, int]:
    """``(dtype, components, count)`` of accessor ``i``."""
    ctype, atype, count = acc.get("componentType"), acc.get("type"), acc.get("count")
    if ctype not in _COMPONENT_DTYPES:
        raise _error(f"accessor {i} has an unknown componentType {ctype!r}")
    if atype not in _TYPE_SIZES:
        raise _error(f"accessor {i} has an unknown type {atype!r}")
    if not isinstance(count, int) or isinstance(count, bool) or count < 0:
        raise _error(f"accessor {i} has an invalid count {count!r}")
    return np.dtype(_COMPONENT_DTYPES[ctype]), _TYPE_SIZES[atype], count


def _check_accessor(doc: dict[str, Any], buffers: list[bytes], i: int) -> None:
    acc = _items(doc, "accessors")[i]
    dtype, comps, count = _accessor_layout(acc, i)
    if "bufferView" not in acc:
        return  # zeros by the specification (or a sparse accessor's base)
    v = _index(acc["bufferView"], len(_items(doc, "bufferViews")), f"accessor {i}")
    _, _, length = _view_bytes(doc, buffers, v)
    stride = _items(doc, "bufferViews")[v].get("byteStride") or dtype.itemsize * comps
    offset = acc.get("byteOffset", 0)
    if not isinstance(offset, int) or offset < 0 or not isinstance(stride, int) or stride <= 0:
        raise _error(f"accessor {i} has an invalid byteOffset or its view an invalid byteStride")
    need = offset + (count - 1) * stride + dtype.itemsize * comps if count else 0
    if need > length:
        raise _error(
            f"accessor {i} needs {need} bytes of buffer view {v}, which has {length} "
            "(truncated or inconsistent file)"
        )


def _read_accessor(doc: dict[str, Any], buffers: list[bytes], i: int) -> np.ndarray:
    """Dense ``(count, components)`` data of accessor ``i`` (base view or zeros)."""
    acc = _items(doc, "accessors")[i]
    dtype, comps, count = _accessor_layout(acc, i)
    if "bufferView" not in acc:
        return np.zeros((count, comps), dtype)
    b, start, length = _view_bytes(doc, buffers, acc["bufferView"])
    stride = _items(doc, "bufferViews")[acc["bufferView"]].get("byteStride") or (
        dtype.itemsize * comps
    )
    raw = np.frombuffer(buffers[b], np.uint8, count=length, offset=start)
    offset = acc.get("byteOffset", 0)
    rows = np.lib.stride_tricks.as_strided(
        raw[offset:], (count, dtype.itemsize * comps), (stride, 1), writeable=False
    )
    return np.ascontiguousarray(rows).view(dtype).reshape(count, comps)


def _densify_sparse(doc: dict[str, Any], buffers: list[bytes], i: int) -> np.ndarray:
    """glTF 2.0 §3.6.2.3: start from the base view (or zeros), write ``values`` at
    ``indices``; indices must be strictly increasing and below ``count``."""
    acc = _items(doc, "accessors")[i]
    sparse = acc["sparse"]
    dtype, comps, count = _accessor_layout(acc, i)
    base = _read_accessor(doc, buffers, i).copy()
    try:
        n = sparse["count"]
        idx_spec, val_spec = sparse["indices"], sparse["values"]
        idx_dtype = np.dtype(_INDEX_DTYPES[idx_spec["componentType"]])
        ib, istart, ilen = _view_bytes(doc, buffers, idx_spec["bufferView"])
        vb, vstart, vlen = _view_bytes(doc, buffers, val_spec["bufferView"])
    except (KeyError, TypeError, IndexError):
        raise _error(f"accessor {i} has an incomplete 'sparse' object") from None
    ioff, voff = idx_spec.get("byteOffset", 0), val_spec.get("byteOffset", 0)
    if ioff + n * idx_dtype.itemsize > ilen or voff + n * comps * dtype.itemsize > vlen:
        raise _error(f"accessor {i}: its sparse indices/values do not fit their buffer views")
    idx = np.frombuffer(buffers[ib], idx_dtype, count=n, offset=istart + ioff).astype(np.int64)
    vals = np.frombuffer(buffers[vb], dtype, count=n * comps, offset=vstart + voff)
    if n and (idx.max() >= count or np.any(np.diff(idx) <= 0)):
        raise _error(
            f"accessor {i}: sparse indices must be strictly increasing and below its count "
            f"{count}"
        )
    base[idx] = vals.reshape(n, comps)
    return base


# --------------------------------------------------------------------------- census


def _primitive_counts(doc: dict[str, Any], mesh_index: int) -> tuple[int, int]:
    accessors = _items(doc, "accessors")
    mesh = _items(doc, "meshes")[mesh_index]
    verts = faces = 0
    for p, prim in enumerate(mesh.get("primitives", [])):
        if not isinstance(prim, dict) or not isinstance(prim.get("attributes"), dict):
            raise _error(f"mesh {mesh_index} primitive {p} has no 'attributes'")
        if "POSITION" not in prim["attributes"]:
            continue
        pos = _index(prim["attributes"]["POSITION"], len(accessors),
                     f"mesh {mesh_index} primitive {p} POSITION")
        n = accessors[pos].get("count", 0)
        if "indices" in prim:
            ind = _index(prim["indices"], len(accessors),
                         f"mesh {mesh_index} primitive {p} indices")
            k = accessors[ind].get("count", 0)
        else:
            k = n
        if not isinstance(n, int) or not isinstance(k, int):
            raise _error(f"mesh {mesh_index} primitive {p}: accessor counts must be integers")
        mode = prim.get("mode", _TRIANGLES)
        verts += n
        if mode == _TRIANGLES:
            faces += k // 3
        elif mode in (_TRIANGLE_STRIP, _TRIANGLE_FAN):
            faces += max(k - 2, 0)
    return verts, faces


def census(doc: dict[str, Any], max_vertices: int, max_faces: int) -> Census:
    """Count what trimesh would build, refusing as soon as a cap is passed.

    Raises
    ------
    MeshTooLargeError
        Naming the instancing when node instances multiply a mesh past a cap.
    MeshError
        A scene graph with cycles or more than :data:`MAX_NODE_INSTANCES` instances.
    """
    meshes, nodes = _items(doc, "meshes"), _items(doc, "nodes")
    per_mesh = [_primitive_counts(doc, m) for m in range(len(meshes))]
    for m, (v, f) in enumerate(per_mesh):
        _cap(v, f, max_vertices, max_faces, f"mesh {m} alone")
    scenes = _items(doc, "scenes")
    if scenes:
        s = doc.get("scene", 0)
        roots = list(scenes[_index(s, len(scenes), "the default 'scene'")].get("nodes", []))
    else:
        children = {c for n in nodes for c in n.get("children", []) if isinstance(c, int)}
        roots = [i for i in range(len(nodes)) if i not in children]
    total_v = total_f = instances = visited = 0
    uses: dict[int, int] = {}
    stack = [(_index(r, len(nodes), "a scene root"), 0) for r in roots]
    while stack:
        node, depth = stack.pop()
        visited += 1
        if depth > MAX_JSON_DEPTH or visited > MAX_NODE_INSTANCES:
            raise _error(
                "the glTF scene graph has a cycle or expands to more than "
                f"{MAX_NODE_INSTANCES} node instances",
                code="unparseable-mesh",
            )
        spec = nodes[node]
        if "mesh" in spec:
            m = _index(spec["mesh"], len(meshes), f"node {node}")
            uses[m] = uses.get(m, 0) + 1
            instances += 1
            total_v += per_mesh[m][0]
            total_f += per_mesh[m][1]
            if total_v > max_vertices or total_f > max_faces:
                m_top = max(uses, key=uses.__getitem__)
                _cap(total_v, total_f, max_vertices, max_faces,
                     f"the scene's {instances} node instances (mesh {m_top} is instanced "
                     f"{uses[m_top]} times so far)")
        for c in spec.get("children", []):
            stack.append((_index(c, len(nodes), f"node {node} child"), depth + 1))
    largest_v = max((v for v, _ in per_mesh), default=0)
    largest_f = max((f for _, f in per_mesh), default=0)
    return Census(total_v, total_f, largest_v, largest_f, instances)


def _cap(v: int, f: int, max_v: int, max_f: int, what: str) -> None:
    if v > max_v:
        raise MeshTooLargeError(
            f"{what} would make {v} vertices; the limit is {max_v}", limit=max_v
        )
    if f > max_f:
        raise MeshTooLargeError(f"{what} would make {f} faces; the limit is {max_f}", limit=max_f)


# --------------------------------------------------------------------------- normalising


def normalize(
    data: bytes, file_type: str, *, max_vertices: int, max_faces: int
) -> tuple[bytes, Census]:
    """Check ``data`` (a .glb or .gltf) and return one self-contained GLB for trimesh.

    Raises :class:`MeshError` naming the accessor, buffer, extension or limit at fault.
    """
    doc, binary = split_document(data, file_type)
    check_extensions(doc)
    buffers = _buffers(doc, binary, file_type)
    views = _items(doc, "bufferViews")
    for v in range(len(views)):
        _view_bytes(doc, buffers, v)
    accessors = _items(doc, "accessors")
    for i in range(len(accessors)):
        _check_accessor(doc, buffers, i)
    counts = census(doc, max_vertices, max_faces)

    # one binary chunk: every buffer at an 8-byte aligned offset, then densified data
    chunks, offsets, pos = [], [], 0
    for buf in buffers:
        offsets.append(pos)
        pad = -len(buf) % 8
        chunks += [buf, b"\0" * pad]
        pos += len(buf) + pad
    new_views = []
    for view in views:
        nv = dict(view)
        nv["byteOffset"] = offsets[view["buffer"]] + view.get("byteOffset", 0)
        nv["buffer"] = 0
        nv.pop("extensions", None)
        new_views.append(nv)
    new_accessors = []
    for i, acc in enumerate(accessors):
        na = dict(acc)
        if "sparse" in acc:
            dense = _densify_sparse(doc, buffers, i).tobytes()
            pad = -len(dense) % 8
            new_views.append({"buffer": 0, "byteOffset": pos, "byteLength": len(dense)})
            chunks += [dense, b"\0" * pad]
            pos += len(dense) + pad
            na.pop("sparse")
            na["bufferView"], na["byteOffset"] = len(new_views) - 1, 0
        new_accessors.append(na)
    out = dict(doc)
    out["buffers"] = [{"byteLength": pos}] if pos else []
    # trimesh reads accessors only when the key exists (zeros for those without a view)
    out["bufferViews"] = new_views
    out["accessors"] = new_accessors
    out.pop("images", None)  # materials are skipped; never let an image URI be looked at
    for key in ("textures", "materials"):
        out.pop(key, None)
    for mesh in out.get("meshes", []):
        for prim in mesh.get("primitives", []):
            if isinstance(prim, dict):
                prim.pop("material", None)
    return _glb(out, b"".join(chunks)), counts


def _glb(doc: dict[str, Any], binary: bytes) -> bytes:
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    parts = [struct.pack("<II", len(js), _CHUNK_JSON), js]
    if binary:
        parts += [struct.pack("<II", len(binary), _CHUNK_BIN), binary]
    body = b"".join(parts)
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body
