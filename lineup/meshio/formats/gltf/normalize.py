"""One self-contained GLB that trimesh reads safely, from a checked .glb or .gltf.

Compressed and quantized data (Draco, meshopt, ``KHR_mesh_quantization``) is decoded
first (:mod:`.decode`), after the census has held the declared counts against the caps;
the decoded document is then bounds-checked like any other.

All buffers (``data:`` URIs decoded, external URIs refused) are concatenated into one
binary chunk, sparse accessors densified (glTF 2.0 §3.6.2.3: the base view, or zeros,
with ``values`` written at ``indices``), accessors without a buffer view kept as the
zeros the specification says they are (trimesh crashed on them with an
``UnboundLocalError`` in a file without ``bufferViews``), and images, textures and
materials dropped, so no URI of theirs is ever looked at. The normalised GLB costs one
copy of the binary data.
"""

from __future__ import annotations

import json
import struct
from typing import Any

from ....surface import Material
from .census import Census, census
from .decode import decode
from .document import (
    CHUNK_BIN,
    CHUNK_JSON,
    check_accessor,
    check_extensions,
    densify_sparse,
    items,
    read_buffers,
    split_document,
    view_bytes,
)
from .surface import read_materials, tag_primitives


def normalize(
    data: bytes, file_type: str, *, max_vertices: int, max_faces: int
) -> tuple[bytes, Census]:
    """Check ``data`` (a .glb or .gltf) and return one self-contained GLB for trimesh.

    Raises :class:`MeshError` naming the accessor, buffer, extension or limit at fault.
    """
    glb, counts, _ = _normalize(data, file_type, max_vertices, max_faces, tag=False)
    return glb, counts


def normalize_tagged(
    data: bytes, file_type: str, *, max_vertices: int, max_faces: int
) -> tuple[bytes, list[Material]]:
    """:func:`normalize` with every primitive tagged with its UVs and material index
    (:mod:`.surface`), and the document's materials."""
    glb, _, materials = _normalize(data, file_type, max_vertices, max_faces, tag=True)
    return glb, materials


def _normalize(data: bytes, file_type: str, max_vertices: int, max_faces: int, *, tag: bool
               ) -> tuple[bytes, Census, list[Material]]:
    doc, binary = split_document(data, file_type)
    check_extensions(doc)
    buffers = read_buffers(doc, binary, file_type)
    # counted from the JSON before anything is decoded or allocated
    counts = census(doc, max_vertices, max_faces)
    doc, buffers = decode(doc, buffers, max_vertices=max_vertices, max_faces=max_faces)
    _check(doc, buffers)
    materials = read_materials(doc, buffers) if tag else []
    out, binary = _one_buffer(doc, buffers)
    if tag:
        binary = tag_primitives(out, binary)
    _drop_materials(out)
    return _glb(out, binary), counts, materials


def check_document(data: bytes, file_type: str) -> tuple[dict[str, Any], list[bytes]]:
    """The document and its buffers, every buffer view and accessor bounds-checked."""
    doc, binary = split_document(data, file_type)
    check_extensions(doc)
    buffers = read_buffers(doc, binary, file_type)
    _check(doc, buffers)
    return doc, buffers


def _check(doc: dict[str, Any], buffers: list[bytes]) -> None:
    for v in range(len(items(doc, "bufferViews"))):
        view_bytes(doc, buffers, v)
    for i in range(len(items(doc, "accessors"))):
        check_accessor(doc, buffers, i)


def _one_buffer(doc: dict[str, Any], buffers: list[bytes]) -> tuple[dict[str, Any], bytes]:
    """A copy of ``doc`` over one binary chunk: every buffer at an 8-byte aligned offset,
    then the densified data of each sparse accessor."""
    chunks, offsets, pos = [], [], 0
    for buf in buffers:
        offsets.append(pos)
        pad = -len(buf) % 8
        chunks += [buf, b"\0" * pad]
        pos += len(buf) + pad
    new_views = []
    for view in items(doc, "bufferViews"):
        nv = dict(view)
        nv["byteOffset"] = offsets[view["buffer"]] + view.get("byteOffset", 0)
        nv["buffer"] = 0
        nv.pop("extensions", None)
        new_views.append(nv)
    new_accessors = []
    for i, acc in enumerate(items(doc, "accessors")):
        na = dict(acc)
        if "sparse" in acc:
            dense = densify_sparse(doc, buffers, i).tobytes()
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
    return out, b"".join(chunks)


def _drop_materials(out: dict[str, Any]) -> None:
    """Materials are skipped; never let an image URI be looked at."""
    out.pop("images", None)
    for key in ("textures", "materials"):
        out.pop(key, None)
    for mesh in out.get("meshes", []):
        for prim in mesh.get("primitives", []):
            if isinstance(prim, dict):
                prim.pop("material", None)


def _glb(doc: dict[str, Any], binary: bytes) -> bytes:
    """``doc`` and ``binary`` as a GLB container (JSON chunk padded with spaces)."""
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    parts = [struct.pack("<II", len(js), CHUNK_JSON), js]
    if binary:
        parts += [struct.pack("<II", len(binary), CHUNK_BIN), binary]
    body = b"".join(parts)
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body
