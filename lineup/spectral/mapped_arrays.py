"""Named arrays in one file that a local store can memory-map (a family's level).

:class:`~lineup.spectral.cache.BasisCache` stores small named arrays as an ``.npz``
(``put_arrays``: a decimated level), which every reader decodes into memory. A
subdivision family's level is large -- the composed prolongation of a 1.56M-vertex
car four levels up is ~60 MB of csr arrays -- and read by every worker process and
the API, so it is stored like the bases: in a layout whose arrays can be mapped
read-only where the store is local (the pages are the kernel's page cache, shared
by every process, read only where a product touches them), and read-only views of
one download otherwise::

    [b"LUARRS01"][uint64 LE offset of the index][uint64 LE its length][zeros to 64]
    [array 0: raw C-order bytes][zeros to a multiple of 64][array 1] ...
    [index: JSON {"arrays": [{"name", "dtype", "shape", "offset"}, ...]}]

Every array starts on a 64-byte boundary, so a mapped ``float64`` or ``int32`` array
is aligned (sparse kernels use it in place, with no copy). The index's offset plus its
length is the file's size; a file whose size is not that, whose index does not
parse, or whose arrays lie outside it is refused (``ValueError``): torn or foreign,
a miss for the cache.
Values are replaced by rename (:meth:`~lineup.store.ArtifactStore.open_write`), so a
mapping keeps the contents it was made from.
"""

from __future__ import annotations

import io
import json
import mmap
import struct
from pathlib import Path
from typing import IO, Any

import numpy as np

_MAGIC = b"LUARRS01"
#: magic, offset of the index, its length
_HEAD = struct.Struct("<8sQQ")
_ALIGN = 64
#: dtype kinds a stored array may have: bool, signed / unsigned integers, floats
_KINDS = "biuf"


def _pad(n: int) -> int:
    return -n % _ALIGN


def write_arrays(arrays: dict[str, np.ndarray], fh: IO[bytes]) -> int:
    """Write ``arrays`` in the layout above to a binary file object; the bytes written.

    The offsets are laid out first, so the head (which says where the index is) is
    written first and the file is written front to back (no seek)."""
    # np.asarray(order="C"), not np.ascontiguousarray: that makes a 0-d array 1-d
    parts = [np.asarray(a, order="C") for a in arrays.values()]
    entries: list[dict[str, Any]] = []
    offset = _HEAD.size + _pad(_HEAD.size)
    for name, a in zip(arrays, parts, strict=True):
        entries.append({"name": name, "dtype": a.dtype.str, "shape": list(a.shape),
                        "offset": offset})
        offset += a.nbytes + _pad(a.nbytes)
    index = json.dumps({"arrays": entries}).encode()
    fh.write(_HEAD.pack(_MAGIC, offset, len(index)) + bytes(_pad(_HEAD.size)))
    for a in parts:
        if a.nbytes:
            fh.write(memoryview(a).cast("B"))
        fh.write(bytes(_pad(a.nbytes)))
    fh.write(index)
    return offset + len(index)


def encode_arrays(arrays: dict[str, np.ndarray]) -> bytes:
    """``arrays`` as bytes in the layout above."""
    buf = io.BytesIO()
    write_arrays(arrays, buf)
    return buf.getvalue()


def _index(head: bytes, read: Any, size: int) -> list[dict[str, Any]]:
    """The checked index of a file of ``size`` bytes: ``head`` its first bytes,
    ``read(offset, length)`` its bytes there."""
    if len(head) < _HEAD.size:
        raise ValueError("array file shorter than its head (torn?)")
    magic, at, length = _HEAD.unpack(head[: _HEAD.size])
    if magic != _MAGIC or at + length != size:
        raise ValueError("not an array file, or a torn one")
    try:
        index = json.loads(read(at, length))
        entries = list(index["arrays"])
        for e in entries:
            dt = np.dtype(e["dtype"])
            if dt.kind not in _KINDS or dt.hasobject:
                raise ValueError(f"array file holds a {dt} array")
            n = int(np.prod(e["shape"], dtype=np.int64)) * dt.itemsize
            if min(e["shape"], default=0) < 0 or not 0 <= int(e["offset"]) <= at - n:
                raise ValueError("array file's index points outside its arrays")
    except (KeyError, TypeError, json.JSONDecodeError) as exc:
        raise ValueError(f"array file has no valid index: {exc}") from None
    return entries


def _views(buf: Any, entries: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    out = {}
    for e in entries:
        dt = np.dtype(e["dtype"])
        shape = tuple(int(s) for s in e["shape"])
        count = int(np.prod(shape, dtype=np.int64))
        a = (np.frombuffer(buf, dtype=dt, count=count, offset=int(e["offset"])) if count
             else np.zeros(0, dtype=dt))
        a = a.reshape(shape)
        a.flags.writeable = False
        out[e["name"]] = a
    return out


def decode_arrays(data: bytes) -> dict[str, np.ndarray]:
    """Inverse of :func:`encode_arrays`: read-only views of ``data`` (no copy)."""
    return _views(data, _index(data[: _HEAD.size], lambda o, n: data[o : o + n], len(data)))


def map_arrays(path: str | Path) -> dict[str, np.ndarray]:
    """The arrays of a file in the layout above, memory-mapped read-only.

    One mapping of the whole file; every array is a view of it, and the mapping lives
    as long as any of them. The head is parsed from the mapping itself, so index and
    data always belong to one inode even if the file is replaced meanwhile.
    """
    with open(path, "rb") as fh:
        size = fh.seek(0, 2)
        if size == 0:
            raise ValueError("empty array file")
        mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    return _views(mm, _index(mm[: _HEAD.size], lambda o, n: mm[o : o + n], size))
