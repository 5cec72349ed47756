"""What the formats share: the dispatch record, the one trimesh call, a text writer.

Vertex order *is* the correspondence between the meshes of a family, so trimesh is
called in exactly one place, with ``process=False`` (no merging of duplicate vertices,
no removal of degenerate faces) and ``maintain_order=True`` (OBJ: no re-indexing by
texture/normal tuples). Its exception text is logged, never shown: failures are
described in the file's terms (:func:`parse_error`).
"""

from __future__ import annotations

import functools
import io
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...errors import MeshError
from ...mesh import Mesh

_log = logging.getLogger(__name__)


class Counts(tuple):
    """``(vertices, faces)`` a file announces, with ``note``: how they were counted
    (glTF: through node instancing), for the refusal's message. Equal to the plain
    pair, so a format may return either."""

    note: str | None

    def __new__(cls, vertices: int, faces: int, note: str | None = None) -> Counts:
        self = super().__new__(cls, (int(vertices), int(faces)))
        self.note = note
        return self


@dataclass(frozen=True)
class Reader:
    """One file type's reading side, as the dispatch table holds it.

    Attributes
    ----------
    sniff
        Cheap content checks that refuse random bytes before any parser sees them
        (``unparseable-mesh``).
    header_counts
        ``(vertices, faces)`` the file announces, read without building anything
        (``None``: the format cannot tell before parsing). glTF counts through node
        instancing (its census), so a small file whose nodes instance one mesh many
        times announces what flattening it would build.
    read
        Build the trimesh object (a ``Trimesh`` or a ``Scene``) from checked bytes,
        given the vertex and face caps (formats that count while reading, like glTF's
        census, refuse past them; the others were counted by ``header_counts``).
    arrays
        Optional: ``(vertices, faces)`` of a file this format can read without
        trimesh, exactly as ``read`` + flattening would give them, or None (then
        ``read`` reads it). OBJ's plain files (:mod:`.obj_plain`).
    """

    sniff: Callable[[bytes], None]
    header_counts: Callable[[bytes], tuple[int, int] | None]
    read: Callable[[bytes, int, int], Any]
    arrays: Callable[[bytes], tuple[np.ndarray, np.ndarray] | None] | None = None


@functools.cache
def no_resolver_class() -> type:
    """The trimesh resolver that refuses every external reference (a class made on
    first use: trimesh is imported only when a file needs it, not by a plain OBJ)."""
    import trimesh  # lazy: ~0.8 s of imports (scipy.spatial, networkx)

    class NoResolver(trimesh.resolvers.Resolver):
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

        def namespaced(self, namespace: str) -> NoResolver:  # pragma: no cover
            return self

        def keys(self):  # pragma: no cover
            return iter(())

    return NoResolver


def load_with_trimesh(data: bytes, ft: str) -> Any:
    """Let trimesh build ``data`` (already sniffed and counted) keeping vertex order."""
    import trimesh  # lazy: see no_resolver_class

    try:
        return trimesh.load(
            io.BytesIO(data),
            file_type=ft,
            process=False,
            maintain_order=True,
            resolver=no_resolver_class()(),
            skip_materials=True,
        )
    except (MeshError, MemoryError):  # MemoryError: the isolated child's budget
        raise
    except Exception as exc:  # trimesh raises anything from KeyError to struct.error
        raise parse_error(exc, ft) from exc


def parse_error(exc: Exception, ft: str) -> MeshError:
    """Classify a trimesh failure in the user's terms (the library's exception text is
    logged, never shown): bad face indices get their own code, the rest is
    ``unparseable-mesh``. (The OBJ and OFF readers index the vertex array while
    parsing, so an out-of-range face fails there rather than in validation.)"""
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


def write_text(mesh: Mesh, header: str, vertex_line: str, face_line: str, base: int = 0
               ) -> bytes:
    """A text mesh file: ``header``, then a ``vertex_line`` per vertex in order and a
    ``face_line`` per face (indices from ``base``); ``%.9g`` in the vertex format is
    float32 round-trip exact."""
    buf = io.StringIO()
    buf.write(header)
    np.savetxt(buf, mesh.vertices, fmt=vertex_line)
    np.savetxt(buf, mesh.faces + base, fmt=face_line)
    return buf.getvalue().encode()
