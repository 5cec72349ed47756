"""A glTF's appearance: TEXCOORD_0, PBR materials (with embedded base-colour images).

trimesh reads geometry with materials skipped (no image URI is ever looked at), and
its own UV path flips ``v`` (``1 - v``: not bit-exact back). So before trimesh reads
the normalised GLB, every triangle primitive is *tagged* with two application-specific
vertex attributes: ``_LINEUP_UV`` (the very TEXCOORD_0 accessor, read raw) and
``_LINEUP_MATERIAL`` (the primitive's material index, or -1, per vertex). trimesh keeps
``_``-attributes on each geometry through its scene flattening, so the surface comes out
in exactly the order the geometry does (:func:`lineup.meshio.parse.flatten`). The
materials themselves are read from the JSON: metallic-roughness factors, the
``baseColorTexture``'s image from a buffer view or a ``data:`` URI (other URIs: no
texture).
"""

from __future__ import annotations

import base64
from typing import Any

import numpy as np

from ....surface import TAG_MATERIAL, TAG_UV, Material, Texture, image_mime
from .document import items, view_bytes


def wears_something(doc: dict[str, Any]) -> bool:
    """Whether any primitive has TEXCOORD_0 or a material."""
    for mesh in items(doc, "meshes"):
        for prim in mesh.get("primitives", []) if isinstance(mesh, dict) else []:
            if isinstance(prim, dict) and ("material" in prim or "TEXCOORD_0" in
                                           (prim.get("attributes") or {})):
                return True
    return False


def _image(doc: dict[str, Any], buffers: list[bytes], tex: Any) -> Texture | None:
    textures, images = items(doc, "textures"), items(doc, "images")
    if not isinstance(tex, dict) or not isinstance(tex.get("index"), int):
        return None
    if not 0 <= tex["index"] < len(textures):
        return None
    src = textures[tex["index"]].get("source")
    if not isinstance(src, int) or not 0 <= src < len(images):
        return None
    img = images[src]
    data = None
    if isinstance(img.get("bufferView"), int):
        b, start, length = view_bytes(doc, buffers, img["bufferView"])
        data = bytes(buffers[b][start : start + length])
    elif isinstance(img.get("uri"), str) and img["uri"].startswith("data:"):
        try:
            data = base64.b64decode(img["uri"].split(",", 1)[1])
        except (IndexError, ValueError):
            data = None
    mime = image_mime(data) if data else None
    return Texture(data, mime, img.get("name") or f"image{src}") if data and mime else None


def read_materials(doc: dict[str, Any], buffers: list[bytes]) -> list[Material]:
    """The document's materials (glTF defaults where a field is absent)."""
    out = []
    for i, m in enumerate(items(doc, "materials")):
        m = m if isinstance(m, dict) else {}
        pbr = m.get("pbrMetallicRoughness") or {}
        color = pbr.get("baseColorFactor", [1.0, 1.0, 1.0, 1.0])
        try:
            base = tuple(float(c) for c in color)[:4]
            base = base if len(base) == 4 else (1.0, 1.0, 1.0, 1.0)
        except (TypeError, ValueError):
            base = (1.0, 1.0, 1.0, 1.0)
        out.append(Material(
            name=str(m.get("name") or f"material{i}"), base_color=base,  # type: ignore[arg-type]
            metallic=float(pbr.get("metallicFactor", 1.0)),
            roughness=float(pbr.get("roughnessFactor", 1.0)),
            texture=_image(doc, buffers, pbr.get("baseColorTexture")),
            double_sided=bool(m.get("doubleSided", False)), source=f"gltf:{i}",
        ))
    return out


def tag_primitives(doc: dict[str, Any], binary: bytes) -> bytes:
    """Add the two ``_LINEUP_`` attributes to every triangle primitive of ``doc`` (one
    buffer, as :func:`~.normalize._one_buffer` made it); returns the grown binary."""
    accessors, views = doc.setdefault("accessors", []), doc.setdefault("bufferViews", [])
    chunks, pos = [binary], len(binary)
    for mesh in items(doc, "meshes"):
        for prim in mesh.get("primitives", []) if isinstance(mesh, dict) else []:
            attrs = prim.get("attributes") if isinstance(prim, dict) else None
            if not isinstance(attrs, dict) or not isinstance(attrs.get("POSITION"), int):
                continue
            if "TEXCOORD_0" in attrs:
                attrs[TAG_UV] = attrs["TEXCOORD_0"]
            n = accessors[attrs["POSITION"]].get("count", 0)
            mat = prim.get("material")
            value = np.full(n, mat if isinstance(mat, int) else -1, np.float32).tobytes()
            pad = -pos % 8
            chunks += [b"\0" * pad, value]
            pos += pad
            views.append({"buffer": 0, "byteOffset": pos, "byteLength": len(value)})
            pos += len(value)
            accessors.append({"bufferView": len(views) - 1, "componentType": 5126,
                              "count": n, "type": "SCALAR"})
            attrs[TAG_MATERIAL] = len(accessors) - 1
    out = b"".join(chunks)
    out += b"\0" * (-len(out) % 8)
    if doc.get("buffers"):
        doc["buffers"][0]["byteLength"] = len(out)
    elif out:
        doc["buffers"] = [{"byteLength": len(out)}]
    return out
