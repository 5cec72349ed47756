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
from . import gltf_compression as gc
from .errors import LineupInputError
from .mesh import LineupMember, Mesh
from .normals import prime_normals
from .surface import (
    SOURCE_VERTEX,
    Material,
    Surface,
    Texture,
    fold_seams,
    split_seams,
    surface_of,
    with_surface,
)

# glTF enums
_FLOAT = 5126
_UNSIGNED_INT = 5125
_UNSIGNED_SHORT = 5123
_BYTE = 5120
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
    sq = _squared_displacement(mesh, source)
    return np.sqrt(sq, out=sq)


def _squared_displacement(mesh: Mesh, source: Mesh) -> np.ndarray:
    # by columns: the same ((dx^2 + dy^2) + dz^2) that norm(axis=1) sums, bit for bit,
    # without an (n, 3) difference (five members of a 1.56M-vertex line-up: 0.3 s on
    # rows, 0.1 s with the difference array, ~0.05 s like this)
    a = np.asarray(mesh.vertices, dtype=np.float64)
    b = np.asarray(source.vertices, dtype=np.float64)
    sq = np.subtract(a[:, 0], b[:, 0])
    sq *= sq
    for j in (1, 2):
        dj = np.subtract(a[:, j], b[:, j])
        dj *= dj
        sq += dj
    return sq


def displacement_max(mesh: Mesh, source: Mesh) -> float:
    """``max_i |v_i - v_i^source|`` (0 for no vertices): the square root of the largest
    square, which is the largest root bit for bit (the root is monotone and correctly
    rounded), without the roots of every vertex."""
    if source.n_vertices != mesh.n_vertices:
        return float(displacement_magnitude(mesh, source).max())  # raises the mismatch
    sq = _squared_displacement(mesh, source)
    return float(np.sqrt(sq.max())) if sq.size else 0.0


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
    #: what the bytes are, the same in every builder that writes them (e.g.
    #: ``("POSITION", *_Geometry.ident)``): a member GLB's views are found by it in the
    #: line-up GLB that holds the same bytes (:mod:`lineup.glb_parts`); None: not shared
    key: tuple[Any, ...] | None = None


@dataclass
class _Geometry:
    """What one glTF mesh stores: the mesh's vertices, or with a surface the seam-split
    ones (``source``: the mesh vertex of each file vertex, None when nothing split)."""

    vertices: np.ndarray
    faces: np.ndarray
    normals: Callable[[], np.ndarray]
    colors: np.ndarray | Callable[[], np.ndarray] | None
    uv: np.ndarray | None
    source: np.ndarray | None
    surface: Surface | None
    runs: list[tuple[int, int, int | None]]
    #: the mesh's vertex, face and surface objects: equal idents, equal file arrays
    #: (a renamed mesh shares them; see _Piece.key)
    ident: tuple[int, int, int]
    #: ``(2, 3)`` lowest / highest position: the mesh's own (:attr:`Mesh.bounds`); the
    #: seam-split vertices are the mesh's (``source[:n]`` is ``0 .. n - 1``) and copies
    #: of them, so their extremes are the same
    bounds: np.ndarray

    @classmethod
    def of(cls, mesh: Mesh, colors: np.ndarray | Callable[[], np.ndarray] | None
           ) -> _Geometry:
        V, F = mesh.vertices, mesh.faces
        surf = surface_of(mesh)
        runs = surf.material_runs() if surf is not None else [(0, len(F), None)]
        ident = (id(V), id(F), id(surf))
        # the normals are computed once per mesh and kept (Mesh.normals): a line-up's GLB
        # and the member's own GLB read the same array
        if surf is None or surf.uv is None:
            return cls(V, F, lambda: mesh.normals, colors, None, None, surf, runs, ident,
                       mesh.bounds)
        split = split_seams(len(V), F, surf.uv)
        if not split.copies:
            return cls(V, F, lambda: mesh.normals, colors, split.uv, None, surf, runs, ident,
                       mesh.bounds)
        src = split.source

        def normals() -> np.ndarray:  # one normal per mesh vertex: no shading seam
            return mesh.normals[src]

        def split_colors() -> np.ndarray:
            return np.asarray(colors() if callable(colors) else colors)[src]

        return cls(V[src], split.faces, normals, None if colors is None else split_colors,
                   split.uv, src.astype(np.float32), surf, runs, ident, mesh.bounds)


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

    def __init__(self, compression: str = "none") -> None:
        self.compression = gc.check_compression(compression)
        if self.compression != "none":
            gc.require(self.compression)  # a clear error before any work
        self.pieces: list[_Piece] = []
        self.bin_size = 0
        #: EXT_meshopt_compression: size of the fallback buffer (no data) the views use
        self.fallback_size = 0
        self.extensions: set[str] = set()
        self.roots: list[int] = []
        self.buffer_views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []
        self.meshes: list[dict[str, Any]] = []
        self.nodes: list[dict[str, Any]] = []
        self.materials: list[dict[str, Any]] = []
        self.images: list[dict[str, Any]] = []
        self.textures: list[dict[str, Any]] = []
        self.samplers: list[dict[str, Any]] = []
        self._material_keys: dict[Any, int] = {}
        self._textures: dict[str, int] = {}
        #: (faces, accessor) of every indices accessor written (see _indices)
        self._index_accessors: list[tuple[np.ndarray, int]] = []
        #: the piece of every keyed view (_Piece.key), aliases of shared indices included
        self.piece_of_key: dict[tuple[Any, ...], int] = {}
        self._index_pieces: dict[int, int] = {}  # plain indices accessor -> its piece
        self._doc: bytes | None = None

    def _view(
        self, source: np.ndarray | Callable[[], np.ndarray], nbytes: int, dtype: str, target: int,
        key: tuple[Any, ...] | None = None,
    ) -> int:
        # every view starts on a 4-byte boundary (glTF requires accessor alignment)
        self.bin_size += -self.bin_size % 4
        self.buffer_views.append(
            {"buffer": 0, "byteOffset": self.bin_size, "byteLength": nbytes, "target": target}
        )
        self.pieces.append(_Piece(self.bin_size, nbytes, dtype, source, key))
        if key is not None:
            self.piece_of_key[key] = len(self.pieces) - 1
        self.bin_size += nbytes
        return len(self.buffer_views) - 1

    def _bytes_view(self, data: bytes, target: int | None, key: tuple[Any, ...] | None = None
                    ) -> int:
        """A view of already encoded bytes (compressed data, Draco primitives)."""
        v = self._view(np.frombuffer(data, np.uint8), len(data), "u1", target or 0, key)
        if target is None:
            self.buffer_views[v].pop("target")
        return v

    def _meshopt_view(self, rows: np.ndarray, mode: str, target: int, filt: str = "NONE"
                      ) -> int:
        """``rows`` compressed by meshopt's codec into the binary chunk; the view itself
        spans the same bytes of the fallback buffer (buffer 1, no data), as
        EXT_meshopt_compression lays it out."""
        rows = np.ascontiguousarray(rows)
        count = len(rows)
        stride = rows.nbytes // max(count, 1) if rows.ndim > 1 else rows.dtype.itemsize
        data = (gc.meshopt_attributes(rows) if mode == "ATTRIBUTES"
                else gc.meshopt_indices(rows.reshape(-1)))
        v = self._bytes_view(data, None)
        packed = self.buffer_views[v]
        self.fallback_size += -self.fallback_size % 4
        ext: dict[str, Any] = {
            "buffer": 0, "byteOffset": packed["byteOffset"], "byteLength": len(data),
            "byteStride": stride, "count": count, "mode": mode,
        }
        if filt != "NONE":
            ext["filter"] = filt
        view: dict[str, Any] = {
            "buffer": 1, "byteOffset": self.fallback_size, "byteLength": rows.nbytes,
            "target": target, "extensions": {gc.EXT_MESHOPT: ext},
        }
        if mode == "ATTRIBUTES":
            view["byteStride"] = stride
        self.buffer_views[v] = view
        self.fallback_size += rows.nbytes
        self.extensions.add(gc.EXT_MESHOPT)
        return v

    def _accessor(self, view: int | None, ctype: int, count: int, atype: str, *,
                  normalized: bool = False, lo: Any = None, hi: Any = None) -> int:
        acc: dict[str, Any] = {"componentType": ctype, "count": count, "type": atype}
        if view is not None:
            acc["bufferView"] = view
        if normalized:
            acc["normalized"] = True
        if lo is not None and count:
            acc["min"] = [v.item() for v in np.asarray(lo)]
            acc["max"] = [v.item() for v in np.asarray(hi)]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def _indices(self, faces: np.ndarray, key: tuple[Any, ...] | None = None) -> int:
        """The indices accessor of ``faces``: one per connectivity in a GLB. A line-up's
        members share their prototypes' faces, so the second member on refers to the
        first one's accessor (glTF lets primitives share accessors) instead of writing
        the same indices again: 4 x 37 MB less to cast and write for five 1.56M-vertex
        members."""
        for known, acc_index in self._index_accessors:
            if known is faces or (known.shape == faces.shape and np.array_equal(known, faces)):
                if key is not None and acc_index in self._index_pieces:
                    # these indices are that view's bytes too
                    self.piece_of_key[key] = self._index_pieces[acc_index]
                return acc_index
        count = int(faces.size)
        view = self._view(faces.reshape(-1), 4 * count, "<u4", _ELEMENT_ARRAY_BUFFER, key)
        acc = {"bufferView": view, "componentType": _UNSIGNED_INT, "count": count, "type": "SCALAR"}
        self.accessors.append(acc)
        self._index_accessors.append((faces, len(self.accessors) - 1))
        self._index_pieces[len(self.accessors) - 1] = len(self.pieces) - 1
        return len(self.accessors) - 1

    def _vec3(
        self,
        source: np.ndarray | Callable[[], np.ndarray],
        count: int,
        *,
        bounds: np.ndarray | None = None,
        key: tuple[Any, ...] | None = None,
    ) -> int:
        view = self._view(source, 12 * count, "<f4", _ARRAY_BUFFER, key)
        acc: dict[str, Any] = {
            "bufferView": view,
            "componentType": _FLOAT,
            "count": count,
            "type": "VEC3",
        }
        if bounds is not None and count:
            # of the *stored* float32 values, else the validator flags a mismatch: the
            # float32 cast is monotonic, so the cast of the float64 extreme is the
            # extreme of the cast values (the mesh's cached bounds: the line-up's layout
            # read them already, and a pass over 5 x 1.56M vertices costs ~0.05 s)
            acc["min"] = [np.float32(v).item() for v in bounds[0]]
            acc["max"] = [np.float32(v).item() for v in bounds[1]]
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

    def surface_material(self, mat: Material) -> int:
        """A user's material (its texture embedded as it came), once per distinct one."""
        key = (mat.name, mat.base_color, mat.metallic, mat.roughness, mat.double_sided,
               mat.texture.digest if mat.texture is not None else None)
        if key in self._material_keys:
            return self._material_keys[key]
        pbr: dict[str, Any] = {
            "baseColorFactor": [float(min(max(c, 0.0), 1.0)) for c in mat.base_color],
            "metallicFactor": float(min(max(mat.metallic, 0.0), 1.0)),
            "roughnessFactor": float(min(max(mat.roughness, 0.0), 1.0)),
        }
        if mat.texture is not None:
            pbr["baseColorTexture"] = {"index": self._texture(mat.texture), "texCoord": 0}
        entry: dict[str, Any] = {"name": mat.name, "pbrMetallicRoughness": pbr,
                                 "doubleSided": bool(mat.double_sided)}
        if mat.source:
            entry["extras"] = {"source": mat.source}
        self.materials.append(entry)
        self._material_keys[key] = len(self.materials) - 1
        return len(self.materials) - 1

    def _texture(self, tex: Texture) -> int:
        if tex.digest not in self._textures:
            view = self._bytes_view(tex.data, None, ("image", tex.digest))
            self.images.append({"bufferView": view, "mimeType": tex.mime, "name": tex.name})
            if not self.samplers:
                # linear filtering, mipmaps, repeat: what a UV-mapped car needs
                self.samplers.append({"magFilter": 9729, "minFilter": 9987,
                                      "wrapS": 10497, "wrapT": 10497})
            self.textures.append({"source": len(self.images) - 1, "sampler": 0})
            self._textures[tex.digest] = len(self.textures) - 1
        return self._textures[tex.digest]

    def add_mesh(
        self,
        mesh: Mesh,
        *,
        name: str,
        material: int | Callable[[], int],
        colors_linear: np.ndarray | Callable[[], np.ndarray] | None,
        extras: dict[str, Any] | None,
    ) -> int:
        """One glTF mesh of ``mesh`` (``material``: the default, or a function that
        makes it when first needed): with a :class:`~lineup.surface.Surface`, split at
        UV seams (vertex ``i < n`` stays vertex ``i``; copies after, named by
        ``_LINEUP_VERTEX``) and one primitive per run of faces with one material, all
        sharing the attributes (face order kept). Displacement colours replace the
        user's materials (the UVs stay)."""
        g = _Geometry.of(mesh, colors_linear)
        runs = g.runs if colors_linear is None else [(0, len(g.faces), None)]
        if self.compression == "meshopt":
            attributes, index = self._meshopt_attributes(g)
        elif self.compression == "draco":
            attributes, index = self._draco_attributes(g)
        else:
            attributes, index = self._plain_attributes(g)
        primitives = []
        for start, stop, m in runs:
            prim = dict(index(g.faces[start:stop], ("indices", *g.ident, start, stop)))
            own = prim.pop("attributes", {})
            if m is None:
                material = material() if callable(material) else material
                mi = material
            else:
                mi = self.surface_material(g.surface.materials[m])  # type: ignore[union-attr]
            prim.update(attributes={**own, **attributes}, mode=_TRIANGLES, material=mi)
            primitives.append(prim)
        entry: dict[str, Any] = {"name": name, "primitives": primitives}
        if extras:
            entry["extras"] = jsonable(extras)
        self.meshes.append(entry)
        return len(self.meshes) - 1

    def _plain_attributes(self, g: _Geometry) -> tuple[dict[str, int], Callable[..., Any]]:
        n = len(g.vertices)
        attributes = {
            "POSITION": self._vec3(g.vertices, n, bounds=g.bounds,
                                   key=("POSITION", *g.ident)),
            "NORMAL": self._vec3(g.normals, n, key=("NORMAL", *g.ident)),
        }
        if g.uv is not None:
            attributes["TEXCOORD_0"] = self._accessor(
                self._view(g.uv, 8 * n, "<f4", _ARRAY_BUFFER, ("TEXCOORD_0", *g.ident)),
                _FLOAT, n, "VEC2")
        if g.source is not None:
            attributes[SOURCE_VERTEX] = self._accessor(
                self._view(g.source, 4 * n, "<f4", _ARRAY_BUFFER, (SOURCE_VERTEX, *g.ident)),
                _FLOAT, n, "SCALAR")
        if g.colors is not None:
            attributes["COLOR_0"] = self._vec3(g.colors, n)  # a line-up's only: no key
        return attributes, lambda F, key=None: {"indices": self._indices(F, key)}

    def _colors(self, colors_linear: Any, n: int, draco: bool) -> int:
        """COLOR_0 as 16-bit unorm RGBA (meshopt-compressed, or plain beside Draco)."""
        c = colors_linear() if callable(colors_linear) else colors_linear
        rows = gc.quantize_colors(c)
        if draco:
            view = self._bytes_view(rows.tobytes(), _ARRAY_BUFFER)
            self.buffer_views[view]["byteStride"] = 8
        else:
            view = self._meshopt_view(rows, "ATTRIBUTES", _ARRAY_BUFFER)
        return self._accessor(view, _UNSIGNED_SHORT, n, "VEC4", normalized=True)

    def _float_rows(self, rows: np.ndarray, atype: str, draco: bool) -> int:
        """float32 rows (UVs, source vertices): meshopt-compressed, or plain beside
        Draco."""
        rows = np.ascontiguousarray(rows, np.float32).reshape(len(rows), -1)
        if draco:
            view = self._bytes_view(rows.tobytes(), _ARRAY_BUFFER)
            if rows.shape[1] > 1:
                self.buffer_views[view]["byteStride"] = 4 * rows.shape[1]
        else:
            view = self._meshopt_view(rows, "ATTRIBUTES", _ARRAY_BUFFER)
        return self._accessor(view, _FLOAT, len(rows), atype)

    def _meshopt_attributes(self, g: _Geometry) -> tuple[dict[str, int], Callable[..., Any]]:
        """POSITION u16 normalized over the bounding cube (the child node undoes it),
        NORMAL int8 octahedral, COLOR_0 u16, TEXCOORD_0 float32, indices u16/u32, all
        meshopt-compressed."""
        V = g.vertices
        n = len(V)
        lo, r = gc.position_quantization(V)
        q = gc.quantize_positions(V, lo, r)
        pos = self._accessor(
            self._meshopt_view(q, "ATTRIBUTES", _ARRAY_BUFFER), _UNSIGNED_SHORT, n, "VEC3",
            normalized=True, lo=q[:, :3].min(axis=0) if n else None,
            hi=q[:, :3].max(axis=0) if n else None,
        )
        del q
        normals = gc.meshopt_normals(g.normals())
        nrm = self._accessor(
            self._meshopt_view(normals, "ATTRIBUTES", _ARRAY_BUFFER, "OCTAHEDRAL"),
            _BYTE, n, "VEC3", normalized=True,
        )
        del normals
        attributes = {"POSITION": pos, "NORMAL": nrm}
        if g.uv is not None:
            attributes["TEXCOORD_0"] = self._float_rows(g.uv, "VEC2", draco=False)
        if g.source is not None:
            attributes[SOURCE_VERTEX] = self._float_rows(g.source, "SCALAR", draco=False)
        if g.colors is not None:
            attributes["COLOR_0"] = self._colors(g.colors, n, draco=False)
        small = n <= 65535
        self.extensions.add(gc.KHR_QUANTIZATION)
        self._dequantize = (lo, r)

        def index(F: np.ndarray, key: object = None) -> dict[str, Any]:
            # one compressed indices accessor per connectivity, as _indices does for the
            # plain writer: members sharing their prototypes' faces refer to the first
            for known, acc_index in self._index_accessors:
                if known is F or (known.shape == F.shape and np.array_equal(known, F)):
                    return {"indices": acc_index}
            rows = np.ascontiguousarray(F.reshape(-1), np.uint16 if small else np.uint32)
            acc_index = self._accessor(
                self._meshopt_view(rows, "INDICES", _ELEMENT_ARRAY_BUFFER),
                _UNSIGNED_SHORT if small else _UNSIGNED_INT, int(F.size), "SCALAR")
            self._index_accessors.append((F, acc_index))
            return {"indices": acc_index}

        return attributes, index

    def _draco_attributes(self, g: _Geometry) -> tuple[dict[str, int], Callable[..., Any]]:
        """KHR_draco_mesh_compression primitives (positions and normals, order kept), one
        per run of materials, each encoding all the mesh's vertices with its own
        triangles; their accessors have no views (the decoder fills them); UVs, source
        vertices and colours plain beside them, shared."""
        V = g.vertices
        n = len(V)
        normals = g.normals()
        attributes: dict[str, int] = {}
        if g.uv is not None:
            attributes["TEXCOORD_0"] = self._float_rows(g.uv, "VEC2", draco=True)
        if g.source is not None:
            attributes[SOURCE_VERTEX] = self._float_rows(g.source, "SCALAR", draco=True)
        if g.colors is not None:
            attributes["COLOR_0"] = self._colors(g.colors, n, draco=True)
        self.extensions.add(gc.KHR_DRACO)

        def index(Fr: np.ndarray, key: object = None) -> dict[str, Any]:
            data, ids, lo, hi = gc.draco_encode(V, Fr, normals)
            view = self._bytes_view(data, None)
            own = {"POSITION": self._accessor(None, _FLOAT, n, "VEC3", lo=lo, hi=hi),
                   "NORMAL": self._accessor(None, _FLOAT, n, "VEC3")}
            return {"attributes": own,
                    "indices": self._accessor(None, _UNSIGNED_INT, int(Fr.size), "SCALAR"),
                    "extensions": {gc.KHR_DRACO: {
                        "bufferView": view,
                        "attributes": {k: ids[k] for k in ("POSITION", "NORMAL") if k in ids}}}}

        return attributes, index

    _dequantize: tuple[np.ndarray, float] | None = None

    def add_node(
        self,
        name: str,
        mesh_index: int,
        translation: Sequence[float] | None,
        extras: dict[str, Any] | None,
    ) -> int:
        """The member's node; with quantized positions (meshopt) the mesh sits on a child
        node whose ``translation``/``scale`` dequantize it (the member node keeps the
        name, the row-layout translation and the extras, exactly as uncompressed)."""
        node: dict[str, Any] = {"name": name}
        if translation is not None and any(t != 0.0 for t in translation):
            node["translation"] = [float(t) for t in translation]
        if extras:
            node["extras"] = jsonable(extras)
        self.nodes.append(node)
        index = len(self.nodes) - 1
        self.roots.append(index)
        deq, self._dequantize = self._dequantize, None
        if deq is None:
            node["mesh"] = mesh_index
        else:
            lo, r = deq
            self.nodes.append({
                "mesh": mesh_index,
                "translation": [float(t) for t in lo],
                "scale": [r, r, r],
            })
            node["children"] = [len(self.nodes) - 1]
        return index

    def finish(self, scene_name: str, scene_extras: dict[str, Any] | None) -> None:
        """Fix the JSON chunk (after the last mesh)."""
        self.bin_size += -self.bin_size % 4
        scene: dict[str, Any] = {"name": scene_name, "nodes": list(self.roots)}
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
        for key in ("images", "textures", "samplers"):
            if getattr(self, key):
                doc[key] = getattr(self, key)
        if gc.EXT_MESHOPT in self.extensions:
            doc["buffers"].append({
                "byteLength": self.fallback_size,
                "extensions": {gc.EXT_MESHOPT: {"fallback": True}},
            })
        if self.extensions:
            # all three are required: quantized attributes, no fallback data, Draco data
            doc["extensionsUsed"] = sorted(self.extensions)
            doc["extensionsRequired"] = sorted(self.extensions)
        js = json.dumps(doc, separators=(",", ":"), allow_nan=False).encode("utf-8")
        self._doc = js + b" " * (-len(js) % 4)  # JSON chunk padded with spaces (spec)

    @property
    def total(self) -> int:
        assert self._doc is not None, "finish() first"
        return 12 + 8 + len(self._doc) + 8 + self.bin_size

    def prefix(self) -> bytes:
        """The file's bytes before the binary data: header, JSON chunk, BIN chunk header
        (a piece at ``offset`` is at ``len(prefix()) + offset`` in the file)."""
        assert self._doc is not None, "finish() first"
        return b"".join((struct.pack("<III", _GLB_MAGIC, 2, self.total),
                         struct.pack("<II", len(self._doc), _CHUNK_JSON), self._doc,
                         struct.pack("<II", self.bin_size, _CHUNK_BIN)))

    def write(self, fh: BinaryIO) -> int:
        """Stream the GLB to ``fh``: header, JSON chunk, BIN chunk view by view."""
        fh.write(self.prefix())
        at = 0
        # one block buffer for every cast: a fresh 4 MiB array per block would ask the
        # kernel for a new huge page each time (numpy madvises arrays from 4 MiB), which
        # in a worker whose memory has been through a line-up costs a compaction per
        # block (measured: the 214 MiB line-up written in 0.28-0.52 s in a worker
        # against 0.05-0.17 s in a fresh process)
        scratch = np.empty(WRITE_BLOCK_BYTES, np.uint8)
        for piece in self.pieces:
            if piece.offset > at:
                fh.write(b"\0" * (piece.offset - at))
            src = piece.source() if callable(piece.source) else piece.source
            flat = src.reshape(len(src), -1) if src.ndim > 1 else src.reshape(-1, 1)
            itemsize = np.dtype(piece.dtype).itemsize
            if flat.size * itemsize != piece.nbytes:
                raise ValueError(f"buffer view of {piece.nbytes} bytes got {flat.size} values")
            rows = max(1, WRITE_BLOCK_BYTES // max(1, itemsize * flat.shape[1]))
            same = flat.dtype == np.dtype(piece.dtype) and flat.flags.c_contiguous
            for i in range(0, flat.shape[0], rows):
                part = flat[i : i + rows]
                if same:  # the array's own bytes
                    fh.write(memoryview(part).cast("B"))
                    continue
                # cast into the block buffer (unsafe: what ascontiguousarray's cast does)
                block = scratch[: part.size * itemsize].view(piece.dtype).reshape(part.shape)
                np.copyto(block, part, casting="unsafe")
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
    mesh: Mesh, colors: np.ndarray | None, extras: dict[str, Any] | None,
    compression: str = "none",
) -> _GlbBuilder:
    b = _GlbBuilder(compression)
    lin = _check_colors(colors, mesh.n_vertices)
    mat = partial(b.material, mesh.name, BODY_COLOR, vertex_colors=lin is not None)
    mi = b.add_mesh(mesh, name=mesh.name, material=mat, colors_linear=lin, extras=extras)
    b.add_node(mesh.name, mi, None, extras)
    b.finish(mesh.name, None)
    return b


def plan_mesh_glb(mesh: Mesh, *, extras: dict[str, Any] | None = None) -> _GlbBuilder:
    """The planned GLB of :func:`write_mesh_glb` (JSON fixed, no binary data made yet:
    ``.write(fh)`` streams it; :mod:`lineup.glb_parts` maps its views to a line-up's)."""
    return _mesh_builder(mesh, None, extras)


def mesh_to_glb(
    mesh: Mesh,
    *,
    colors: np.ndarray | None = None,
    extras: dict[str, Any] | None = None,
    compression: str = "none",
) -> bytes:
    """One mesh as a GLB: a single node and mesh named after ``mesh.name``.

    Args:
        mesh: the geometry; vertices are written in order (no merging).
        colors: optional ``(n, 3|4)`` per-vertex sRGB colours, floats in [0, 1] or
            uint8; written linear as ``COLOR_0``.
        extras: JSON-able metadata on the node and the mesh.
        compression: ``"none"``, ``"meshopt"`` or ``"draco"``
            (:mod:`lineup.gltf_compression`; vertex order kept by all three).

    Returns:
        The GLB bytes.
    """
    return _mesh_builder(mesh, colors, extras, compression).pack()


def write_mesh_glb(
    fh: BinaryIO,
    mesh: Mesh,
    *,
    colors: np.ndarray | None = None,
    extras: dict[str, Any] | None = None,
    compression: str = "none",
) -> int:
    """:func:`mesh_to_glb` streamed to a binary file object (e.g.
    :meth:`lineup.store.ArtifactStore.open_write`) in pieces; returns the byte count."""
    return _mesh_builder(mesh, colors, extras, compression).write(fh)


def row_axis(meshes: Sequence[Mesh]) -> int:
    """The horizontal axis (0 = x or 2 = z) on which the members are narrowest."""
    ext = np.array([m.bounds[1] - m.bounds[0] for m in meshes])
    return 0 if float(np.max(ext[:, 0])) <= float(np.max(ext[:, 2])) else 2


def _median(x: np.ndarray) -> float:
    """``np.median`` of a 1-d float array, bit for bit (the middle one, or the mean of
    the middle two), without the ~25 ms of ``numpy.ma`` that ``np.median`` imports."""
    s = np.sort(np.asarray(x, dtype=np.float64))
    h = len(s) // 2
    return float(s[h]) if len(s) % 2 else float((s[h - 1] + s[h]) / 2.0)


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
    gap = spacing * _median(width)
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
    compression: str = "none",
) -> bytes:
    """A whole line-up as one GLB: one named node + mesh per member, in a row.

    Args:
        members: the cars; names must be unique (they name nodes and meshes).
        extras: line-up level metadata, stored on the scene.
        displacement_colors: colour each member by ``|v - v_source|`` (needs every
            ``source_mesh``); see the module docstring for the scale.
        spacing: gap between neighbours as a fraction of the median member extent
            along the row axis.
        compression: ``"none"``, ``"meshopt"`` (a quarter of the bytes or less) or
            ``"draco"``; see :mod:`lineup.gltf_compression`.

    Returns:
        The GLB bytes. Each node's ``extras`` holds the member's extras plus ``index``,
        ``n_vertices``, ``topology_id``, ``geometry_hash`` and, with a source,
        ``source`` (name + geometry hash) and ``max_displacement``.
    """
    return _lineup_builder(members, extras, displacement_colors, spacing, compression).pack()


def plan_lineup_glb(
    members: Sequence[LineupMember],
    *,
    extras: dict[str, Any] | None = None,
    displacement_colors: bool = False,
    spacing: float = 0.25,
    compression: str = "none",
) -> _GlbBuilder:
    """The planned GLB of :func:`write_lineup_glb`: ``.write(fh)`` streams it, and
    :func:`lineup.glb_parts.member_part` finds a member's own GLB in its bytes."""
    return _lineup_builder(members, extras, displacement_colors, spacing, compression)


def write_lineup_glb(
    fh: BinaryIO,
    members: Sequence[LineupMember],
    *,
    extras: dict[str, Any] | None = None,
    displacement_colors: bool = False,
    spacing: float = 0.25,
    compression: str = "none",
) -> int:
    """:func:`lineup_to_glb` streamed to a binary file object in pieces (one member's
    normals and one block of float32 / uint32 at a time); returns the byte count."""
    return _lineup_builder(members, extras, displacement_colors, spacing, compression).write(fh)


def _lineup_builder(
    members: Sequence[LineupMember],
    extras: dict[str, Any] | None,
    displacement_colors: bool,
    spacing: float,
    compression: str = "none",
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
    # the members share their prototypes' faces: their normals in one pass over them
    prime_normals([m.mesh for m in members])

    b = _GlbBuilder(compression)
    # one shared material: white base (multiplied by COLOR_0) or the body colour (made
    # when a member first needs it: members wearing their own materials do not)
    shared: list[int] = []

    def mat() -> int:
        if not shared:
            shared.append(b.material("displacement" if displacement_colors else "body",
                                     BODY_COLOR, vertex_colors=displacement_colors))
        return shared[0]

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
        if not displacement_colors:  # the largest move only (the node's extras)
            d_max.append(displacement_max(m.mesh, m.source_mesh))
            continue
        d = displacement_magnitude(m.mesh, m.source_mesh)
        d_max.append(float(d.max()) if d.size else 0.0)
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


def _glb_bin(data: bytes) -> bytes:
    length = struct.unpack_from("<I", data, 12)[0]
    pos = 20 + length
    if pos + 8 > len(data):
        return b""
    blen = struct.unpack_from("<I", data, pos)[0]
    return data[pos + 8 : pos + 8 + blen]


def _plain_accessor(doc: dict[str, Any], binary: bytes, i: int) -> np.ndarray:
    """A float32 / uint accessor of an uncompressed GLB of ours, as ``(count, k)``."""
    acc = doc["accessors"][i]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = {_FLOAT: "<f4", _UNSIGNED_INT: "<u4", _UNSIGNED_SHORT: "<u2"}[acc["componentType"]]
    k = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[acc["type"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    return np.frombuffer(binary, dtype, count=acc["count"] * k, offset=start).reshape(-1, k)


def _member_of_glb(doc: dict[str, Any], binary: bytes, mdef: dict[str, Any], name: str,
                   materials: list[Material]) -> tuple[Mesh, np.ndarray | None]:
    """One mesh of an uncompressed GLB of ours (seams folded back, its surface read
    from the primitives) and its linear colours."""
    prims = mdef["primitives"]
    attrs = prims[0]["attributes"]
    V = _plain_accessor(doc, binary, attrs["POSITION"])
    runs = [_plain_accessor(doc, binary, p["indices"]).reshape(-1, 3).astype(np.int64)
            for p in prims]
    F_file = np.concatenate(runs)
    src = (_plain_accessor(doc, binary, attrs[SOURCE_VERTEX]).reshape(-1)
           if SOURCE_VERTEX in attrs else np.arange(len(V)))
    Vm, F, _ = fold_seams(V, F_file, src)
    colors = None
    if "COLOR_0" in attrs:
        colors = _plain_accessor(doc, binary, attrs["COLOR_0"])[: len(Vm), :3]
    uv = (_plain_accessor(doc, binary, attrs["TEXCOORD_0"])[F_file]
          if "TEXCOORD_0" in attrs else None)
    face_material = np.concatenate([np.full(len(r), p.get("material", 0), np.int32)
                                    for r, p in zip(runs, prims, strict=True)])
    surf = Surface(len(F), uv, tuple(materials), face_material)
    return with_surface(Mesh(Vm, F, name), surf), colors


def recompress_glb(data: bytes, compression: str) -> bytes:
    """An uncompressed GLB written by this module, re-encoded with ``compression``.

    Names, extras, materials (textures included), UVs, the row layout and the vertex
    order are kept; normals are recomputed as the writer computes them. ``"none"``
    returns ``data`` unchanged.
    """
    from dataclasses import replace

    from .meshio.formats.gltf.surface import read_materials  # lazy: meshio imports us

    gc.check_compression(compression)
    if compression == "none":
        return data
    doc = read_glb_json(data)
    if doc.get("extensionsUsed"):
        raise LineupInputError(
            "only an uncompressed GLB of Lineup's own can be re-encoded",
            code="unsupported-gltf-feature",
        )
    binary = _glb_bin(data)
    # the provenance our writer recorded (none on our own default materials)
    materials = [replace(m, source=str((d.get("extras") or {}).get("source", "")))
                 for m, d in zip(read_materials(doc, [binary]), doc.get("materials", []),
                                 strict=True)]
    if not materials:
        materials = [Material("body", BODY_COLOR, 0.1, 0.55)]
    b = _GlbBuilder(compression)
    scene = doc["scenes"][doc.get("scene", 0)]
    for ni in scene.get("nodes", []):
        node = doc["nodes"][ni]
        mdef = doc["meshes"][node["mesh"]]
        name = mdef.get("name", node.get("name", "mesh"))
        mesh, colors = _member_of_glb(doc, binary, mdef, name, materials)
        first = materials[min(mdef["primitives"][0].get("material", 0), len(materials) - 1)]
        mi = b.add_mesh(mesh, name=name, material=partial(b.surface_material, first),
                        colors_linear=colors,
                        extras=mdef.get("extras"))
        b.add_node(node.get("name", name), mi, node.get("translation"), node.get("extras"))
    b.finish(scene.get("name", "scene"), scene.get("extras"))
    return b.pack()


def read_lineup_glb(data: bytes) -> tuple[list[LineupMember], np.ndarray]:
    """The members of an uncompressed GLB written by this module (each in its own
    coordinates and vertex order, wearing its UVs and materials) and their node
    translations (the row layout): what the USD and STEP writers take."""
    from .meshio.formats.gltf.surface import read_materials  # lazy: meshio imports us

    doc = read_glb_json(data)
    if doc.get("extensionsUsed"):
        raise LineupInputError("only an uncompressed GLB of Lineup's own can be converted",
                               code="unsupported-gltf-feature")
    binary = _glb_bin(data)
    materials = read_materials(doc, [binary]) or [Material("body", BODY_COLOR, 0.1, 0.55)]
    scene = doc["scenes"][doc.get("scene", 0)]
    members, T = [], []
    for ni in scene.get("nodes", []):
        node = doc["nodes"][ni]
        mdef = doc["meshes"][node["mesh"]]
        name = node.get("name") or mdef.get("name", "mesh")
        mesh, _ = _member_of_glb(doc, binary, mdef, name, materials)
        members.append(LineupMember(name, mesh, extras=dict(node.get("extras") or {})))
        T.append(node.get("translation", [0.0, 0.0, 0.0]))
    return members, np.asarray(T, np.float64).reshape(-1, 3)
