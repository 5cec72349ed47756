"""OBJ's appearance: ``vt`` per corner, ``usemtl`` / ``o`` / ``g`` per face, MTL files.

Read beside trimesh's geometry (which keeps the ``v`` order and drops the rest): the
``f`` lines are parsed again for their ``vt`` indices and triangulated the way trimesh
does (a quad as ``(0, 1, 2), (2, 3, 0)``, larger polygons as a fan); the result is used
only when its triangles equal the mesh's, face for face, so a UV can never land on the
wrong corner. All-triangle files are parsed with numpy; others line by line, up to
``MAX_SLOW_FACES``. The MTL file and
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
    """trimesh's triangles of one polygon: a quad as (0, 1, 2), (2, 3, 0), larger ones
    as the fan (0, i, i + 1) (the result is compared with trimesh's faces anyway)."""
    if len(poly) == 4:
        return [[poly[0], poly[1], poly[2]], [poly[2], poly[3], poly[0]]]
    return [[poly[0], poly[i], poly[i + 1]] for i in range(1, len(poly) - 1)]


#: Faces above which an OBJ that is not all triangles in one corner layout (the numpy
#: path) is not re-read for its surface (the line-by-line path: ~16 us per face).
MAX_SLOW_FACES = 500_000
_Parsed = tuple[np.ndarray, np.ndarray, list[str], list[str], list[list[float]], list[str]]


def _last_before(marks: list[int], names: list[str], at: np.ndarray) -> list[str]:
    """The name of the last mark before each line of ``at`` ("" before the first)."""
    k = np.searchsorted(np.asarray(marks, np.int64), at) - 1
    table = ["", *names]
    return [table[i + 1] for i in k.tolist()]


def _fast(data: bytes) -> _Parsed | None:
    """All-triangle OBJs with one corner layout (``v``, ``v/vt`` or ``v/vt/vn``, positive
    indices), parsed with numpy; None for anything else."""
    lines = data.split(b"\n")
    heads = [line[:2] for line in lines]
    f_at = [i for i, h in enumerate(heads) if h == b"f "]
    if not f_at:
        return None
    blob = b" ".join(lines[i][2:] for i in f_at)
    first = blob.split(None, 1)[0]
    per = first.count(b"/") + 1
    if b"//" in blob or b"-" in blob:
        return None
    tokens = blob.replace(b"/", b" ").split()
    if len(tokens) != 3 * per * len(f_at):
        return None  # polygons, or mixed corner layouts
    arr = np.fromiter(map(int, tokens), np.int64, len(tokens)).reshape(len(f_at), 3, per) - 1
    tris = arr[..., 0]
    ttris = arr[..., 1] if per > 1 else np.full_like(tris, -1)
    vt_at = [i for i, h in enumerate(heads) if h == b"vt"]
    vts: list[list[float]] = []
    if vt_at:
        words = b" ".join(lines[i][3:] for i in vt_at).split()
        vals = np.fromiter(map(float, words), np.float64, len(words))
        if len(vals) % len(vt_at):
            return None
        vts = vals.reshape(len(vt_at), -1)[:, :2].tolist()

    def marks(prefixes: tuple[bytes, ...]) -> tuple[list[int], list[str]]:
        at = [i for i, h in enumerate(heads) if h in prefixes and lines[i].split(None, 1)[0]
              in {p.strip() for p in prefixes} | {b"usemtl", b"mtllib"}]
        return at, [lines[i].split(None, 1)[1].decode("utf-8", "replace").strip()
                    if len(lines[i].split(None, 1)) > 1 else "" for i in at]

    at = np.asarray(f_at, np.int64)
    m_at, m_names = marks((b"us",))
    g_at, g_names = marks((b"o ", b"g "))
    _, libs = marks((b"mt",))
    return (tris, ttris, _last_before(m_at, m_names, at), _last_before(g_at, g_names, at),
            vts, libs)


def _slow(data: bytes, n_faces: int) -> _Parsed | None:
    if n_faces > MAX_SLOW_FACES:
        _log.info("OBJ surface skipped: %d faces of polygons or mixed layouts", n_faces)
        return None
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
    return (np.asarray(tris, np.int64).reshape(-1, 3), np.asarray(ttris, np.int64).reshape(-1, 3),
            fmat, fgrp, vts, libs)


def read_obj_surface(data: bytes, faces: np.ndarray, path: Path | None) -> Surface | None:
    """The surface of an OBJ whose trimesh faces are ``faces``, or None (no ``vt``, no
    materials and groups, or triangles that do not match)."""
    if not any(k in data for k in (b"\nvt ", b"usemtl", b"\no ", b"\ng ")):
        return None
    try:
        parsed = _fast(data) or _slow(data, len(faces))
    except (ValueError, IndexError):
        return None
    if parsed is None:
        return None
    tris, T, fmat, fgrp, vts, libs = parsed
    if len(tris) != len(faces) or not np.array_equal(tris, faces):
        _log.info("OBJ surface skipped: its triangles differ from the mesh's")
        return None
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
