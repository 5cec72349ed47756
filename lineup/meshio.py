"""Mesh input and output that keeps vertex order.

Vertex order *is* the correspondence between the meshes of a family: the spectral
method mixes vertex ``i`` of one car with vertex ``i`` of another. So every reader
here calls trimesh with ``process=False`` (no merging of duplicate vertices, no
removal of degenerate faces) and ``maintain_order=True`` (OBJ: no re-indexing by
texture/normal tuples), and every writer writes vertices in the order they came.

Quads and larger polygons are fan-triangulated by trimesh deterministically from the
face array alone, so two files with the same ``f`` lines give the same triangle list
and therefore the same :attr:`Mesh.topology_id`.

Validation (:func:`validate`) rejects what would make a Laplacian meaningless, with a
:class:`~lineup.errors.MeshError` whose ``code`` says what is wrong:

``no-faces``            the file has no triangles
``face-index-out-of-range``  a face refers to a vertex that does not exist
``non-finite-vertices`` NaN or inf coordinates
``coordinates-out-of-range``  a coordinate beyond ``MeshLimits.max_coordinate`` (1e6)
``degenerate-faces``    more than ``degenerate_tolerance`` (default 0.1 %) of the faces
                        have zero area (area <= 1e-14 * bbox_diagonal**2, or a
                        repeated vertex index) -- a few are tolerated and handled by
                        clamping in the Laplacian, many mean a broken mesh
``duplicate-faces``     more than ``degenerate_tolerance`` of the faces repeat
                        another face's vertex set
``mesh-too-large``      more vertices/faces than the configured cap (HTTP 413)
``unparseable-mesh``    not a mesh file of that type: random or truncated bytes, a
                        GLB whose header length disagrees with the file, binary data
                        in a text format (any NUL or > 1 % control bytes), an STL
                        whose triangle count does not fit the file
``external-reference``  a glTF names a buffer or image by URI: never resolved against
                        the disk or the network (embed it: .glb or ``data:`` URIs)
``gltf-too-deep``       glTF JSON nested deeper than 64 levels
``unsupported-gltf-feature``  Draco / meshopt compression, quantized positions: named
                        in the message (sparse accessors and accessors without a buffer
                        view are read, see :mod:`lineup.gltf_input`)
``mesh-too-complex``    a parse isolated in a child (``MeshLimits.isolate_above_bytes``)
                        needed more memory or time than allowed
``unsupported-format``  an extension we do not read or write
``cad-*``               STEP / IGES (``.step .stp .iges .igs``, also recognised by
                        content under another name): see :mod:`lineup.cad`
``no-vertices``, ``not-found``  an empty vertex list; a path that does not exist

Bounded memory: sizes are counted from the headers *before* anything is built (OBJ
``v``/``f`` lines, OFF/PLY/STL headers; glTF through node instancing and accessors, see
:mod:`lineup.gltf_input`) and refused against the caps as ``mesh-too-large``; a caller
that sets ``isolate_above_bytes`` has larger files parsed in a child process with a
capped address space. Parse failures are described in the file's terms; trimesh's
exception text is logged, never shown.

Files with several meshes (a line-up GLB, a multi-object OBJ) are concatenated in
trimesh's scene-graph order with node transforms applied, never merged;
:func:`load_scene_meshes` returns them one by one instead. STL stores no shared
vertices (three per triangle), so it cannot carry a family's correspondence.
"""

from __future__ import annotations

import io
import logging
import os
import pickle
import re
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from .cad import (
    CAD_EXTENSIONS,
    DEFAULT_CAD,
    CadParams,
    CadSupportMissingError,
    sniff_cad,
    tessellate,
)
from .errors import MeshError, MeshTooLargeError
from .gltf_input import normalize as normalize_gltf
from .mesh import Mesh, face_areas

_log = logging.getLogger(__name__)

#: File types we read; the key is the lower-case extension without the dot. STEP and
#: IGES are tessellated by :mod:`lineup.cad` (the optional ``cad`` extra).
READ_FORMATS = ("obj", "ply", "stl", "off", "glb", "gltf", "step", "stp", "iges", "igs")
#: File types :func:`export_mesh` writes.
WRITE_FORMATS = ("obj", "ply", "off", "stl", "glb")

#: Relative area (area / bbox_diagonal**2) below which a triangle counts as degenerate.
ZERO_AREA_RELATIVE = 1e-14


@dataclass(frozen=True)
class MeshLimits:
    """Caps and tolerances applied by :func:`load_mesh`.

    Attributes
    ----------
    max_vertices, max_faces
        Larger meshes raise :class:`~lineup.errors.MeshTooLargeError` (HTTP 413),
        checked from the file's header counts *before* parsing where the format has
        them (OBJ, PLY, OFF, binary STL) and again after.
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
    parse_memory_bytes
        How much the child's address space may grow while parsing.
    isolate_cad
        Tessellate STEP / IGES in that child even when ``isolate_above_bytes`` is
        ``None`` (the CLI sets it): a 10 kB file can describe a surface that meshes into
        millions of triangles, and OCCT has no memory cap of its own.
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
    parse_memory_bytes: int = 2 * 2**30
    max_coordinate: float = 1e6
    isolate_cad: bool = False


DEFAULT_LIMITS = MeshLimits()


class _NoResolver(trimesh.resolvers.Resolver):
    """Refuses every external reference.

    A glTF may name buffers and images by URI; resolving them against the server's
    disk or network would be a file-disclosure / SSRF hole, so we never do.
    """

    def __init__(self) -> None:  # noqa: D107 - nothing to set up
        pass

    def get(self, name: str) -> bytes:
        raise MeshError(
            f"external reference {name!r} is not allowed: embed buffers in the file "
            "(use .glb or data: URIs)",
            code="external-reference",
        )

    def write(self, name: str, data: Any) -> None:  # pragma: no cover - never written
        raise MeshError("writing external references is not supported")

    def namespaced(self, namespace: str) -> _NoResolver:  # pragma: no cover
        return self

    def keys(self):  # pragma: no cover
        return iter(())


def _file_type(path: str | Path | None, file_type: str | None) -> str:
    if file_type:
        ft = file_type.lower().lstrip(".")
    elif path is not None:
        ft = Path(path).suffix.lower().lstrip(".")
    else:
        raise MeshError("cannot tell the mesh format: give a file name with an extension")
    if ft not in READ_FORMATS:
        raise MeshError(
            f"unsupported mesh format {ft!r}; supported: {', '.join(READ_FORMATS)}",
            code="unsupported-format",
        )
    return ft


def _sniff(data: bytes, ft: str) -> None:
    """Cheap checks that catch random bytes before trimesh sees them."""
    if not data:
        raise MeshError("the file is empty", code="unparseable-mesh")
    if ft == "glb":
        if len(data) < 20 or data[:4] != b"glTF":
            raise MeshError("not a GLB file: missing 'glTF' magic header", code="unparseable-mesh")
        declared = int.from_bytes(data[8:12], "little")
        if declared != len(data):
            raise MeshError(
                f"truncated or padded GLB: header says {declared} bytes, file has {len(data)}",
                code="unparseable-mesh",
            )
    elif ft in ("obj", "off", "gltf"):
        if _looks_binary(data):
            raise MeshError(
                f"a .{ft} file must be text; this looks like binary data",
                code="unparseable-mesh",
            )
    elif ft == "stl":
        # binary STL: 80-byte header, uint32 count, 50 bytes per triangle; else ASCII
        is_ascii = data[:5].lower() == b"solid" and not _looks_binary(data)
        if not is_ascii:
            if len(data) < 84:
                raise MeshError("not an STL file: too short", code="unparseable-mesh")
            count = int.from_bytes(data[80:84], "little")
            if len(data) < 84 + 50 * count or count == 0:
                raise MeshError(
                    f"not a binary STL file: header announces {count} triangles "
                    f"({84 + 50 * count} bytes) but the file has {len(data)} bytes",
                    code="unparseable-mesh",
                )


#: Control bytes that never occur in a text mesh (tab, LF, VT, FF, CR are allowed).
_BINARY_BYTES = bytes(range(0, 9)) + bytes(range(14, 32)) + b"\x7f"


def _looks_binary(data: bytes) -> bool:
    """Whether ``data`` is binary rather than text.

    Any NUL byte, or more than 1 % control bytes in the first 64 KiB, means binary.
    (Non-UTF-8 text such as Latin-1 comments is still text: no control bytes.)
    """
    if b"\x00" in data:
        return True
    head = data[:65536]
    n_ctrl = len(head) - len(head.translate(None, _BINARY_BYTES))
    return n_ctrl > 0.01 * len(head)


def _to_single_mesh(loaded: Any) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(loaded, trimesh.Scene):
        # Scene graph order with node transforms applied; util.concatenate only offsets
        # indices, it never merges vertices.
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        if not geoms:
            raise MeshError("the file contains no triangle mesh", code="no-faces")
        loaded = geoms[0] if len(geoms) == 1 else trimesh.util.concatenate(geoms)
    if isinstance(loaded, trimesh.PointCloud) or not hasattr(loaded, "faces"):
        raise MeshError("the file contains points but no faces", code="no-faces")
    return np.asarray(loaded.vertices), np.asarray(loaded.faces)


def parse_mesh_bytes(
    data: bytes, file_type: str, limits: MeshLimits | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Parse ``data`` into raw ``(vertices, faces)`` without validating geometry.

    Vertices and faces are counted from the file's headers (glTF: through node
    instancing and accessors) and compared with ``limits`` *before* anything is built;
    with ``limits.isolate_above_bytes`` set, a larger file is parsed in a child process
    whose address space is capped (:func:`_parse_isolated`).
    """
    v, f, _ = parse_any_bytes(data, file_type, limits)
    return v, f


def parse_any_bytes(
    data: bytes, file_type: str, limits: MeshLimits | None = None,
    cad: CadParams = DEFAULT_CAD,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any] | None]:
    """:func:`parse_mesh_bytes` that also reads STEP / IGES (:func:`lineup.cad.tessellate`)
    and returns its report (None for mesh formats).

    A file whose content is STEP or IGES is read as CAD whatever its name says. CAD is
    *always* tessellated in the isolated child when ``limits.isolate_above_bytes`` is
    set, or ``limits.isolate_cad``: a small file can describe a surface that meshes
    into millions of triangles.
    """
    limits = limits or DEFAULT_LIMITS
    ft = _file_type(None, file_type)
    if ft in CAD_EXTENSIONS or sniff_cad(data) is not None:
        if limits.isolate_above_bytes is not None or limits.isolate_cad:
            return _parse_isolated(data, ft, limits, cad)
        return _tessellate(data, ft, limits, cad)
    if limits.isolate_above_bytes is not None and len(data) > limits.isolate_above_bytes:
        return _parse_isolated(data, ft, limits, None)
    return (*_to_single_mesh(_load_checked(data, ft, limits)), None)


def _tessellate(data: bytes, ft: str, limits: MeshLimits, cad: CadParams
                ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    return tessellate(data, ft, cad, max_vertices=limits.max_vertices,
                      max_faces=limits.max_faces)


def _load_checked(data: bytes, ft: str, limits: MeshLimits) -> Any:
    """Sniff, count against the caps, normalise a glTF, then let trimesh build it."""
    _sniff(data, ft)
    if ft in ("glb", "gltf"):
        data, _ = normalize_gltf(
            data, ft, max_vertices=limits.max_vertices, max_faces=limits.max_faces
        )
        ft = "glb"
    else:
        _count_before_parse(data, ft, limits)
    try:
        return trimesh.load(
            io.BytesIO(data),
            file_type=ft,
            process=False,
            maintain_order=True,
            resolver=_NoResolver(),
            skip_materials=True,
        )
    except (MeshError, MemoryError):  # MemoryError: the isolated child's budget
        raise
    except Exception as exc:  # trimesh raises anything from KeyError to struct.error
        raise _parse_error(exc, ft) from exc


def _parse_error(exc: Exception, ft: str) -> MeshError:
    """Classify a trimesh failure in the user's terms (the library's exception text is
    logged, never shown): bad face indices get their own code, the rest is
    ``unparseable-mesh``. (The OBJ and OFF readers index the vertex array while
    parsing, so an out-of-range face fails there rather than in :func:`validate`.)"""
    msg = str(exc)
    _log.info("trimesh could not read a .%s file: %s: %s", ft, type(exc).__name__, msg[:300])
    if isinstance(exc, IndexError) or "face index outside" in msg:
        return MeshError(
            f"a face of the .{ft} file refers to a vertex that does not exist",
            code="face-index-out-of-range",
        )
    if isinstance(exc, RecursionError):
        return MeshError(f"the .{ft} file is nested too deeply to read", code="unparseable-mesh")
    return MeshError(
        f"could not parse the .{ft} file: it is malformed or truncated (check that it "
        f"opens in a viewer and re-export it)",
        code="unparseable-mesh",
    )


# --------------------------------------------------------------------------- counting


def _count_before_parse(data: bytes, ft: str, limits: MeshLimits) -> None:
    """Refuse a text/binary mesh whose headers announce more than the caps.

    OBJ: ``v`` and ``f`` lines (a polygon line is at least one triangle, so the face
    count is a lower bound); OFF: the counts line; PLY: the ``element`` lines of the
    header (also checked against the bytes present for binary PLY); STL: three
    vertices per triangle (binary count, or ``endfacet`` lines).
    """
    n_v, n_f = _announced_counts(data, ft)
    if n_v > limits.max_vertices:
        raise MeshTooLargeError(
            f"the .{ft} file has {n_v} vertices; the limit is {limits.max_vertices}",
            limit=limits.max_vertices,
        )
    if n_f > limits.max_faces:
        raise MeshTooLargeError(
            f"the .{ft} file has {n_f} faces; the limit is {limits.max_faces}",
            limit=limits.max_faces,
        )


def _line_count(data: bytes, prefixes: tuple[bytes, ...]) -> int:
    return sum(data.count(b"\n" + p) + data.startswith(p) for p in prefixes)


def _announced_counts(data: bytes, ft: str) -> tuple[int, int]:
    if ft == "obj":
        return _line_count(data, (b"v ", b"v\t")), _line_count(data, (b"f ", b"f\t"))
    if ft == "stl":
        if data[:5].lower() == b"solid" and not _looks_binary(data):
            n = data.count(b"endfacet")
        else:
            n = int.from_bytes(data[80:84], "little")
        return 3 * n, n
    if ft == "off":
        tokens: list[bytes] = []
        for line in data[:65536].splitlines():
            tokens += line.split(b"#", 1)[0].split()
            if len(tokens) >= 4:
                break
        if tokens and tokens[0].upper().endswith(b"OFF"):  # OFF, COFF, NOFF...
            tokens = tokens[1:]
        try:
            return int(tokens[0]), int(tokens[1])
        except (IndexError, ValueError):
            raise MeshError(
                "not an OFF file: the header must give the vertex and face counts",
                code="unparseable-mesh",
            ) from None
    if ft == "ply":
        end = data.find(b"end_header", 0, 65536)
        if not data.startswith(b"ply") or end < 0:
            raise MeshError(
                "could not parse the .ply file: no 'ply' magic or no 'end_header' in the "
                "first 64 KiB",
                code="unparseable-mesh",
            )
        counts = {}
        for line in data[:end].splitlines():
            parts = line.split()
            if len(parts) == 3 and parts[0] == b"element":
                try:
                    counts[parts[1].decode("ascii", "replace")] = int(parts[2])
                except ValueError:
                    raise MeshError(
                        f"PLY header line {line[:60]!r} has no element count",
                        code="unparseable-mesh",
                    ) from None
        n_v, n_f = counts.get("vertex", 0), counts.get("face", 0)
        if b"binary" in data[:end] and n_v * 12 + n_f * 13 > len(data) - end:
            raise MeshError(
                f"truncated PLY: the header announces {n_v} vertices and {n_f} faces, "
                f"which need more than the {len(data) - end} bytes that follow it",
                code="unparseable-mesh",
            )
        return n_v, n_f
    return 0, 0


# --------------------------------------------------------------------------- isolation

#: Seconds a child may take to parse one file.
ISOLATED_PARSE_TIMEOUT = 120.0


def _parse_isolated(data: bytes, ft: str, limits: MeshLimits, cad: CadParams | None
                    ) -> tuple[np.ndarray, np.ndarray, dict[str, Any] | None]:
    """Parse (or, with ``cad``, tessellate) in a child process whose address space may
    grow by ``limits.parse_memory_bytes``; the caller grows only by the arrays returned.
    OCCT crashing or running away ends the child, never the caller.

    A plain ``python -c`` child rather than multiprocessing: it works from a threaded
    server, from a daemonic pool process, and never re-imports the caller's
    ``__main__``. Its start (~1 s of imports) is paid only by large files (and by
    every CAD file: OCCT adds ~1 s more).
    """
    hint = "use a coarser tolerance" if cad is not None else "simplify or split it"
    inner = replace(limits, isolate_above_bytes=None, isolate_cad=False)
    root = str(Path(__file__).resolve().parent.parent)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]))
    request = pickle.dumps((ft, inner, cad)) + b"\n"
    proc = subprocess.Popen(
        [sys.executable, "-c", "from lineup.meshio import _child_main; _child_main()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
    )
    try:
        # header and file written separately: no concatenated copy of a 50 MB upload
        # (the child reads all of stdin before it writes anything)
        assert proc.stdin is not None
        try:
            proc.stdin.write(len(request).to_bytes(8, "little") + request)
            proc.stdin.write(data)  # communicate() flushes and closes stdin
        except BrokenPipeError:  # the child died early; its exit status says why
            pass
        stdout, stderr = proc.communicate(timeout=ISOLATED_PARSE_TIMEOUT)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise MeshError(
            f"reading this .{ft} file took longer than {ISOLATED_PARSE_TIMEOUT:.0f} s; {hint}",
            code="mesh-too-complex",
        ) from None
    try:
        outcome = pickle.loads(stdout) if proc.returncode == 0 else ("memory",)
    except (pickle.UnpicklingError, EOFError):
        outcome = ("memory",)
    if outcome[0] == "ok":
        return outcome[1], outcome[2], outcome[3]
    if outcome[0] == "memory":
        _log.info("isolated parse ended with rc=%s: %s", proc.returncode, stderr[-500:])
        raise MeshError(
            f"reading this .{ft} file needs more than "
            f"{limits.parse_memory_bytes // 2**20} MiB (or it crashed the reader); {hint}",
            code="mesh-too-complex",
        )
    _, cls, code, detail, extra = outcome
    kinds = {"too-large": MeshTooLargeError, "cad-missing": CadSupportMissingError}
    raise kinds.get(cls, MeshError)(detail, code=code, **extra)


def _child_main() -> None:
    """The child: read ``(ft, limits, cad)`` and the file from stdin, cap the address space,
    parse, write a pickled tuple (exceptions with keyword arguments do not pickle)."""
    import resource

    raw = sys.stdin.buffer.read()
    n = int.from_bytes(raw[:8], "little")
    ft, limits, cad = pickle.loads(raw[8 : 8 + n])
    # the result goes to the original stdout; anything a library prints (OCCT writes to
    # the C++ cout) goes to stderr instead of into the pickle
    sys.stdout.flush()
    result = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    data = raw[8 + n :]
    del raw
    if cad is not None:
        from .cad import preload

        preload()  # the libraries' mapping is the reader's fixed cost, not the file's
    try:
        with open("/proc/self/status") as fh:
            vm = next(int(ln.split()[1]) * 1024 for ln in fh if ln.startswith("VmSize:"))
        cap = vm + limits.parse_memory_bytes
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    except (OSError, StopIteration, ValueError):  # not Linux: parse without the cap
        pass
    try:
        if cad is not None:
            v, f, rep = _tessellate(data, ft, limits, cad)
        else:
            (v, f), rep = _to_single_mesh(_load_checked(data, ft, limits)), None
        outcome: tuple[Any, ...] = ("ok", np.ascontiguousarray(v), np.ascontiguousarray(f),
                                    rep)
    except MemoryError:
        outcome = ("memory",)
    except MeshError as exc:
        cls = "too-large" if isinstance(exc, MeshTooLargeError) else \
            "cad-missing" if exc.code == "cad-support-missing" else "mesh"
        outcome = ("error", cls, exc.code, exc.detail, exc.extra)
    result.write(pickle.dumps(outcome))
    result.flush()


def validate(
    vertices: np.ndarray,
    faces: np.ndarray,
    limits: MeshLimits = DEFAULT_LIMITS,
) -> None:
    """Raise :class:`MeshError` if the mesh cannot be used; see the module docstring."""
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
        raise MeshError("the mesh has no vertices", code="no-vertices")
    if f.size == 0:
        raise MeshError("the mesh has no faces", code="no-faces")
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(f"faces must be triangles, got shape {f.shape}", code="no-faces")
    check_size(int(v.shape[0]), int(f.shape[0]), limits)
    if not np.issubdtype(f.dtype, np.integer):
        raise MeshError("face indices must be integers", code="face-index-out-of-range")
    lo, hi = int(f.min()), int(f.max())
    if lo < 0 or hi >= v.shape[0]:
        raise MeshError(
            f"face indices must be in [0, {v.shape[0] - 1}]; found {lo if lo < 0 else hi}",
            code="face-index-out-of-range",
        )
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise MeshError(
            f"{int(bad.sum())} vertices have NaN or infinite coordinates (first: vertex {first})",
            code="non-finite-vertices",
        )
    big = float(np.abs(v).max())
    if big > limits.max_coordinate:
        raise MeshError(
            f"a vertex coordinate has magnitude {big:.3g}; the limit is "
            f"{limits.max_coordinate:g} (rescale the model, e.g. to metres)",
            code="coordinates-out-of-range", limit=limits.max_coordinate,
        )
    allowed = int(np.floor(limits.degenerate_tolerance * f.shape[0]))
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    if diag == 0.0:
        raise MeshError("all vertices coincide: the mesh has zero extent", code="degenerate-faces")
    areas = face_areas(v, f)
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    degenerate = repeated | (areas <= ZERO_AREA_RELATIVE * diag * diag)
    n_deg = int(degenerate.sum())
    if n_deg > allowed:
        raise MeshError(
            f"{n_deg} of {f.shape[0]} faces are degenerate (zero area or a repeated vertex); "
            f"at most {allowed} ({limits.degenerate_tolerance:.2%}) are tolerated",
            code="degenerate-faces",
            count=n_deg,
        )
    # duplicates = rows equal to their predecessor in lexicographic order (a lexsort of
    # three int columns: ~4x faster than np.unique(axis=0)'s void-row sort)
    sorted_f = np.sort(f, axis=1)
    rows = sorted_f[np.lexsort(sorted_f.T[::-1])]
    n_dup = int(np.all(rows[1:] == rows[:-1], axis=1).sum())
    if n_dup > allowed:
        raise MeshError(
            f"{n_dup} faces duplicate another face; at most {allowed} are tolerated",
            code="duplicate-faces",
            count=n_dup,
        )


def estimate_load_bytes(n_vertices: int, n_faces: int) -> int:
    """Peak bytes to parse and validate a mesh of this size (an upper estimate).

    float64 vertices (24 B each) and int64 faces (24 B) exist about four times at once
    while trimesh parses and :func:`validate` checks them (the parsed arrays, our
    contiguous copies, per-face areas and normals), and the duplicate-face check sorts
    ``3 m`` edge keys with their argsort (~96 B per face).
    """
    return int(96 * n_vertices + 192 * n_faces)


def _header_counts(data: bytes, ft: str) -> tuple[int, int] | None:
    """``(vertices, faces)`` from the file's header or a cheap scan, before parsing."""
    if ft == "obj":
        v = data.count(b"\nv ") + data.startswith(b"v ")
        f = data.count(b"\nf ") + data.startswith(b"f ")
        return v, f
    if ft == "ply":
        end = data.find(b"end_header")
        head = data[: end if end > 0 else 4096].decode("latin-1", "replace")
        mv = re.search(r"element\s+vertex\s+(\d+)", head)
        mf = re.search(r"element\s+face\s+(\d+)", head)
        return (int(mv.group(1)) if mv else 0, int(mf.group(1)) if mf else 0)
    if ft == "off":
        lines = [ln for ln in data[:4096].decode("latin-1", "replace").splitlines()
                 if ln.strip() and not ln.lstrip().startswith("#")]
        if not lines:
            return None
        first = lines[0].split()
        nums = first[1:] if first and first[0].upper().endswith("OFF") else first
        if len(nums) < 2 and len(lines) > 1:
            nums = lines[1].split()
        try:
            return int(nums[0]), int(nums[1])
        except (IndexError, ValueError):
            return None
    if ft == "stl" and len(data) >= 84 and not data[:5].lower().startswith(b"solid"):
        m = int.from_bytes(data[80:84], "little")
        if len(data) != 84 + 50 * m:
            return None  # not a consistent binary STL: the parser says what is wrong
        return 3 * m, m  # process=False keeps three corners per triangle
    return None


def check_size(n_vertices: int, n_faces: int, limits: MeshLimits = DEFAULT_LIMITS) -> None:
    """Raise :class:`MeshTooLargeError` naming the cap (and the memory estimate)."""
    need = estimate_load_bytes(n_vertices, n_faces)
    gib = need / 1024**3
    if n_vertices > limits.max_vertices:
        raise MeshTooLargeError(
            f"the mesh has {n_vertices} vertices; the limit is {limits.max_vertices} vertices "
            f"(reading it would need about {gib:.2f} GB)",
            limit=limits.max_vertices, vertices=n_vertices, estimated_bytes=need,
        )
    if n_faces > limits.max_faces:
        raise MeshTooLargeError(
            f"the mesh has {n_faces} faces; the limit is {limits.max_faces} faces "
            f"(reading it would need about {gib:.2f} GB)",
            limit=limits.max_faces, faces=n_faces, estimated_bytes=need,
        )
    if need > limits.max_memory_bytes:
        raise MeshTooLargeError(
            f"reading a mesh of {n_vertices} vertices and {n_faces} faces would need about "
            f"{gib:.2f} GB; the limit is {limits.max_memory_bytes / 1024**3:.2f} GB",
            limit=limits.max_memory_bytes, estimated_bytes=need,
        )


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
        Caps and tolerances, see :class:`MeshLimits`.
    cad
        Tessellation tolerances for STEP / IGES (:class:`lineup.cad.CadParams`); the
        tessellation's report is ``mesh.metadata["cad"]``.

    Raises
    ------
    MeshError
        With a ``code`` naming the problem (see the module docstring).
    """
    if isinstance(source, bytes | bytearray | memoryview):
        data = bytes(source)
        ft = _file_type(None, file_type)
        label = name or "mesh"
    else:
        path = Path(source)
        ft = _file_type(path, file_type)
        if not path.is_file():
            raise MeshError(f"no such file: {path}", code="not-found")
        data = path.read_bytes()
        label = name or path.stem
    counts = None if ft in CAD_EXTENSIONS else _header_counts(data, ft)
    if counts is not None:
        check_size(*counts, limits)  # before trimesh allocates anything
    vertices, faces, cad_report = parse_any_bytes(data, ft, limits, cad)
    validate(vertices, faces, limits)
    return Mesh(vertices, faces, label, {"cad": cad_report} if cad_report else {})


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
    if isinstance(source, bytes | bytearray | memoryview):
        data, ft = bytes(source), _file_type(None, file_type)
    else:
        path = Path(source)
        ft = _file_type(path, file_type)
        if not path.is_file():
            raise MeshError(f"no such file: {path}", code="not-found")
        data = path.read_bytes()
    if ft in CAD_EXTENSIONS or sniff_cad(data) is not None:  # one tessellated model
        return {"mesh": load_mesh(data, ft, limits=limits)}
    loaded = _load_checked(data, ft, limits)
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


@dataclass(frozen=True)
class MeshReport:
    """Facts about a mesh that users see on upload."""

    n_vertices: int
    n_faces: int
    topology_id: str
    bounds: list[list[float]]
    watertight: bool
    components: int
    boundary_edges: int
    non_manifold_edges: int
    unreferenced_vertices: int


def _edge_counts(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges ``(e, 2)`` (rows sorted, in lexicographic order) and how
    many faces hold each. One int64 key per edge (``lo * n + hi`` < 2^63 for any n
    below 3e9): ``np.unique`` of a 1-D key is ~10x faster than of ``(e, 2)`` rows
    (2.1 s -> 0.2 s for the 2.3M edges of a 389k-vertex upload)."""
    F = np.asarray(faces, dtype=np.int64)
    a, b = F.ravel(), F[:, [1, 2, 0]].ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    base = np.int64(hi.max() + 1 if hi.size else 1)
    keys, counts = np.unique(lo * base + hi, return_counts=True)
    return np.stack([keys // base, keys % base], axis=1), counts


def report(mesh: Mesh) -> MeshReport:
    """Summarise topology: components, boundary / non-manifold edges, watertightness."""
    import scipy.sparse as sp  # lazy: scipy.sparse, only for reports
    from scipy.sparse.csgraph import connected_components  # lazy: scipy.sparse, only for reports

    edges, counts = _edge_counts(mesh.faces)
    used = np.zeros(mesh.n_vertices, dtype=bool)
    used[mesh.faces.ravel()] = True
    n = mesh.n_vertices
    adj = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    n_comp, labels = connected_components(adj, directed=False)
    # isolated (unreferenced) vertices are their own components; do not count them
    components = len(np.unique(labels[used]))
    boundary = int((counts == 1).sum())
    non_manifold = int((counts > 2).sum())
    return MeshReport(
        n_vertices=n,
        n_faces=mesh.n_faces,
        topology_id=mesh.topology_id,
        bounds=mesh.bounds.tolist(),
        watertight=boundary == 0 and non_manifold == 0,
        components=int(components),
        boundary_edges=boundary,
        non_manifold_edges=non_manifold,
        unreferenced_vertices=int((~used).sum()),
    )


# --------------------------------------------------------------------------- writers


def _obj_bytes(mesh: Mesh) -> bytes:
    buf = io.StringIO()
    buf.write(f"# {mesh.name}: {mesh.n_vertices} vertices, {mesh.n_faces} faces (lineup)\n")
    np.savetxt(buf, mesh.vertices, fmt="v %.9g %.9g %.9g")
    np.savetxt(buf, mesh.faces + 1, fmt="f %d %d %d")
    return buf.getvalue().encode()


def _off_bytes(mesh: Mesh) -> bytes:
    buf = io.StringIO()
    buf.write(f"OFF\n{mesh.n_vertices} {mesh.n_faces} 0\n")
    np.savetxt(buf, mesh.vertices, fmt="%.9g %.9g %.9g")
    np.savetxt(buf, mesh.faces, fmt="3 %d %d %d")
    return buf.getvalue().encode()


def _ply_bytes(mesh: Mesh, colors: np.ndarray | None = None) -> bytes:
    header = [
        "ply",
        "format binary_little_endian 1.0",
        f"comment {mesh.name} (lineup, vertex order preserved)",
        f"element vertex {mesh.n_vertices}",
        "property float x",
        "property float y",
        "property float z",
    ]
    vdtype = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
        vdtype += [("r", "u1"), ("g", "u1"), ("b", "u1")]
    header += [
        f"element face {mesh.n_faces}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    vert = np.empty(mesh.n_vertices, dtype=vdtype)
    vert["x"], vert["y"], vert["z"] = mesh.vertices.T.astype(np.float32)
    if colors is not None:
        c = np.asarray(colors)[:, :3].astype(np.uint8)
        vert["r"], vert["g"], vert["b"] = c.T
    face = np.empty(mesh.n_faces, dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face["n"] = 3
    face["i"] = mesh.faces.astype(np.int32)
    return ("\n".join(header) + "\n").encode() + vert.tobytes() + face.tobytes()


def export_mesh(mesh: Mesh, file_type: str) -> bytes:
    """Serialise one mesh, vertex order kept exactly.

    OBJ, OFF and PLY are written by hand (trivial formats; we control ordering and
    precision: OBJ/OFF use 9 significant digits, i.e. float32 round-trip exact; PLY is
    binary float32). STL has no shared vertices at all. GLB goes through
    :mod:`lineup.gltf` so single members and line-ups share one writer.
    """
    ft = file_type.lower().lstrip(".")
    if ft == "obj":
        return _obj_bytes(mesh)
    if ft == "off":
        return _off_bytes(mesh)
    if ft == "ply":
        return _ply_bytes(mesh)
    if ft == "stl":
        return mesh.to_trimesh().export(file_type="stl")
    if ft == "glb":
        from .gltf import mesh_to_glb  # lazy: the GLB writer is only needed for glb

        return mesh_to_glb(mesh)
    raise MeshError(
        f"cannot write {ft!r}; supported: {', '.join(WRITE_FORMATS)}", code="unsupported-format"
    )


def save_mesh(mesh: Mesh, path: str | Path) -> Path:
    """Write ``mesh`` to ``path``; the format comes from the extension."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(export_mesh(mesh, path.suffix))
    return path
