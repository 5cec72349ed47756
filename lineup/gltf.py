"""GLB writer for single meshes and line-ups, written by hand with numpy + json.

Why by hand: the container is simple (a 12-byte header, a JSON chunk, a binary
chunk) and writing it ourselves guarantees what matters for Lineup:

* **vertex order is kept** -- the ``POSITION`` accessor lists the vertices exactly in
  mesh order, nothing is merged, split or re-indexed, so vertex ``i`` of the GLB is
  vertex ``i`` of the mesh (the spectral correspondence survives a round trip);
* one **named node + mesh per member**, with ``extras`` (method, weights, source ids)
  that viewers and the Studio read back;
* every file passes the Khronos glTF validator with zero errors (tested): accessor
  ``min``/``max`` computed from the float32 data actually stored, unit-length normals,
  4-byte aligned buffer views, JSON without NaN.

Layout of a line-up (:func:`lineup_to_glb`): the input meshes are y-up (glTF's
convention, and the Umetani cars' and the built-in cars'). Members are placed in a
row along the *horizontal axis on which they are narrowest* -- for cars (length along
z) that is x, the width axis, so the cars stand side by side like in a showroom, all
facing the same way, and a side or three-quarter view shows every profile. Each
member keeps its own coordinates; only its node ``translation`` moves it: its
bounding box is centred on its slot along the row axis, centred on 0 along the other
horizontal axis, and lowered to stand on ``y = 0``. Consecutive bounding boxes are
separated by a gap of ``spacing`` times the median member extent along the row axis,
so boxes (hence meshes) never overlap whatever the units.

Displacement colours (``displacement_colors=True``): per-vertex ``COLOR_0`` of
``|v_i - v_i^source|`` (distance of each vertex from the prototype it came from, i.e.
where the style landed), mapped through matplotlib's perceptually uniform *viridis*
colormap with **one scale for the whole line-up** (the largest member 99th
percentile, or the largest displacement when under 1 % of the vertices moved), so
colours are comparable between members. The scale is stored in the scene ``extras``
(``displacement_scale``). Colours are given in sRGB (as seen) and stored linear, as
glTF requires for ``COLOR_0``.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from . import __version__
from .errors import LineupInputError
from .mesh import LineupMember, Mesh, vertex_normals

# glTF enums
_FLOAT = 5126
_UNSIGNED_INT = 5125
_ARRAY_BUFFER = 34962
_ELEMENT_ARRAY_BUFFER = 34963
_TRIANGLES = 4

_GLB_MAGIC = 0x46546C67  # b"glTF"
_CHUNK_JSON = 0x4E4F534A  # b"JSON"
_CHUNK_BIN = 0x004E4942  # b"BIN\0"

#: Up axis of every mesh we lay out (glTF is y-up).
UP_AXIS = 1


# --------------------------------------------------------------------------- helpers


def jsonable(obj: Any) -> Any:
    """Convert ``obj`` to plain JSON types (numpy, pydantic, tuples, sets; NaN -> None).

    glTF JSON must be strict JSON, so non-finite floats become ``null``.
    """
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set | frozenset):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "model_dump"):  # pydantic models (MixWeights)
        return jsonable(obj.model_dump(mode="json"))
    if isinstance(obj, Mesh):
        return {"name": obj.name, "geometry_hash": obj.geometry_hash}
    return str(obj)


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """The sRGB electro-optical transfer function (IEC 61966-2-1), per channel."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def displacement_magnitude(mesh: Mesh, source: Mesh) -> np.ndarray:
    """``|v_i - v_i^source|`` for every vertex (requires equal vertex counts)."""
    if source.n_vertices != mesh.n_vertices:
        raise LineupInputError(
            f"member {mesh.name!r} has {mesh.n_vertices} vertices but its source "
            f"{source.name!r} has {source.n_vertices}",
            code="topology-mismatch",
        )
    return np.linalg.norm(mesh.vertices - source.vertices, axis=1)


def colormap_colors(values: np.ndarray, scale: float, cmap: str = "viridis") -> np.ndarray:
    """Map ``values / scale`` (clipped to [0, 1]) through a matplotlib colormap (sRGB)."""
    from matplotlib import colormaps  # lazy: matplotlib costs ~0.3 s to import

    t = np.clip(np.asarray(values, dtype=np.float64) / scale, 0.0, 1.0) if scale > 0 else (
        np.zeros(len(values))
    )
    return np.asarray(colormaps[cmap](t))[:, :3]


def _check_colors(colors: np.ndarray | None, n: int) -> np.ndarray | None:
    if colors is None:
        return None
    c = np.asarray(colors)
    if c.ndim != 2 or c.shape[0] != n or c.shape[1] not in (3, 4):
        raise LineupInputError(
            f"colors must be an (n, 3) or (n, 4) array with n = {n}, got shape {c.shape}",
            code="invalid-colors",
        )
    c = c[:, :3]
    if np.issubdtype(c.dtype, np.integer):
        c = c.astype(np.float64) / 255.0
    c = np.asarray(c, dtype=np.float64)
    if not np.isfinite(c).all():
        raise LineupInputError("colors contain NaN or inf", code="invalid-colors")
    return srgb_to_linear(c)


class _GlbBuilder:
    """Accumulates buffer views / accessors / meshes / nodes and packs the GLB."""

    def __init__(self) -> None:
        # the binary chunk as a list of buffers (the accessors' own float32 / uint32
        # arrays, no bytes copies), joined once in pack(); a 1.6M-vertex line-up is
        # ~75 MB per member, so every copy of the whole chunk counts
        self.chunks: list[memoryview] = []
        self.bin_size = 0
        self.buffer_views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []
        self.meshes: list[dict[str, Any]] = []
        self.nodes: list[dict[str, Any]] = []
        self.materials: list[dict[str, Any]] = []

    def _pad(self) -> None:
        if self.bin_size % 4:
            pad = 4 - self.bin_size % 4
            self.chunks.append(memoryview(b"\0" * pad))
            self.bin_size += pad

    def _view(self, data: np.ndarray, target: int) -> int:
        # every view starts on a 4-byte boundary (glTF requires accessor alignment)
        self._pad()
        buf = memoryview(np.ascontiguousarray(data)).cast("B")
        self.buffer_views.append(
            {"buffer": 0, "byteOffset": self.bin_size, "byteLength": buf.nbytes, "target": target}
        )
        self.chunks.append(buf)
        self.bin_size += buf.nbytes
        return len(self.buffer_views) - 1

    def _accessor(self, arr: np.ndarray, *, kind: str, min_max: bool) -> int:
        if kind == "SCALAR":
            data = np.ascontiguousarray(arr, dtype="<u4")
            view = self._view(data, _ELEMENT_ARRAY_BUFFER)
            acc: dict[str, Any] = {
                "bufferView": view,
                "componentType": _UNSIGNED_INT,
                "count": int(data.size),
                "type": "SCALAR",
            }
        else:
            data = np.ascontiguousarray(arr, dtype="<f4")
            view = self._view(data, _ARRAY_BUFFER)
            acc = {
                "bufferView": view,
                "componentType": _FLOAT,
                "count": int(data.shape[0]),
                "type": kind,
            }
        if min_max:
            # from the *stored* float32 / uint32 values, else the validator flags a mismatch
            acc["min"] = [v.item() for v in np.atleast_1d(data.min(axis=0))]
            acc["max"] = [v.item() for v in np.atleast_1d(data.max(axis=0))]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def material(self, name: str, base_color: Sequence[float], *, vertex_colors: bool) -> int:
        self.materials.append(
            {
                "name": name,
                "pbrMetallicRoughness": {
                    # with COLOR_0 the base colour multiplies it: keep it white then
                    "baseColorFactor": [1.0, 1.0, 1.0, 1.0] if vertex_colors else list(base_color),
                    "metallicFactor": 0.1,
                    "roughnessFactor": 0.55,
                },
                "doubleSided": False,
            }
        )
        return len(self.materials) - 1

    def add_mesh(
        self,
        mesh: Mesh,
        *,
        name: str,
        material: int,
        colors_linear: np.ndarray | None,
        extras: dict[str, Any] | None,
    ) -> int:
        pos = self._accessor(mesh.vertices, kind="VEC3", min_max=True)
        nrm = self._accessor(vertex_normals(mesh.vertices, mesh.faces), kind="VEC3", min_max=False)
        attributes = {"POSITION": pos, "NORMAL": nrm}
        if colors_linear is not None:
            attributes["COLOR_0"] = self._accessor(colors_linear, kind="VEC3", min_max=False)
        idx = self._accessor(mesh.faces.reshape(-1), kind="SCALAR", min_max=False)
        entry: dict[str, Any] = {
            "name": name,
            "primitives": [
                {"attributes": attributes, "indices": idx, "mode": _TRIANGLES, "material": material}
            ],
        }
        if extras:
            entry["extras"] = jsonable(extras)
        self.meshes.append(entry)
        return len(self.meshes) - 1

    def add_node(
        self,
        name: str,
        mesh_index: int,
        translation: Sequence[float] | None,
        extras: dict[str, Any] | None,
    ) -> int:
        node: dict[str, Any] = {"name": name, "mesh": mesh_index}
        if translation is not None and any(t != 0.0 for t in translation):
            node["translation"] = [float(t) for t in translation]
        if extras:
            node["extras"] = jsonable(extras)
        self.nodes.append(node)
        return len(self.nodes) - 1

    def pack(self, scene_name: str, scene_extras: dict[str, Any] | None) -> bytes:
        """The GLB file: header, JSON chunk, BIN chunk -- one join, no other copies."""
        self._pad()
        scene: dict[str, Any] = {"name": scene_name, "nodes": list(range(len(self.nodes)))}
        if scene_extras:
            scene["extras"] = jsonable(scene_extras)
        doc = {
            "asset": {"version": "2.0", "generator": f"lineup {__version__}"},
            "scene": 0,
            "scenes": [scene],
            "nodes": self.nodes,
            "meshes": self.meshes,
            "materials": self.materials,
            "accessors": self.accessors,
            "bufferViews": self.buffer_views,
            "buffers": [{"byteLength": self.bin_size}],
        }
        js = json.dumps(doc, separators=(",", ":"), allow_nan=False).encode("utf-8")
        js += b" " * (-len(js) % 4)  # JSON chunk padded with spaces (spec)
        total = 12 + 8 + len(js) + 8 + self.bin_size
        head = struct.pack("<III", _GLB_MAGIC, 2, total)
        return b"".join(
            [
                head,
                struct.pack("<II", len(js), _CHUNK_JSON),
                js,
                struct.pack("<II", self.bin_size, _CHUNK_BIN),
                *self.chunks,
            ]
        )


#: Body colour of members without vertex colours (a light grey-blue; linear RGBA).
BODY_COLOR = (0.55, 0.6, 0.68, 1.0)


def mesh_to_glb(
    mesh: Mesh,
    *,
    colors: np.ndarray | None = None,
    extras: dict[str, Any] | None = None,
) -> bytes:
    """One mesh as a GLB: a single node and mesh named after ``mesh.name``.

    Args:
        mesh: the geometry; vertices are written in order (no merging).
        colors: optional ``(n, 3|4)`` per-vertex sRGB colours, floats in [0, 1] or
            uint8; written linear as ``COLOR_0``.
        extras: JSON-able metadata on the node and the mesh.

    Returns:
        The GLB bytes.
    """
    b = _GlbBuilder()
    lin = _check_colors(colors, mesh.n_vertices)
    mat = b.material(mesh.name, BODY_COLOR, vertex_colors=lin is not None)
    mi = b.add_mesh(mesh, name=mesh.name, material=mat, colors_linear=lin, extras=extras)
    b.add_node(mesh.name, mi, None, extras)
    return b.pack(mesh.name, None)


def row_axis(meshes: Sequence[Mesh]) -> int:
    """The horizontal axis (0 = x or 2 = z) on which the members are narrowest."""
    ext = np.array([m.bounds[1] - m.bounds[0] for m in meshes])
    return 0 if float(np.max(ext[:, 0])) <= float(np.max(ext[:, 2])) else 2


def row_layout(meshes: Sequence[Mesh], spacing: float = 0.25) -> tuple[int, np.ndarray]:
    """Node translations that put ``meshes`` in a non-overlapping row.

    Returns:
        ``(axis, T)``: the row axis and an ``(N, 3)`` array of translations. After
        translation, bounding box ``k`` spans ``[s_k, s_k + w_k]`` along the axis with
        ``s_{k+1} = s_k + w_k + gap``, ``gap = spacing * median(w)``; the row is
        centred on 0, every box is centred on the other horizontal axis and stands on
        ``y = 0``.
    """
    if spacing < 0:
        raise LineupInputError(f"spacing must be >= 0, got {spacing}", code="invalid-spacing")
    axis = row_axis(meshes)
    other = 2 - axis
    lo = np.array([m.bounds[0] for m in meshes])
    hi = np.array([m.bounds[1] for m in meshes])
    width = hi[:, axis] - lo[:, axis]
    gap = spacing * float(np.median(width))
    starts = np.concatenate([[0.0], np.cumsum(width + gap)[:-1]])
    total = float(starts[-1] + width[-1])
    T = np.zeros((len(meshes), 3))
    T[:, axis] = starts - total / 2.0 - lo[:, axis]
    T[:, other] = -(lo[:, other] + hi[:, other]) / 2.0
    T[:, UP_AXIS] = -lo[:, UP_AXIS]
    return axis, T


def lineup_to_glb(
    members: Sequence[LineupMember],
    *,
    extras: dict[str, Any] | None = None,
    displacement_colors: bool = False,
    spacing: float = 0.25,
) -> bytes:
    """A whole line-up as one GLB: one named node + mesh per member, in a row.

    Args:
        members: the cars; names must be unique (they name nodes and meshes).
        extras: line-up level metadata, stored on the scene.
        displacement_colors: colour each member by ``|v - v_source|`` (needs every
            ``source_mesh``); see the module docstring for the scale.
        spacing: gap between neighbours as a fraction of the median member extent
            along the row axis.

    Returns:
        The GLB bytes. Each node's ``extras`` holds the member's extras plus ``index``,
        ``n_vertices``, ``topology_id``, ``geometry_hash`` and, with a source,
        ``source`` (name + geometry hash) and ``max_displacement``.
    """
    if not members:
        raise LineupInputError("a line-up needs at least one member", code="empty-lineup")
    names = [m.name for m in members]
    if len(set(names)) != len(names):
        raise LineupInputError(f"member names must be unique, got {names}", code="duplicate-names")
    disp: list[np.ndarray | None] = []
    for m in members:
        disp.append(displacement_magnitude(m.mesh, m.source_mesh) if m.source_mesh else None)
    scale = 0.0
    if displacement_colors:
        missing = [m.name for m, d in zip(members, disp, strict=True) if d is None]
        if missing:
            raise LineupInputError(
                f"displacement colours need a source mesh for every member; missing: {missing}",
                code="missing-source",
            )
        # robust to a few outliers; falls back to the maximum when fewer than 1 % of
        # the vertices moved at all (the 99th percentile is 0 then)
        scale = max(float(np.percentile(d, 99)) for d in disp if d is not None)
        if scale <= 0.0:
            scale = max(float(d.max()) for d in disp if d is not None)
    axis, T = row_layout([m.mesh for m in members], spacing)

    b = _GlbBuilder()
    # one shared material: white base (multiplied by COLOR_0) or the body colour
    mat = b.material(
        "displacement" if displacement_colors else "body",
        BODY_COLOR,
        vertex_colors=displacement_colors,
    )
    for k, (m, d) in enumerate(zip(members, disp, strict=True)):
        meta: dict[str, Any] = dict(m.extras)
        meta.update(
            index=k,
            n_vertices=m.mesh.n_vertices,
            topology_id=m.mesh.topology_id,
            geometry_hash=m.mesh.geometry_hash,
        )
        if m.source_mesh is not None and d is not None:
            meta.setdefault(
                "source", {"name": m.source_mesh.name, "geometry_hash": m.source_mesh.geometry_hash}
            )
            meta["max_displacement"] = float(d.max())
        lin = None
        if displacement_colors and d is not None:
            lin = srgb_to_linear(colormap_colors(d, scale))
        mi = b.add_mesh(m.mesh, name=m.name, material=mat, colors_linear=lin, extras=meta)
        b.add_node(m.name, mi, T[k], meta)
    scene_extras: dict[str, Any] = dict(extras or {})
    scene_extras.update(
        members=names, row_axis="xyz"[axis], spacing=spacing, up_axis="y"
    )
    if displacement_colors:
        scene_extras.update(displacement_scale=scale, colormap="viridis")
    return b.pack("lineup", scene_extras)


def read_glb_json(data: bytes) -> dict[str, Any]:
    """The JSON chunk of a GLB (for tests and for clients that inspect extras)."""
    if len(data) < 20 or data[:4] != b"glTF":
        raise LineupInputError("not a GLB file", code="unparseable-mesh")
    length, ctype = struct.unpack_from("<II", data, 12)
    if ctype != _CHUNK_JSON:
        raise LineupInputError("GLB has no JSON chunk first", code="unparseable-mesh")
    return json.loads(data[20 : 20 + length].decode("utf-8"))
