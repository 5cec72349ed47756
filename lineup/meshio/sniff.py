"""Which file type a mesh is, told from its name and its first bytes.

The cheap checks here run before any parser: they turn random bytes, an empty upload or
binary data in a text format into ``unparseable-mesh`` in the file's terms, and they
recognise STEP / IGES by content whatever the file is called. The per-format magic
checks (GLB header length, binary STL size) are each format's ``sniff`` in
:mod:`lineup.meshio.formats`; this module is a leaf that they build on.
"""

from __future__ import annotations

from pathlib import Path

from ..cad import CAD_EXTENSIONS, sniff_cad
from ..errors import MeshError

#: File types we read; the key is the lower-case extension without the dot. STEP and
#: IGES are tessellated by :mod:`lineup.cad` (the optional ``cad`` extra). The mesh
#: types are the keys of :data:`lineup.meshio.formats.READERS` (a test keeps the two in
#: step: this module cannot import that table, whose readers import this module).
READ_FORMATS = ("obj", "ply", "stl", "off", "glb", "gltf", "step", "stp", "iges", "igs")

#: Control bytes that never occur in a text mesh (tab, LF, VT, FF, CR are allowed).
_BINARY_BYTES = bytes(range(0, 9)) + bytes(range(14, 32)) + b"\x7f"


def file_type(path: str | Path | None, file_type: str | None) -> str:
    """The lower-case file type of a mesh: ``file_type`` if given, else the extension.

    Raises
    ------
    MeshError
        ``unsupported-format`` for a type we do not read; a plain error when neither a
        type nor a path with an extension says what the file is.
    """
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


def is_cad(data: bytes, ft: str) -> bool:
    """Whether the file is STEP / IGES: by its type, or by content under another name."""
    return ft in CAD_EXTENSIONS or sniff_cad(data) is not None


def require_content(data: bytes) -> None:
    """Refuse an empty file (``unparseable-mesh``) before any format looks at it."""
    if not data:
        raise MeshError("the file is empty", code="unparseable-mesh")


def looks_binary(data: bytes) -> bool:
    """Whether ``data`` is binary rather than text.

    Any NUL byte, or more than 1 % control bytes in the first 64 KiB, means binary.
    (Non-UTF-8 text such as Latin-1 comments is still text: no control bytes.)
    """
    if b"\x00" in data:
        return True
    head = data[:65536]
    n_ctrl = len(head) - len(head.translate(None, _BINARY_BYTES))
    return n_ctrl > 0.01 * len(head)


def require_text(data: bytes, ft: str) -> None:
    """Refuse binary data in a text format (OBJ, OFF, glTF JSON) as ``unparseable-mesh``."""
    if looks_binary(data):
        raise MeshError(
            f"a .{ft} file must be text; this looks like binary data",
            code="unparseable-mesh",
        )
