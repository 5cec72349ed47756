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

import io
import json
import math
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any, BinaryIO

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

    t = (
        np.clip(np.asarray(values, dtype=np.float64) / scale, 0.0, 1.0)
        if scale > 0
        else (np.zeros(len(values)))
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


#: Bytes of one piece written by the GLB writer (a block of rows cast to float32 /
#: uint32): the whole member is never converted at once.
WRITE_BLOCK_BYTES = 4 << 20


@dataclass
class _Piece:
    """One buffer view of the binary chunk, produced only when it is written."""

    offset: int
    nbytes: int
    dtype: str
    #: the source array (cast in blocks while writing), or a function that makes it
    #: (vertex normals, colours: computed per member at write time, then dropped)
    source: np.ndarray | Callable[[], np.ndarray]


class _GlbBuilder:
    """Plans buffer views / accessors / meshes / nodes, then writes the GLB in pieces.

    Nothing of the binary chunk exists until :meth:`write`: each view records its
    offset, size and where its data comes from; the JSON needs only sizes and the
    positions' ``min``/``max``, which are taken from the float64 positions and rounded
    (rounding to nearest is monotone, so ``min(f32(x)) == f32(min(x))`` exactly).
    :meth:`write` then streams the header, the JSON and each view, cast block by block
    (``WRITE_BLOCK_BYTES``), to a file object; :meth:`pack` writes into one presized
    buffer and returns it without a copy. Peak memory: one member's normals and a
    block, instead of every member's float32 / uint32 arrays plus a joined copy.
    """

    def __init__(self) -> None:
        self.pieces: list[_Piece] = []
        self.bin_size = 0
        self.buffer_views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []
        self.meshes: list[dict[str, Any]] = []
        self.nodes: list[dict[str, Any]] = []
        self.materials: list[dict[str, Any]] = []
        self._doc: bytes | None = None

    def _view(
        self, source: np.ndarray | Callable[[], np.ndarray], nbytes: int, dtype: str, target: int
    ) -> int:
        # every view starts on a 4-byte boundary (glTF requires accessor alignment)
        self.bin_size += -self.bin_size % 4
        self.buffer_views.append(
            {"buffer": 0, "byteOffset": self.bin_size, "byteLength": nbytes, "target": target}
        )
        self.pieces.append(_Piece(self.bin_size, nbytes, dtype, source))
        self.bin_size += nbytes
        return len(self.buffer_views) - 1

    def _indices(self, faces: np.ndarray) -> int:
        count = int(faces.size)
        view = self._view(faces.reshape(-1), 4 * count, "<u4", _ELEMENT_ARRAY_BUFFER)
        acc = {"bufferView": view, "componentType": _UNSIGNED_INT, "count": count, "type": "SCALAR"}
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def _vec3(
        self,
        source: np.ndarray | Callable[[], np.ndarray],
        count: int,
        *,
        min_max_of: np.ndarray | None = None,
    ) -> int:
        view = self._view(source, 12 * count, "<f4", _ARRAY_BUFFER)
        acc: dict[str, Any] = {
            "bufferView": view,
            "componentType": _FLOAT,
            "count": count,
            "type": "VEC3",
        }
        if min_max_of is not None and count:
            # of the *stored* float32 values, else the validator flags a mismatch
            acc["min"] = [v.item() for v in np.min(min_max_of, axis=0).astype(np.float32)]
            acc["max"] = [v.item() for v in np.max(min_max_of, axis=0).astype(np.float32)]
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
        colors_linear: np.ndarray | Callable[[], np.ndarray] | None,
        extras: dict[str, Any] | None,
    ) -> int:
        n = mesh.n_vertices
        V, F = mesh.vertices, mesh.faces
        pos = self._vec3(V, n, min_max_of=V)
        nrm = self._vec3(lambda: vertex_normals(V, F), n)
        attributes = {"POSITION": pos, "NORMAL": nrm}
        if colors_linear is not None:
            attributes["COLOR_0"] = self._vec3(colors_linear, n)
        idx = self._indices(F)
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

    def finish(self, scene_name: str, scene_extras: dict[str, Any] | None) -> None:
        """Fix the JSON chunk (after the last mesh)."""
        self.bin_size += -self.bin_size % 4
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
        self._doc = js + b" " * (-len(js) % 4)  # JSON chunk padded with spaces (spec)

    @property
    def total(self) -> int:
        assert self._doc is not None, "finish() first"
        return 12 + 8 + len(self._doc) + 8 + self.bin_size

    def write(self, fh: BinaryIO) -> int:
        """Stream the GLB to ``fh``: header, JSON chunk, BIN chunk view by view."""
        assert self._doc is not None, "finish() first"
        fh.write(struct.pack("<III", _GLB_MAGIC, 2, self.total))
        fh.write(struct.pack("<II", len(self._doc), _CHUNK_JSON))
        fh.write(self._doc)
        fh.write(struct.pack("<II", self.bin_size, _CHUNK_BIN))
        at = 0
        for piece in self.pieces:
            if piece.offset > at:
                fh.write(b"\0" * (piece.offset - at))
            src = piece.source() if callable(piece.source) else piece.source
            flat = src.reshape(len(src), -1) if src.ndim > 1 else src.reshape(-1, 1)
            itemsize = np.dtype(piece.dtype).itemsize
            if flat.size * itemsize != piece.nbytes:
                raise ValueError(f"buffer view of {piece.nbytes} bytes got {flat.size} values")
            rows = max(1, WRITE_BLOCK_BYTES // max(1, itemsize * flat.shape[1]))
            for i in range(0, flat.shape[0], rows):
                # a view when dtype and layout already match, else one block's cast
                block = np.ascontiguousarray(flat[i : i + rows], dtype=piece.dtype)
                fh.write(memoryview(block).cast("B"))
            at = piece.offset + piece.nbytes
            del src, flat
        if self.bin_size > at:
            fh.write(b"\0" * (self.bin_size - at))
        return self.total

    def pack(self) -> bytes:
        """The GLB as bytes: written into one buffer of the final size, handed over
        without a copy (``BytesIO.getvalue`` returns its buffer when it fills it)."""
        buf = io.BytesIO()
        total = self.total
        buf.seek(total - 1)
        buf.write(b"\0")  # allocates the whole file once; the writes below fill it
        buf.seek(0)
        self.write(buf)
        assert buf.tell() == total
        return buf.getvalue()


#: Body colour of members without vertex colours (a light grey-blue; linear RGBA).
BODY_COLOR = (0.55, 0.6, 0.68, 1.0)


def _mesh_builder(
    mesh: Mesh, colors: np.ndarray | None, extras: dict[str, Any] | None
) -> _GlbBuilder:
    b = _GlbBuilder()
    lin = _check_colors(colors, mesh.n_vertices)
    mat = b.material(mesh.name, BODY_COLOR, vertex_colors=lin is not None)
    mi = b.add_mesh(mesh, name=mesh.name, material=mat, colors_linear=lin, extras=extras)
    b.add_node(mesh.name, mi, None, extras)
    b.finish(mesh.name, None)
    return b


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
    return _mesh_builder(mesh, colors, extras).pack()


def write_mesh_glb(
    fh: BinaryIO,
    mesh: Mesh,
    *,
    colors: np.ndarray | None = None,
    extras: dict[str, Any] | None = None,
) -> int:
    """:func:`mesh_to_glb` streamed to a binary file object (e.g.
    :meth:`lineup.store.ArtifactStore.open_write`) in pieces; returns the byte count."""
    return _mesh_builder(mesh, colors, extras).write(fh)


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
    return _lineup_builder(members, extras, displacement_colors, spacing).pack()


def write_lineup_glb(
    fh: BinaryIO,
    members: Sequence[LineupMember],
    *,
    extras: dict[str, Any] | None = None,
    displacement_colors: bool = False,
    spacing: float = 0.25,
) -> int:
    """:func:`lineup_to_glb` streamed to a binary file object in pieces (one member's
    normals and one block of float32 / uint32 at a time); returns the byte count."""
    return _lineup_builder(members, extras, displacement_colors, spacing).write(fh)


def _lineup_builder(
    members: Sequence[LineupMember],
    extras: dict[str, Any] | None,
    displacement_colors: bool,
    spacing: float,
) -> _GlbBuilder:
    """The planned GLB of a line-up (see :func:`lineup_to_glb`): JSON fixed, no
    binary data made yet."""
    if not members:
        raise LineupInputError("a line-up needs at least one member", code="empty-lineup")
    names = [m.name for m in members]
    if len(set(names)) != len(names):
        raise LineupInputError(f"member names must be unique, got {names}", code="duplicate-names")
    d_max, scale = displacement_scale(members, displacement_colors)
    axis, T = row_layout([m.mesh for m in members], spacing)

    b = _GlbBuilder()
    # one shared material: white base (multiplied by COLOR_0) or the body colour
    mat = b.material(
        "displacement" if displacement_colors else "body",
        BODY_COLOR,
        vertex_colors=displacement_colors,
    )
    for k, (m, dm) in enumerate(zip(members, d_max, strict=True)):
        meta = _member_extras(k, m, dm)
        lin = None
        if displacement_colors and m.source_mesh is not None:
            # computed when the member is written, then dropped
            lin = partial(_linear_colors, m.mesh, m.source_mesh, scale)
        mi = b.add_mesh(m.mesh, name=m.name, material=mat, colors_linear=lin, extras=meta)
        b.add_node(m.name, mi, T[k], meta)
    scene_extras: dict[str, Any] = dict(extras or {})
    scene_extras.update(members=names, row_axis="xyz"[axis], spacing=spacing, up_axis="y")
    if displacement_colors:
        scene_extras.update(displacement_scale=scale, colormap="viridis")
    b.finish("lineup", scene_extras)
    return b


def displacement_scale(
    members: Sequence[LineupMember], displacement_colors: bool
) -> tuple[list[float | None], float]:
    """Each member's largest displacement from its source (``None``: no source) and the
    colour scale of the line-up (0 without colours).

    The scale is the largest of the members' 99th percentiles (robust to a few
    outliers), or the largest displacement when fewer than 1 % of the vertices moved
    at all (every 99th percentile is 0 then). Only these numbers are kept per member:
    the displacement arrays are recomputed for the colours when each member is
    written (n floats per member held for the whole line-up would grow the writer's
    peak with the member count).

    Raises
    ------
    LineupInputError
        ``missing-source``: colours asked for and a member has no source mesh.
    """
    d_max: list[float | None] = []
    d_p99: list[float] = []
    for m in members:
        if m.source_mesh is None:
            d_max.append(None)
            continue
        d = displacement_magnitude(m.mesh, m.source_mesh)
        d_max.append(float(d.max()) if d.size else 0.0)
        if displacement_colors:
            d_p99.append(float(np.percentile(d, 99)) if d.size else 0.0)
        del d
    if not displacement_colors:
        return d_max, 0.0
    missing = [m.name for m, dm in zip(members, d_max, strict=True) if dm is None]
    if missing:
        raise LineupInputError(
            f"displacement colours need a source mesh for every member; missing: {missing}",
            code="missing-source",
        )
    scale = max(d_p99)
    if scale <= 0.0:
        scale = max(dm for dm in d_max if dm is not None)
    return d_max, scale


def _member_extras(k: int, m: LineupMember, d_max: float | None) -> dict[str, Any]:
    """The extras of member ``k``'s node: its own, its index, size, ids and source."""
    meta: dict[str, Any] = dict(m.extras)
    meta.update(
        index=k,
        n_vertices=m.mesh.n_vertices,
        topology_id=m.mesh.topology_id,
        geometry_hash=m.mesh.geometry_hash,
    )
    if m.source_mesh is not None and d_max is not None:
        meta.setdefault(
            "source", {"name": m.source_mesh.name, "geometry_hash": m.source_mesh.geometry_hash}
        )
        meta["max_displacement"] = d_max
    return meta


def _linear_colors(mesh: Mesh, source: Mesh, scale: float) -> np.ndarray:
    return srgb_to_linear(colormap_colors(displacement_magnitude(mesh, source), scale))


def read_glb_json(data: bytes) -> dict[str, Any]:
    """The JSON chunk of a GLB (for tests and for clients that inspect extras)."""
    if len(data) < 20 or data[:4] != b"glTF":
        raise LineupInputError("not a GLB file", code="unparseable-mesh")
    length, ctype = struct.unpack_from("<II", data, 12)
    if ctype != _CHUNK_JSON:
        raise LineupInputError("GLB has no JSON chunk first", code="unparseable-mesh")
    return json.loads(data[20 : 20 + length].decode("utf-8"))
