"""Reading meshes: the file type, the caps, the parse (here or in a child), validation.

The order is the same for every file: the type (from ``file_type`` or the name), CAD
by content whatever the name, the format's sniff and header counts against the caps
(:func:`~lineup.meshio.parse.preflight`), then the parse -- in a memory-capped child
above ``MeshLimits.isolate_above_bytes`` of file or ``isolate_estimate_above_bytes``
of estimated parse memory -- and :func:`~lineup.meshio.validate` on what was built
(in that child too, when it parsed).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from ..cad import DEFAULT_CAD, CadParams
from ..errors import MeshError
from ..mesh import Mesh
from ..surface import Material, Surface
from .formats.common import load_with_trimesh
from .formats.gltf.document import split_document
from .formats.gltf.normalize import normalize_tagged
from .formats.gltf.surface import wears_something
from .formats.obj_surface import read_obj_surface
from .isolation import Finished, parse_isolated
from .limits import DEFAULT_LIMITS, MeshLimits, needs_isolation
from .parse import (
    flatten,
    fold_geometries,
    preflight,
    read_checked,
    read_with_bodies,
    tessellate_cad,
)
from .sniff import file_type as resolve_file_type
from .sniff import is_cad
from .validation import validate


def parse_mesh_bytes(
    data: bytes, file_type: str, limits: MeshLimits | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Parse ``data`` into raw ``(vertices, faces)`` without validating geometry.

    Vertices and faces are counted from the file's headers (glTF: through node
    instancing and accessors) and compared with ``limits`` *before* anything is built;
    with ``limits.isolate_above_bytes`` set, a larger file is parsed in a child process
    whose address space is capped (:func:`lineup.meshio.isolation.parse_isolated`).
    """
    v, f, _ = parse_any_bytes(data, file_type, limits)
    return v, f


def parse_any_bytes(
    data: bytes, file_type: str, limits: MeshLimits | None = None,
    cad: CadParams = DEFAULT_CAD,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any] | None]:
    """:func:`parse_mesh_bytes` that also reads STEP / IGES (:func:`lineup.cad.tessellate`)
    and returns its report; for mesh formats ``{"bodies": ...}`` where the file holds
    several meshes (:func:`lineup.meshio.parse.read_with_bodies`), else None.

    A file whose content is STEP or IGES is read as CAD whatever its name says. CAD is
    *always* tessellated in the isolated child when ``limits.isolate_above_bytes`` is
    set, or ``limits.isolate_cad``: a small file can describe a surface that meshes
    into millions of triangles. A mesh file goes to the child when it is large or
    when its announced counts estimate a large parse
    (:func:`~lineup.meshio.limits.needs_isolation`: a small GLB can instance one mesh
    hundreds of times).
    """
    parsed = _parse(data, file_type, limits or DEFAULT_LIMITS, cad, validated=False)
    assert not isinstance(parsed, Finished)  # no finish: the arrays
    return parsed[0], parsed[1], parsed[2]


_Parsed = tuple[np.ndarray, np.ndarray, dict[str, Any] | None, bool]


def _parse(data: bytes, file_type: str, limits: MeshLimits, cad: CadParams, *,
           validated: bool, finish: Callable[..., Any] | None = None) -> _Parsed | Finished:
    """The parse of :func:`parse_any_bytes`; with ``validated`` an isolated parse also
    validates in the child (this process then never pays validation's copies), and the
    last element says whether it did. ``finish``: an isolated parse also runs it in the
    child and returns only its value (:class:`Finished`)."""
    ft = resolve_file_type(None, file_type)
    isolated: tuple[np.ndarray, np.ndarray, dict[str, Any] | None] | Finished
    if is_cad(data, ft):
        if not (limits.isolate_above_bytes is not None or limits.isolate_cad):
            return (*tessellate_cad(data, ft, limits, cad), False)
        isolated = parse_isolated(data, ft, limits, cad, validated=validated, finish=finish)
    else:
        # here, before a child is started or anything allocated
        counts = preflight(data, ft, limits)
        if not needs_isolation(data, counts, limits):
            return (*read_with_bodies(data, ft, limits), False)
        isolated = parse_isolated(data, ft, limits, None, validated=validated, finish=finish)
    return isolated if isinstance(isolated, Finished) else (*isolated, validated)


def _read_source(source: str | Path | bytes, file_type: str | None
                 ) -> tuple[bytes, str, str | None]:
    """``(data, file type, stem)`` of a path or raw bytes (the stem None for bytes)."""
    if isinstance(source, bytes | bytearray | memoryview):
        return bytes(source), resolve_file_type(None, file_type), None
    path = Path(source)
    ft = resolve_file_type(path, file_type)
    if not path.is_file():
        raise MeshError(f"no such file: {path}", code="not-found")
    return path.read_bytes(), ft, path.stem


def load_mesh(
    source: str | Path | bytes,
    file_type: str | None = None,
    *,
    name: str | None = None,
    limits: MeshLimits = DEFAULT_LIMITS,
    cad: CadParams = DEFAULT_CAD,
    surface: bool = True,
) -> Mesh:
    """Read and validate a mesh, keeping vertex order.

    Parameters
    ----------
    source
        A path, or the raw bytes of a file (then ``file_type`` is required).
    file_type
        ``obj``, ``ply``, ``stl``, ``off``, ``glb``, ``gltf``, or the CAD formats
        ``step`` / ``stp`` / ``iges`` / ``igs``; inferred from a path.
    name
        Label of the mesh; defaults to the file stem.
    limits
        Caps and tolerances, see :class:`~lineup.meshio.MeshLimits`.
    cad
        Tessellation tolerances for STEP / IGES (:class:`lineup.cad.CadParams`); the
        tessellation's report is ``mesh.metadata["cad"]``.
    surface
        Also read what the mesh wears (:mod:`lineup.surface`: per-corner UVs,
        materials with textures, part names) into ``mesh.metadata["surface"]`` --
        OBJ (+ its MTL beside a file on disk) and glTF; see :func:`read_surface`.

    Raises
    ------
    MeshError
        With a ``code`` naming the problem (see :mod:`lineup.meshio.validation`).
    """
    data, ft, stem = _read_source(source, file_type)
    parsed = _parse(data, ft, limits, cad, validated=True)
    assert not isinstance(parsed, Finished)  # no finish: the arrays
    label = name or (stem if stem is not None else "mesh")
    return _mesh_of(parsed, data, ft, source, label, limits, surface=surface)


def _mesh_of(parsed: _Parsed, data: bytes, ft: str, source: str | Path | bytes, label: str,
             limits: MeshLimits, *, surface: bool) -> Mesh:
    """The validated :class:`Mesh` of what :func:`_parse` returned (with what it wears)."""
    vertices, faces, cad_report, isolated = parsed
    if not isolated:
        validate(vertices, faces, limits)
    meta = report_metadata(cad_report)
    # a file the capped child parsed (large, or a large estimated parse: a small GLB
    # instancing one mesh hundreds of times) keeps its geometry only: no second,
    # in-process parse for what it wears
    if surface and "cad" not in meta and not isolated:
        path = None if isinstance(source, bytes | bytearray | memoryview) else Path(source)
        worn = read_surface(data, ft, np.asarray(faces, np.int64), path, limits)
        if worn is not None:
            meta["surface"] = worn
    return Mesh(vertices, faces, label, meta)


T = TypeVar("T")


def ingest_mesh(
    source: str | Path | bytes,
    file_type: str | None = None,
    *,
    finish: Callable[[Mesh], T],
    name: str | None = None,
    limits: MeshLimits = DEFAULT_LIMITS,
    cad: CadParams = DEFAULT_CAD,
    surface: bool = True,
    finish_in_child: bool = True,
    child_finish: Callable[[Mesh], T] | None = None,
) -> T:
    """:func:`load_mesh`, handing the mesh to ``finish``: ``finish(mesh)``'s value.

    Where the file is parsed in the memory-capped child (large, a large estimated
    parse, CAD), ``finish`` runs *in that child* too (``finish_in_child``, the default)
    and only its value comes back: a server that keeps only what is derived from a
    mesh (its hashes, reports, the blob it stores) never holds the arrays. ``finish``
    must then pickle (a module-level function, or a :func:`functools.partial` of one
    with picklable arguments), and so must its value; what it raises comes back as
    :func:`lineup.meshio.isolation.parse_isolated` says (a :class:`MeshError` as
    itself, MemoryError as ``mesh-too-complex``, anything else as
    :class:`~lineup.meshio.isolation.IsolatedFinishError`). Elsewhere (a small file,
    or ``finish_in_child=False``) it runs here on the mesh :func:`load_mesh` returns.
    The mesh is the same either way, but a child-parsed one wears nothing (as with
    :func:`load_mesh`). ``child_finish``: what the child runs instead of ``finish``
    (the same work within the child's own allowances: it has a memory cap of its own,
    this process has its caller's bound). Parameters and errors: :func:`load_mesh`.
    """
    data, ft, stem = _read_source(source, file_type)
    label = name or (stem if stem is not None else "mesh")
    in_child = (partial(_finish_arrays, child_finish or finish, label) if finish_in_child
                else None)
    parsed = _parse(data, ft, limits, cad, validated=True, finish=in_child)
    if isinstance(parsed, Finished):
        return parsed.value  # type: ignore[no-any-return]
    return finish(_mesh_of(parsed, data, ft, source, label, limits, surface=surface))


def _finish_arrays(finish: Callable[[Mesh], T], label: str, vertices: np.ndarray,
                   faces: np.ndarray, report: dict[str, Any] | None) -> T:
    """In the parse child: the mesh of the (validated) arrays, handed to ``finish``."""
    return finish(Mesh(vertices, faces, label, report_metadata(report)))


def report_metadata(report: dict[str, Any] | None) -> dict[str, Any]:
    """The mesh's metadata from :func:`parse_any_bytes`' report: a scene's bodies
    (``{"bodies": ...}``) as they are, a CAD tessellation's report under ``cad`` (and
    its solids' ``bodies`` beside it)."""
    if not report:
        return {}
    if set(report) == {"bodies"}:
        return dict(report)
    return {"cad": report, **({"bodies": report["bodies"]} if report.get("bodies") else {})}


def load_scene_meshes(
    source: str | Path | bytes,
    file_type: str | None = None,
    *,
    limits: MeshLimits = DEFAULT_LIMITS,
) -> dict[str, Mesh]:
    """Every mesh of a file by its name, each in its own coordinates and vertex order.

    For a line-up GLB written by :func:`lineup.gltf.lineup_to_glb` the keys are the
    member names and each mesh is that member exactly as stored (node translations
    of the row layout are *not* applied).
    """
    data, ft, _ = _read_source(source, file_type)
    if is_cad(data, ft):  # one tessellated model
        return {"mesh": load_mesh(data, ft, limits=limits)}
    import trimesh  # lazy: a plain OBJ's load_mesh never imports it

    loaded = read_checked(data, ft, limits)
    geoms = loaded.geometry if isinstance(loaded, trimesh.Scene) else {"mesh": loaded}
    out: dict[str, Mesh] = {}
    names = {id(g): str(k) for k, g in geoms.items()}
    meshes = [g for g in geoms.values() if isinstance(g, trimesh.Trimesh)]
    for g, V, F in fold_geometries(meshes):  # our seam-split members folded back
        validate(V, F, limits)
        out[names[id(g)]] = Mesh(V, F, names[id(g)])
    if not out:
        raise MeshError("the file contains no triangle mesh", code="no-faces")
    return out


def read_surface(data: bytes, ft: str, faces: np.ndarray, path: Path | None,
                 limits: MeshLimits = DEFAULT_LIMITS) -> Surface | None:
    """What a mesh file's faces wear, or None.

    OBJ: ``vt`` per corner, ``usemtl`` materials (from the ``mtllib`` beside ``path``,
    with ``map_Kd`` images; never for bytes), ``o`` / ``g`` parts. glTF: TEXCOORD_0 per
    corner, PBR materials with their embedded base-colour images, node names as parts.
    Read in-process, so not for a file above ``limits.isolate_above_bytes`` nor one
    whose geometry the memory-capped child parsed by its estimate (:func:`load_mesh`
    does not ask): it keeps its geometry only. Used
    only when its faces are the geometry's, face for face; anything unreadable is
    None, never an error (the geometry was read already).
    """
    if limits.isolate_above_bytes is not None and len(data) > limits.isolate_above_bytes:
        return None  # its geometry was parsed in the capped child: no big parse here
    try:
        if ft == "obj":
            return read_obj_surface(data, faces, path)
        if ft in ("glb", "gltf"):
            return _gltf_surface(data, ft, faces, limits)
    except (MeshError, ValueError, KeyError, TypeError, IndexError):
        return None
    return None


def _gltf_surface(data: bytes, ft: str, faces: np.ndarray, limits: MeshLimits
                  ) -> Surface | None:
    doc, _ = split_document(data, ft)
    if not wears_something(doc):
        return None
    glb, materials = normalize_tagged(data, ft, max_vertices=limits.max_vertices,
                                      max_faces=limits.max_faces)
    flat = flatten(load_with_trimesh(glb, "glb"), surface=True)
    if not np.array_equal(flat.faces, faces):
        return None
    assert flat.uv is not None and flat.material is not None and flat.part is not None
    has_uv = ~np.isnan(flat.uv).any(axis=(1, 2))
    uv = np.where(has_uv[:, None, None], flat.uv, 0.0) if has_uv.any() else None
    # materials in order of first use; faces without one get a default
    fm = np.where((flat.material >= 0) & (flat.material < len(materials)), flat.material, -1)
    used, face_material = np.unique(fm, return_inverse=True)
    table = tuple(materials[i] if i >= 0 else Material(name="default", roughness=1.0,
                                                        metallic=1.0, source="gltf:none")
                  for i in used)
    parts = list(dict.fromkeys(flat.part))
    face_part = np.asarray([parts.index(p) for p in flat.part], np.int32) if len(parts) > 1 \
        else None
    s = Surface(len(faces), uv, table if materials else (),
                face_material if materials else None,
                tuple(parts) if len(parts) > 1 else (), face_part)
    return None if s.empty else s
