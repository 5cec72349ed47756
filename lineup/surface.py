"""What a mesh wears: per-corner UVs, materials (with textures) and part names.

The math never sees any of this: a :class:`Surface` rides in ``mesh.metadata["surface"]``
(:func:`surface_of`), so :meth:`lineup.mesh.Mesh.with_vertices` -- what stylization,
cubic stylization and every line-up member are made with -- carries the user's UVs and
materials onto the result, vertex order and faces untouched.

UVs are **per corner** (``uv[f, c]`` of corner ``c`` of face ``f``), as OBJ's ``vt`` and
any texture seam need: a vertex on a seam has several UVs. glTF wants one UV per
vertex, so the GLB writer splits at seams (:func:`split_seams`): vertex ``i < n`` of the
file stays vertex ``i`` of the mesh, each extra (vertex, UV) pair is appended after
them, and the ``_LINEUP_VERTEX`` attribute names the mesh vertex of every file vertex,
so the reader folds the copies back (:func:`fold_seams`) and the correspondence
survives a round trip. UV values are stored and written as float32: a round trip is
bit-identical.

Materials are glTF's metallic-roughness model: ``base_color`` (linear RGBA), metallic,
roughness, an optional base-colour texture (the encoded PNG / JPEG bytes, embedded as
they came). OBJ's MTL maps to it as ``Kd`` (+ ``d``) -> base colour, ``map_Kd`` ->
texture, metallic 0, roughness from ``Ns``. ``face_material[f]`` indexes
:attr:`Surface.materials`; ``face_part[f]`` indexes :attr:`Surface.parts` (OBJ ``o`` /
``g``, glTF node names).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from .mesh import LineupMember, Mesh

#: The glTF vertex attribute that names each file vertex's mesh vertex (float32: exact
#: for indices below 2**24).
SOURCE_VERTEX = "_LINEUP_VERTEX"
#: The vertex attributes the reader tags a glTF's primitives with before trimesh reads
#: it (the raw TEXCOORD_0 accessor, and the primitive's material index).
TAG_UV = "_LINEUP_UV"
TAG_MATERIAL = "_LINEUP_MATERIAL"


@dataclass(frozen=True)
class Texture:
    """An encoded image (``image/png`` or ``image/jpeg``), kept byte for byte."""

    data: bytes
    mime: str
    name: str = "texture"

    @property
    def digest(self) -> str:
        return hashlib.sha256(self.data).hexdigest()[:16]


def image_mime(data: bytes) -> str | None:
    """``image/png`` / ``image/jpeg`` from the magic bytes, else None."""
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "image/png"
    if data[:3] == b"\xff\xd8\xff":
        return "image/jpeg"
    return None


@dataclass(frozen=True)
class Material:
    """A metallic-roughness material (glTF's model; MTL is mapped onto it)."""

    name: str = "material"
    base_color: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    metallic: float = 0.0
    roughness: float = 0.5
    texture: Texture | None = None
    double_sided: bool = False
    #: where it came from (``obj:<mtl name>``, ``gltf:<index>``), for reports
    source: str = ""

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "base_color": list(self.base_color),
                               "metallic": self.metallic, "roughness": self.roughness,
                               "source": self.source}
        if self.texture is not None:
            out["texture"] = {"mime": self.texture.mime, "bytes": len(self.texture.data),
                              "sha256_16": self.texture.digest}
        return out


@dataclass(frozen=True, eq=False)
class Surface:
    """Per-face appearance of one mesh (arrays read-only; see the module docstring)."""

    n_faces: int
    uv: np.ndarray | None = None  # (m, 3, 2) float32, per corner
    materials: tuple[Material, ...] = ()
    face_material: np.ndarray | None = None  # (m,) int32 into materials
    parts: tuple[str, ...] = ()
    face_part: np.ndarray | None = None  # (m,) int32 into parts
    extras: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        m = self.n_faces
        if self.uv is not None:
            uv = np.ascontiguousarray(self.uv, dtype=np.float32).reshape(m, 3, 2)
            uv.setflags(write=False)
            object.__setattr__(self, "uv", uv)
        for name, table in (("face_material", self.materials), ("face_part", self.parts)):
            a = getattr(self, name)
            if a is None:
                continue
            a = np.ascontiguousarray(a, dtype=np.int32).reshape(m)
            if len(a) and (a.min() < 0 or a.max() >= len(table)):
                raise ValueError(f"{name} indexes past its {len(table)} entries")
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def empty(self) -> bool:
        return self.uv is None and not self.materials and not self.parts

    def material_runs(self) -> list[tuple[int, int, int | None]]:
        """``(start, stop, material)`` of each run of consecutive faces with one
        material (one run of ``None`` without materials): the primitives of a GLB, in
        face order, so the triangle list -- and the topology id -- is kept."""
        m = self.n_faces
        if self.face_material is None or not self.materials or m == 0:
            return [(0, m, 0 if self.materials else None)]
        fm = self.face_material
        cuts = np.flatnonzero(fm[1:] != fm[:-1]) + 1
        starts = np.concatenate([[0], cuts])
        stops = np.concatenate([cuts, [m]])
        return [(int(a), int(b), int(fm[a])) for a, b in zip(starts, stops, strict=True)]

    def report(self) -> dict[str, Any]:
        """JSON-able summary: counts, materials, which faces each material covers."""
        counts = (np.bincount(self.face_material, minlength=len(self.materials)).tolist()
                  if self.face_material is not None else [self.n_faces] * bool(self.materials))
        return {
            "uv": self.uv is not None,
            "materials": [dict(m.to_json(), faces=int(c))
                          for m, c in zip(self.materials, counts, strict=False)],
            "parts": list(self.parts),
        }


def surface_of(mesh: Mesh) -> Surface | None:
    """The mesh's surface when it has one that fits its faces."""
    s = mesh.metadata.get("surface")
    if isinstance(s, Surface) and s.n_faces == mesh.n_faces and not s.empty:
        return s
    return None


def with_surface(mesh: Mesh, surface: Surface | None) -> Mesh:
    """``mesh`` wearing ``surface`` (same arrays; None removes it)."""
    meta = {k: v for k, v in mesh.metadata.items() if k != "surface"}
    if surface is not None and not surface.empty:
        if surface.n_faces != mesh.n_faces:
            raise ValueError(f"a surface of {surface.n_faces} faces on {mesh.n_faces}")
        meta["surface"] = surface
    out = Mesh(mesh.vertices, mesh.faces, mesh.name, meta)
    if "topology_id" in mesh.__dict__:
        out.__dict__["topology_id"] = mesh.__dict__["topology_id"]
    return out


#: what line-up members wear: their prototype's materials (each member is made from
#: its prototype with ``with_vertices``, so it has them already) or the style car's
MaterialsSource = Literal["prototype", "style"]


def wear_materials(members: list[LineupMember], style: Mesh,
                   materials: MaterialsSource = "prototype") -> list[LineupMember]:
    """The line-up's members in the materials chosen.

    Every member has the style's connectivity (the paper's premise: one vertex order
    for the whole family), so the style's per-corner UVs, materials and parts index the
    member's faces as they are: ``"style"`` puts them on every member (a style without
    any leaves the members plain). ``"prototype"`` returns ``members`` unchanged.
    """
    if materials == "prototype":
        return members
    surface = surface_of(style)
    return [replace(m, mesh=with_surface(m.mesh, surface)) for m in members]


def restyle(surface: Surface, materials: tuple[Material, ...]) -> Surface:
    """``surface`` with its materials replaced (one for all faces when given one)."""
    if len(materials) == 1:
        return replace(surface, materials=materials,
                       face_material=np.zeros(surface.n_faces, np.int32))
    return replace(surface, materials=materials)


# ------------------------------------------------------------------------ glTF seams


@dataclass(frozen=True)
class SeamSplit:
    """The vertices a glTF primitive needs: ``source[j]`` is the mesh vertex of file
    vertex ``j`` (``source[:n] == arange(n)``), ``faces`` index file vertices, ``uv``
    has one row per file vertex (zeros for unreferenced vertices)."""

    source: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None
    n: int

    @property
    def copies(self) -> int:
        """Vertices added at seams."""
        return len(self.source) - self.n


def split_seams(n_vertices: int, faces: np.ndarray, uv: np.ndarray | None) -> SeamSplit:
    """Split the vertices whose corners carry different UVs (see the module docstring).

    A vertex keeps its index with the UV of its first corner (in face order); every
    further distinct UV of it is one appended copy.
    """
    F = np.asarray(faces, dtype=np.int64)
    n = int(n_vertices)
    if uv is None or F.size == 0:
        return SeamSplit(np.arange(n), F, None, n)
    corners = F.reshape(-1)
    uvc = np.ascontiguousarray(uv, dtype=np.float32).reshape(-1, 2)
    bits = uvc.view(np.uint32)  # exact comparison, -0.0 != 0.0 kept apart
    key = np.empty(len(corners), dtype=[("v", "<i8"), ("u", "<u4"), ("w", "<u4")])
    key["v"], key["u"], key["w"] = corners, bits[:, 0], bits[:, 1]
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    k = len(first)
    # the first corner (in face order) of each vertex keeps the vertex's own index
    uniq_vertex = corners[first]
    order = np.lexsort((first, uniq_vertex))
    is_first = np.ones(k, bool)
    is_first[order[1:]] = uniq_vertex[order[1:]] != uniq_vertex[order[:-1]]
    new_index = np.empty(k, np.int64)
    new_index[is_first] = uniq_vertex[is_first]
    extra = np.flatnonzero(~is_first)
    extra = extra[np.argsort(first[extra], kind="stable")]  # copies in face order
    new_index[extra] = n + np.arange(len(extra))
    source = np.concatenate([np.arange(n), uniq_vertex[extra]])
    out_uv = np.zeros((n + len(extra), 2), np.float32)
    out_uv[new_index] = uvc[first]
    return SeamSplit(source, new_index[inverse].reshape(-1, 3), out_uv, n)


def fold_seams(vertices: np.ndarray, faces: np.ndarray, source: np.ndarray,
               uv: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The inverse of :func:`split_seams`: ``(vertices[:n], faces in mesh vertices,
    per-corner UVs)`` with ``n`` the number of leading vertices that are their own
    source; None when ``source`` is not such a map (then nothing is folded)."""
    src = np.rint(np.asarray(source, np.float64).reshape(-1)).astype(np.int64)
    n_file = len(src)
    head = src == np.arange(n_file)
    n = int(np.argmin(head)) if not head.all() else n_file
    if n_file and (src.min() < 0 or src[n:].max(initial=0) >= max(n, 1) or head[n:].any()):
        raise ValueError("not a seam map")
    F = np.asarray(faces, np.int64)
    corners_uv = None if uv is None else np.asarray(uv, np.float32)[F]
    return np.asarray(vertices)[:n], src[F], corners_uv
