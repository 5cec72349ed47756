"""One module per mesh file format, and the dispatch tables keyed by file type.

Each format module exposes ``sniff`` (cheap content checks), ``header_counts`` (the
sizes its file announces, read before anything is built), ``read`` (the trimesh
object, built with ``process=False`` and ``maintain_order=True`` in
:func:`~lineup.meshio.formats.common.load_with_trimesh`) and ``write`` (vertices in the
order they came). The pipeline that calls them in that order is
:mod:`lineup.meshio.read`; STEP / IGES are not here but in :mod:`lineup.cad`.
"""

from __future__ import annotations

from collections.abc import Callable

from ...mesh import Mesh
from . import gltf, obj, off, ply, stl
from .common import Reader

#: The reading side of each mesh format, keyed by lower-case extension (``gltf`` and
#: ``glb`` share one reader after normalisation).
READERS: dict[str, Reader] = {
    "obj": obj.READER,
    "ply": ply.READER,
    "stl": stl.READER,
    "off": off.READER,
    "glb": gltf.GLB_READER,
    "gltf": gltf.GLTF_READER,
}

#: The writer of each format :func:`lineup.meshio.export_mesh` writes. OBJ, OFF and
#: PLY are written by hand (trivial formats; we control ordering and precision: OBJ/OFF
#: use 9 significant digits, i.e. float32 round-trip exact; PLY is binary float32). STL
#: has no shared vertices at all. GLB goes through :mod:`lineup.gltf` so single members
#: and line-ups share one writer.
WRITERS: dict[str, Callable[[Mesh], bytes]] = {
    "obj": obj.write,
    "ply": ply.write,
    "off": off.write,
    "stl": stl.write,
    "glb": gltf.write,
}

#: File types :func:`lineup.meshio.export_mesh` writes.
WRITE_FORMATS = tuple(WRITERS)

__all__ = ["READERS", "WRITERS", "WRITE_FORMATS", "Reader"]
