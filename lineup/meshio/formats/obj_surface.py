"""OBJ's appearance: ``vt`` per corner, ``usemtl`` / ``o`` / ``g`` per face, MTL files.

Read beside trimesh's geometry (which keeps the ``v`` order and drops the rest): the
``f`` lines are parsed again for their ``vt`` indices and fan-triangulated the way
trimesh does (``(0, i, i + 1)``); the result is used only when its triangles equal the
mesh's, face for face, so a UV can never land on the wrong corner. The MTL file and
its ``map_Kd`` images are read only beside a file on disk (never for uploaded bytes:
no path from a file is ever resolved there).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from ...surface import Material, Surface, Texture, image_mime

_log = logging.getLogger(__name__)


def _index(token: str, count: int) -> int:
    i = int(token)
    return i - 1 if i > 0 else count + i


def _parse(text: str) -> tuple[list[list[int]], list[list[int]], list[list[float]],
                              list[str], list[str], list[str]]:
    """Polygons (``v`` and ``vt`` indices), ``vt`` values, per-polygon material and
    group, and the ``mtllib`` names."""
    polys: list[list[int]] = []
    tpolys: list[list[int]] = []
    vts: list[list[float]] = []
    mats: list[str] = []
    groups: list[str] = []
    libs: list[str] = []
    nv, mat, group = 0, "", ""
    for line in text.splitlines():
        parts = line.split()
        if not parts:
            continue
        head = parts[0]
        if head == "v":
            nv += 1
        elif head == "vt":
            vts.append([float(x) for x in parts[1:3]])
        elif head == "f":
            toks = [p.split("/") for p in parts[1:]]
            polys.append([_index(t[0], nv) for t in toks])
            tpolys.append([_index(t[1], len(vts)) if len(t) > 1 and t[1] else -1
                           for t in toks])
            mats.append(mat)
            groups.append(group)
        elif head == "usemtl":
            mat = " ".join(parts[1:])
        elif head in ("o", "g"):
            group = " ".join(parts[1:])
        elif head == "mtllib":
            libs.append(" ".join(parts[1:]))
    return polys, tpolys, vts, mats, groups, libs


def _fan(poly: list[int]) -> list[list[int]]:
    return [[poly[0], poly[i], poly[i + 1]] for i in range(1, len(poly) - 1)]


def read_obj_surface(data: bytes, faces: np.ndarray, path: Path | None) -> Surface | None:
    """The surface of an OBJ whose trimesh faces are ``faces``, or None (no ``vt``, no
    materials and groups, or triangles that do not match)."""
    try:
        polys, tpolys, vts, mats, groups, libs = _parse(data.decode("utf-8", "replace"))
    except (ValueError, IndexError):
        return None
    tris, ttris, fmat, fgrp = [], [], [], []
    for poly, tp, m, g in zip(polys, tpolys, mats, groups, strict=True):
        fan, tfan = _fan(poly), _fan(tp)
        tris += fan
        ttris += tfan
        fmat += [m] * len(fan)
        fgrp += [g] * len(fan)
    if len(tris) != len(faces) or not np.array_equal(np.asarray(tris).reshape(-1, 3), faces):
        _log.info("OBJ surface skipped: its triangles differ from the mesh's")
        return None
    T = np.asarray(ttris, np.int64).reshape(-1, 3)
    uv = None
    if vts and len(T) and T.min() >= 0 and T.max() < len(vts):
        uv = np.asarray(vts, np.float32)[T]
    materials, face_material = _materials(fmat, libs, path)
    parts, face_part = _parts(fgrp)
    s = Surface(len(faces), uv, materials, face_material, parts, face_part)
    return None if s.empty else s


def _materials(fmat: list[str], libs: list[str], path: Path | None
               ) -> tuple[tuple[Material, ...], np.ndarray | None]:
    names = list(dict.fromkeys(fmat))
    if not any(names):
        return (), None
    library = _read_mtl(libs, path)
    table = tuple(library.get(n) or Material(name=n or "default", source=f"obj:{n}")
                  for n in names)
    index = {n: i for i, n in enumerate(names)}
    return table, np.asarray([index[m] for m in fmat], np.int32)


def _parts(fgrp: list[str]) -> tuple[tuple[str, ...], np.ndarray | None]:
    names = list(dict.fromkeys(fgrp))
    if not (len(names) > 1 or any(names)):
        return (), None
    index = {n: i for i, n in enumerate(names)}
    return tuple(n or "default" for n in names), np.asarray([index[g] for g in fgrp], np.int32)


def _read_mtl(libs: list[str], path: Path | None) -> dict[str, Material]:
    """The materials of the ``mtllib`` files beside ``path`` (none for bytes)."""
    out: dict[str, Material] = {}
    if path is None:
        return out
    for lib in libs:
        f = (path.parent / lib)
        if not f.is_file():
            continue
        out.update(parse_mtl(f.read_text("utf-8", "replace"), f.parent))
    return out


def parse_mtl(text: str, folder: Path | None) -> dict[str, Material]:
    """``newmtl`` blocks as :class:`Material` (``Kd``, ``d`` / ``Tr``, ``Ns``,
    ``map_Kd`` read from ``folder``)."""
    found: dict[str, dict[str, object]] = {}
    cur: dict[str, object] | None = None
    for line in text.splitlines():
        parts = line.split()
        if not parts:
            continue
        head, args = parts[0], parts[1:]
        if head == "newmtl":
            cur = found.setdefault(" ".join(args), {})
        elif cur is None:
            continue
        elif head in ("Kd", "d", "Tr", "Ns") and args:
            cur[head] = [float(a) for a in args[:3]]
        elif head == "map_Kd" and args:
            cur["map_Kd"] = args[-1]  # options before the file name are ignored
    return {name: _material(name, props, folder) for name, props in found.items()}


def _material(name: str, props: dict[str, object], folder: Path | None) -> Material:
    kd = list(props.get("Kd", [1.0, 1.0, 1.0]))  # type: ignore[call-overload]
    kd = (kd * 3)[:3] if len(kd) == 1 else kd[:3]
    alpha = 1.0
    if "d" in props:
        alpha = float(props["d"][0])  # type: ignore[index]
    elif "Tr" in props:
        alpha = 1.0 - float(props["Tr"][0])  # type: ignore[index]
    ns = float(props["Ns"][0]) if "Ns" in props else 100.0  # type: ignore[index]
    # Blinn-Phong exponent to roughness: alpha_ggx^2 = 2 / (Ns + 2), roughness = sqrt
    roughness = float(min(1.0, max(0.0, (2.0 / (max(ns, 0.0) + 2.0)) ** 0.25)))
    texture = None
    if folder is not None and isinstance(props.get("map_Kd"), str):
        f = folder / str(props["map_Kd"])
        if f.is_file():
            data = f.read_bytes()
            mime = image_mime(data)
            if mime:
                texture = Texture(data, mime, f.stem)
    color = tuple(float(c) if math.isfinite(c) else 1.0 for c in (*kd, alpha))
    return Material(name=name, base_color=color, metallic=0.0,  # type: ignore[arg-type]
                    roughness=roughness, texture=texture, source=f"obj:{name}")
