"""A member's own GLB as byte ranges of the line-up GLB that already holds its data.

A line-up job stores the whole line-up as one GLB and offers each member as its own
GLB too. Written out, the members' files repeat what the line-up file holds: the
same float32 positions and normals, the same uint32 indices, the same textures -- at
1.56M vertices five more files of 43 MB each, ~0.45 s of casting and writing per
line-up (``bench/scale_service.py``: the worker's ``member GLBs`` stage). A
:class:`MemberPart` is the member's file without those bytes: its own header and JSON
(exactly what :func:`lineup.gltf.write_mesh_glb` writes for the member) and, for each
of its buffer views, where the identical bytes lie in the line-up file.
:meth:`MemberPart.assemble` puts the file together on request, the same bytes as the
member's own GLB (tested byte for byte).

The views are matched by what they hold (:attr:`lineup.gltf._Piece.key`: the
attribute, the mesh's vertex / face / surface objects, the face run, a texture's
digest), never by position in the file. A member whose views are not all in the
line-up file (displacement colours change its primitives; compressed line-ups have
no keyed views) has no part: it is written as its own file, as before.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .gltf import plan_mesh_glb
from .mesh import Mesh

if TYPE_CHECKING:
    from .store import ArtifactStore

#: The format of a stored part (``MemberPart.to_json``).
PART_VERSION = 1


@dataclass(frozen=True)
class MemberPart:
    """A GLB made of its own first bytes and ranges of another file.

    Attributes
    ----------
    source
        Where the ranges are read from (a store key of the line-up GLB).
    prefix
        The file's header, JSON chunk and BIN chunk header.
    total
        The file's size in bytes.
    ranges
        ``(offset, length, source_offset)``: bytes ``[offset, offset + length)`` of the
        file are ``[source_offset, source_offset + length)`` of ``source``; every
        other byte after the prefix is the zero padding between views.
    """

    source: str
    prefix: bytes
    total: int
    ranges: tuple[tuple[int, int, int], ...]

    def to_json(self) -> bytes:
        return json.dumps({
            "version": PART_VERSION, "source": self.source, "total": self.total,
            "prefix": base64.b64encode(self.prefix).decode("ascii"),
            "ranges": [list(r) for r in self.ranges],
        }, separators=(",", ":")).encode()

    @classmethod
    def from_json(cls, data: bytes) -> MemberPart:
        doc: dict[str, Any] = json.loads(data)
        if doc.get("version") != PART_VERSION:
            raise ValueError(f"member part of version {doc.get('version')!r}")
        return cls(str(doc["source"]), base64.b64decode(doc["prefix"]), int(doc["total"]),
                   tuple((int(a), int(b), int(c)) for a, b, c in doc["ranges"]))

    def assemble(self, read: Callable[[int, int], bytes]) -> bytes:
        """The whole file; ``read(offset, length)`` returns bytes of :attr:`source`.

        Raises
        ------
        ValueError
            A range came back short (the source is not the file the part was made of).
        """
        out = bytearray(self.total)
        out[: len(self.prefix)] = self.prefix
        at = len(self.prefix)
        for offset, length, source_offset in self.ranges:
            data = read(source_offset, length)
            if len(data) != length:
                raise ValueError(f"{self.source}: {len(data)} bytes at {source_offset}, "
                                 f"expected {length}")
            out[at + offset : at + offset + length] = data
        return bytes(out)


def member_part(lineup: Any, mesh: Mesh, extras: dict[str, Any] | None, source: str
                ) -> MemberPart | None:
    """The part of ``mesh``'s own GLB (:func:`lineup.gltf.write_mesh_glb` with
    ``extras``) in the planned GLB ``lineup`` (:func:`lineup.gltf.plan_lineup_glb`, or a
    job's single-mesh :func:`~lineup.gltf.plan_mesh_glb`, stored at ``source``), or None
    when some of its bytes are not in it.

    ``mesh`` must hold the member's own arrays (a renamed member: ``with_vertices`` of
    the same vertices keeps them), which is what the keys compare.
    """
    own = plan_mesh_glb(mesh, extras=extras)
    base = len(lineup.prefix())
    ranges = []
    for piece in own.pieces:
        at = lineup.piece_of_key.get(piece.key) if piece.key is not None else None
        if at is None:
            return None
        theirs = lineup.pieces[at]
        if (theirs.nbytes, theirs.dtype) != (piece.nbytes, piece.dtype):
            return None
        ranges.append((piece.offset, piece.nbytes, base + theirs.offset))
    return MemberPart(source, own.prefix(), own.total, tuple(ranges))


#: The key suffix of a stored part (beside the line-up GLB it reads from).
PART_SUFFIX = ".glb.part.json"


def read_member_glb(store: ArtifactStore, key: str) -> bytes:
    """The member GLB stored at ``key``: a whole file, or a part (``PART_SUFFIX``)
    assembled from ranges of its line-up GLB. :class:`KeyError` when either is gone."""
    if not key.endswith(PART_SUFFIX):
        return store.get_bytes(key)
    part = MemberPart.from_json(store.get_bytes(key))
    return part.assemble(lambda offset, length: store.get_range(part.source, offset, length))
