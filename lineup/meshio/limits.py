"""Caps on what a mesh file may make us build, checked from its headers first.

Bounded memory: every mesh format's reader in :mod:`lineup.meshio.formats` has a
``header_counts`` that reads the vertex and face counts its file announces (OBJ ``v``
/ ``f`` lines, the OFF counts line, PLY ``element`` lines, STL triangle counts) without
building anything, and :func:`check_header_size` compares them with the caps *before*
the parser allocates. glTF is counted through node instancing by its reader's census
(:mod:`lineup.meshio.formats.gltf.census`: what flattening the scene would build, so
300 nodes instancing one car count 300 cars), STEP / IGES by :mod:`lineup.cad`'s probe.
The counts also decide *where* a file is parsed: above
``MeshLimits.isolate_estimate_above_bytes`` of :func:`estimate_load_bytes` in the
memory-capped child, whatever the file's own size.
The same :func:`check_size` runs again on what was built (:func:`lineup.meshio.validate`).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import MeshTooLargeError
from .formats import READERS


@dataclass(frozen=True)
class MeshLimits:
    """Caps and tolerances applied by :func:`~lineup.meshio.load_mesh`.

    Attributes
    ----------
    max_vertices, max_faces
        Larger meshes raise :class:`~lineup.errors.MeshTooLargeError` (HTTP 413),
        checked from the file's header counts *before* parsing where the format has
        them (OBJ, PLY, OFF, STL) and again after.
    max_memory_bytes
        Largest :func:`estimate_load_bytes` of a mesh; checked before parsing, so a
        file that would not fit is refused instead of exhausting the worker's memory.
    degenerate_tolerance
        Fraction of faces that may be degenerate or duplicated before the mesh is
        rejected (default 0.001, i.e. 0.1 %).
    isolate_above_bytes
        Files larger than this are parsed in a child process with a capped address
        space (``None``: always in this process). The API sets it: a parse can peak at
        many times the file size, which a server must not pay in its own memory.
    isolate_estimate_above_bytes
        Files whose :func:`estimate_load_bytes` (from the header counts, glTF through
        its node instances) passes this are parsed in that child too, however small
        the file: a 313 KB GLB instancing one car 300 times builds 1.8 M vertices.
    parse_memory_bytes
        How much the child's address space may grow while parsing.
    isolate_cad
        Tessellate STEP / IGES in that child even when ``isolate_above_bytes`` is
        ``None`` (the CLI sets it): a 10 kB file can describe a surface that meshes into
        millions of triangles, and OCCT has no memory cap of its own.
    cad_cpu_seconds
        CPU seconds a CAD tessellation's child may use (``RLIMIT_CPU``; past it
        ``mesh-too-complex``).
    cad_concurrency
        CAD tessellations in isolated children at once per process; more wait up to
        30 s for a slot, then ``cad-busy`` (503).
    max_coordinate
        Largest ``|x|``, ``|y|``, ``|z|`` accepted (``coordinates-out-of-range``): 1e6 is
        a thousand kilometres in metres; beyond it squared lengths lose the precision
        the Laplacian needs (and near 1e154 they overflow).
    """

    max_vertices: int = 2_000_000
    max_faces: int = 4_000_000
    max_memory_bytes: int = 4 * 1024**3
    degenerate_tolerance: float = 0.001
    isolate_above_bytes: int | None = None
    isolate_estimate_above_bytes: int | None = None
    parse_memory_bytes: int = 2 * 2**30
    max_coordinate: float = 1e6
    isolate_cad: bool = False
    cad_cpu_seconds: float = 60.0
    cad_concurrency: int = 2


DEFAULT_LIMITS = MeshLimits()


def estimate_load_bytes(n_vertices: int, n_faces: int) -> int:
    """Peak bytes to parse and validate a mesh of this size (an upper estimate).

    float64 vertices (24 B each) and int64 faces (24 B) exist about four times at once
    while trimesh parses and :func:`~lineup.meshio.validate` checks them (the parsed
    arrays, our contiguous copies, per-face areas and normals), and the duplicate-face
    check sorts ``3 m`` edge keys with their argsort (~96 B per face).
    """
    return int(96 * n_vertices + 192 * n_faces)


def check_size(n_vertices: int, n_faces: int, limits: MeshLimits = DEFAULT_LIMITS,
               note: str | None = None) -> None:
    """Raise :class:`MeshTooLargeError` naming the cap (and the memory estimate);
    ``note`` says how the counts were made (glTF: through node instancing)."""
    need = estimate_load_bytes(n_vertices, n_faces)
    gib = need / 1024**3
    how = f" ({note})" if note else ""
    if n_vertices > limits.max_vertices:
        raise MeshTooLargeError(
            f"the mesh has {n_vertices} vertices{how}; the limit is {limits.max_vertices} vertices "
            f"(reading it would need about {gib:.2f} GB)",
            limit=limits.max_vertices, vertices=n_vertices, estimated_bytes=need,
        )
    if n_faces > limits.max_faces:
        raise MeshTooLargeError(
            f"the mesh has {n_faces} faces{how}; the limit is {limits.max_faces} faces "
            f"(reading it would need about {gib:.2f} GB)",
            limit=limits.max_faces, faces=n_faces, estimated_bytes=need,
        )
    if need > limits.max_memory_bytes:
        raise MeshTooLargeError(
            f"reading a mesh of {n_vertices} vertices and {n_faces} faces{how} would need about "
            f"{gib:.2f} GB; the limit is {limits.max_memory_bytes / 1024**3:.2f} GB",
            limit=limits.max_memory_bytes, estimated_bytes=need,
        )


def check_header_size(data: bytes, ft: str, limits: MeshLimits = DEFAULT_LIMITS
                      ) -> tuple[int, int] | None:
    """Refuse a mesh file whose headers announce more than ``limits`` allow; the
    announced ``(vertices, faces)`` (None where the format cannot tell).

    The one place the announced counts are compared with the caps (before parsing, in
    the caller and in the isolated child alike). A polygon line is at least one
    triangle, so an OBJ's face count is a lower bound; STL counts three vertices per
    triangle (``process=False`` keeps every corner).

    Raises
    ------
    MeshTooLargeError
        Through :func:`check_size`.
    MeshError
        ``unparseable-mesh`` when the header itself cannot be read (an OFF file
        without its counts line, a PLY file without ``end_header``).
    """
    counts = READERS[ft].header_counts(data)
    if counts is not None:
        check_size(counts[0], counts[1], limits, getattr(counts, "note", None))
    return counts


def needs_isolation(data: bytes, counts: tuple[int, int] | None, limits: MeshLimits) -> bool:
    """Whether a checked mesh file is parsed in the memory-capped child: larger than
    ``isolate_above_bytes``, or an estimated parse (:func:`estimate_load_bytes` of its
    announced counts) above ``isolate_estimate_above_bytes``."""
    if limits.isolate_above_bytes is not None and len(data) > limits.isolate_above_bytes:
        return True
    cap = limits.isolate_estimate_above_bytes
    return cap is not None and counts is not None and estimate_load_bytes(*counts) > cap
