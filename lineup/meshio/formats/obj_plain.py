"""A numpy reader for *plain* OBJ files, with trimesh's exact result.

A plain OBJ holds only ``v x y z`` lines (three numbers), ``f`` lines of positive
1-based vertex indices (no ``/vt/vn`` parts) that are all triangles or all quads,
``#`` comment lines, ``s`` (smoothing group) lines and empty lines -- what the family
meshes of a line-up usually are (the Umetani cars). trimesh's reader costs ~0.8 s of
imports in a CLI run (scipy.spatial, networkx); this one is numpy only, and gives
the same numbers: the ``v`` values through the same ``np.fromstring`` parse trimesh
uses, in file order, the faces as written less one, quads split as trimesh splits
them (every quad's ``(0, 1, 2)``, then every quad's ``(2, 3, 0)``).
``tests/lineup/meshio/test_obj_plain.py`` compares it with trimesh, bit for bit, on
every OBJ in ``shared/data`` and on generated cases.

Anything else returns ``None`` and is read by trimesh as before: polygons, triangles
mixed with quads (trimesh's triangulation reorders them), negative or zero indices,
``v/vt/vn`` corners, ``vt`` / ``vn`` / ``o`` / ``g`` / ``usemtl`` / ``mtllib`` lines
(what a mesh wears is read from the original text beside trimesh's geometry), vertex
colours, tabs, leading blanks, line continuations, non-ASCII bytes, an index past the
last vertex (trimesh's error).
"""

from __future__ import annotations

import warnings

import numpy as np

_NL, _SP = 10, 32


def _table(chars: bytes) -> np.ndarray:
    t = np.zeros(256, bool)
    t[np.frombuffer(chars, np.uint8)] = True
    return t


#: the bytes a plain ``v`` / ``f`` line may hold once its keyword is blanked
_NUMBER_BYTES = _table(b"0123456789.+-eE ")
_INDEX_BYTES = _table(b"0123456789 ")


def _usable(data: bytes) -> bytes | None:
    """``data`` with ``\\r\\n`` as ``\\n``, or None where trimesh's text handling could
    differ from a byte-wise parse (non-ASCII, lone ``\\r``, ``\\`` continuations, its
    ``+e`` / ``-e`` rewrite, material words it finds anywhere, no faces)."""
    if not data.isascii():
        return None
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n")
        if b"\r" in data:
            return None
    if any(w in data for w in (b"\\", b"+e", b"-e", b"usemtl", b"mtllib")):
        return None
    if b"f " not in data or b"v " not in data:
        return None
    return data if data.endswith(b"\n") else data + b"\n"


def _lines(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Per line of the bytes ``a`` (each line ends in ``\\n``): ``(first byte's offset,
    is v, is f)``; None when a line is not ``v ...``, ``f ...``, ``s ...``, ``#...`` or
    empty (trimesh reads a smoothing group's ``s`` line as nothing, like a comment)."""
    ends = np.flatnonzero(a == _NL)
    starts = np.empty_like(ends)
    starts[0], starts[1:] = 0, ends[:-1] + 1
    first = a[starts]
    second = a[np.minimum(starts + 1, len(a) - 1)]
    is_v = (first == ord("v")) & (second == _SP)
    is_f = (first == ord("f")) & (second == _SP)
    is_s = (first == ord("s")) & (second == _SP)
    if not (is_v | is_f | is_s | (first == ord("#")) | (starts == ends)).all():
        return None
    return starts, is_v, is_f


def _numbers(b: np.ndarray, starts: np.ndarray, lines: np.ndarray, allowed: np.ndarray,
             dtype: type, per_line: tuple[int, ...] = (3,)) -> np.ndarray | None:
    """The numbers of the lines ``lines`` marks, as an ``(lines, p)`` array, parsed as
    trimesh does (``np.fromstring``); ``b`` holds only those lines' bytes after their
    keyword (all else, newlines too, blanked to spaces). None unless every such line
    holds the same number ``p`` (one of ``per_line``) of tokens of ``allowed`` bytes
    that parse into ``p`` numbers."""
    if not allowed[b].all():
        return None
    sep = b == _SP
    token = ~sep
    token[1:] &= sep[:-1]  # the first byte of each token
    del sep
    total = int(np.count_nonzero(token))
    # tokens per line, modulo 256 (a uint8 reduceat: 20x faster than a bool one cast to
    # int64 on short lines); with the exact total below it is exact: each line's count
    # is p + 256 k with k >= 0, and they sum to p * lines only if every k is 0
    counts = np.add.reduceat(token.view(np.uint8), starts, dtype=np.uint8)[lines]
    del token
    p = int(counts[0])
    if p not in per_line or (counts != p).any() or total != p * len(counts):
        return None
    with warnings.catch_warnings():  # a malformed number: fewer values, trimesh reads it
        warnings.simplefilter("ignore")
        values = np.fromstring(b.tobytes(), dtype=dtype, sep=" ")
    if len(values) != p * len(counts):
        return None
    return values.reshape(-1, p)


def _only(a: np.ndarray, starts: np.ndarray, lines: np.ndarray) -> np.ndarray:
    """A copy of ``a`` with every byte outside the marked lines, each marked line's
    keyword byte and every newline blanked to a space (one byte per byte of the file:
    the peak of a parse is a few times the file, below trimesh's)."""
    lengths = np.diff(starts, append=len(a))
    b = np.where(np.repeat(lines, lengths), a, np.uint8(_SP))
    b[starts[1:] - 1] = _SP  # the newlines (the last byte is one too)
    b[-1] = _SP
    b[starts[lines]] = _SP
    return b


def parse_plain_obj(data: bytes) -> tuple[np.ndarray, np.ndarray] | None:
    """``(vertices (n, 3) float64, faces (m, 3) int64)`` of a plain OBJ (module
    docstring), exactly as ``trimesh.load(..., process=False, maintain_order=True)``
    builds them; None for any other file (then trimesh reads it)."""
    text = _usable(data)
    if text is None:
        return None
    a = np.frombuffer(text, np.uint8)
    lines = _lines(a)
    if lines is None:
        return None
    starts, is_v, is_f = lines
    if not is_v.any() or not is_f.any():
        return None
    V = _numbers(_only(a, starts, is_v), starts, is_v, _NUMBER_BYTES, np.float64)
    if V is None:
        return None
    F = _numbers(_only(a, starts, is_f), starts, is_f, _INDEX_BYTES, np.int64, (3, 4))
    if F is None or F.min() < 1 or F.max() > len(V):
        return None  # 0 or past the end: trimesh's reading (and its error)
    F -= 1
    if F.shape[1] == 4:  # trimesh.geometry.triangulate_quads, all quads: two blocks
        F = np.vstack((F[:, [0, 1, 2]], F[:, [2, 3, 0]]))
    return V, F
