"""Reading meshes: the file type, the caps, the parse (here or in a child), validation.

The order is the same for every file: the type (from ``file_type`` or the name), CAD
by content whatever the name, the format's sniff and header counts against the caps
(:func:`~lineup.meshio.parse.preflight`), then the parse -- in a memory-capped child
above ``MeshLimits.isolate_above_bytes`` -- and :func:`~lineup.meshio.validate` on
what was built.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from ..cad import DEFAULT_CAD, CadParams
from ..errors import MeshError
from ..mesh import Mesh
from .isolation import parse_isolated
from .limits import DEFAULT_LIMITS, MeshLimits
from .parse import preflight, read_checked, read_with_bodies, tessellate_cad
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
    into millions of triangles.
    """
    limits = limits or DEFAULT_LIMITS
    ft = resolve_file_type(None, file_type)
    if is_cad(data, ft):
        if limits.isolate_above_bytes is not None or limits.isolate_cad:
            return parse_isolated(data, ft, limits, cad)
        return tessellate_cad(data, ft, limits, cad)
    preflight(data, ft, limits)  # here, before a child is started or anything allocated
    if limits.isolate_above_bytes is not None and len(data) > limits.isolate_above_bytes:
        return parse_isolated(data, ft, limits, None)
    return read_with_bodies(data, ft, limits)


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

    Raises
    ------
    MeshError
        With a ``code`` naming the problem (see :mod:`lineup.meshio.validation`).
    """
    data, ft, stem = _read_source(source, file_type)
    vertices, faces, cad_report = parse_any_bytes(data, ft, limits, cad)
    validate(vertices, faces, limits)
    label = name or (stem if stem is not None else "mesh")
    return Mesh(vertices, faces, label, report_metadata(cad_report))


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
    loaded = read_checked(data, ft, limits)
    geoms = loaded.geometry if isinstance(loaded, trimesh.Scene) else {"mesh": loaded}
    out: dict[str, Mesh] = {}
    for name, g in geoms.items():
        if not isinstance(g, trimesh.Trimesh):
            continue
        validate(g.vertices, g.faces, limits)
        out[str(name)] = Mesh(np.asarray(g.vertices), np.asarray(g.faces), str(name))
    if not out:
        raise MeshError("the file contains no triangle mesh", code="no-faces")
    return out
