"""Content-addressed cache of eigenbases over an :class:`~lineup.store.ArtifactStore`.

Key: ``(geometry hash, laplacian kind, mass kind, k, code version)``
(:func:`lineup.spectral.basis.basis_key`; the combinatorial basis is keyed by the
topology id, so one file serves a whole family). The value, ``bases/<key>.npy``, is
one file laid out so that a local store can **memory-map** the eigenvectors instead
of reading them::

    [.npy header, 64-byte aligned][float32 (n, k) C-order eigenvectors]
    [uncompressed .npz: eigenvalues f8 (k,), mass f8 (n,), meta (JSON bytes)]
    [footer: b"LUBASIS1" + uint64 LE length of the .npz]

* ``eigenvectors``: float32 -- half the size of float64, and enough for mixing:
  float32 rounding is a relative 6e-8 per entry, which moves a reconstruction by
  about 1e-7 of the bounding-box diagonal and ``E^T M E`` by ~1e-6 from ``I``
  (tested in ``tests/lineup/spectral/test_cache.py``; float16 was measured and
  rejected, see docs/spectral.md). The file *is* a valid ``.npy`` of them
  (``np.load`` ignores the bytes after the array), so any numpy tool can read it.
* ``eigenvalues`` and ``mass``: float64 (small, and the fast route needs exact mass);
* ``meta``: JSON with the provenance fields of :class:`~lineup.spectral.basis.Basis`.

One file rather than an ``.npy`` next to a metadata blob: a single rename replaces
the value atomically, so a reader can never pair new eigenvectors with old metadata.

A hit on a :class:`~lineup.store.LocalStore` reads the header and the trailer and
maps the eigenvectors read-only (``np.memmap(mode="r")``): no bytes of ``E`` are read
until a product touches them, the pages are the kernel's page cache (shared by every
process on the machine, reclaimable), and a write into the array raises. A remote
store's hit is one download; its eigenvectors are a read-only ``np.frombuffer`` view
of the downloaded bytes (no second copy). Entries of the older ``.npz`` layout
(``bases/<key>.npz``) are still read (decoded into memory, read-only too); new ones
are written in the mapped layout.

Replacing or deleting a file that a process has mapped is safe on Linux (POSIX): the
rename / unlink removes the *name*, the mapped inode lives until the last mapping is
closed, so the reader keeps the old, complete contents. Each live mapping holds one
file descriptor (Python's ``mmap`` keeps a duplicate) until its array is collected.

Besides bases the cache holds a family's coarse level under ``<prefix>/meta/``: a
decimated one as an ``.npz`` (:meth:`BasisCache.put_arrays`), a detected subdivision
level in the mapped layout of :mod:`.mapped_arrays` (:meth:`BasisCache.put_mapped`,
memory-mapped on a hit like the eigenvectors).

A request for ``k`` modes is also served by a stored basis with more modes
(truncated: a column slice of the mapping, still no read), so computing 3000 modes
once also answers every smaller request. Counters ``hits`` / ``misses`` say what
happened.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import struct
import threading
import zipfile
from dataclasses import replace
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..deprecation import renamed
from ..store import ArtifactStore, open_store
from .basis import CODE_VERSION, Basis, Eigensolver, Progress, basis_key, compute_basis
from .mapped_arrays import decode_arrays, map_arrays, write_arrays

_K_RE = re.compile(r"-k(\d+)-v")
#: Footer of the mapped layout: magic + little-endian uint64 length of the trailer.
_FOOTER = struct.Struct("<8sQ")
_MAGIC = b"LUBASIS1"
#: Rows of float32 eigenvectors converted and written per piece (~4 MB).
_WRITE_BLOCK_BYTES = 4 << 20
#: Errors that make a stored entry a miss (vanished, torn, corrupt, foreign).
_BAD_ENTRY = (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile)


def _meta(basis: Basis) -> dict[str, Any]:
    return {
        "laplacian": basis.laplacian,
        "mass_kind": basis.mass_kind,
        "key": basis.key,
        "n": basis.n,
        "n_modes": basis.n_modes,
        "topology_id": basis.topology_id,
        "solver": basis.solver,
        "seconds": basis.seconds,
        "code_version": CODE_VERSION,
    }


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _from_parts(
    E: np.ndarray, eigenvalues: np.ndarray, mass: np.ndarray, meta: dict[str, Any]
) -> Basis:
    # every array of a stored basis is read-only, mapped or not: the mixing code must
    # never write into a basis (a memmap would raise), and this keeps both paths equal
    return Basis(
        eigenvalues=_readonly(eigenvalues),
        eigenvectors=E if not E.flags.writeable else _readonly(E),
        mass=_readonly(mass),
        laplacian=meta["laplacian"],
        mass_kind=meta["mass_kind"],
        key=meta["key"],
        n=int(meta["n"]),
        n_modes=int(meta.get("n_modes", 0)),
        topology_id=meta.get("topology_id", ""),
        solver=meta.get("solver", ""),
        seconds=float(meta.get("seconds", 0.0)),
    )


def _trailer(basis: Basis) -> bytes:
    buf = io.BytesIO()
    np.savez(
        buf,
        eigenvalues=np.asarray(basis.eigenvalues, dtype=np.float64),
        mass=np.asarray(basis.mass, dtype=np.float64),
        meta=np.frombuffer(json.dumps(_meta(basis)).encode(), dtype=np.uint8),
    )
    return buf.getvalue()


def write_basis(basis: Basis, fh: IO[bytes]) -> int:
    """Write ``basis`` in the mapped layout (module docstring) to a binary file object.

    The float32 eigenvectors are converted and written in row blocks, so no float32
    copy of the whole ``(n, k)`` array is made. Returns the number of bytes written.
    """
    E = basis.eigenvectors
    n, k = E.shape
    header = {"descr": "<f4", "fortran_order": False, "shape": (int(n), int(k))}
    head = io.BytesIO()
    np.lib.format.write_array_header_1_0(head, header)
    fh.write(head.getvalue())
    rows = max(1, _WRITE_BLOCK_BYTES // max(1, 4 * k))
    for i in range(0, n, rows):
        # float64 -> float32 rounds each entry on its own: blocks = one astype, bitwise
        fh.write(memoryview(np.ascontiguousarray(E[i : i + rows], dtype="<f4")).cast("B"))
    tail = _trailer(basis)
    fh.write(tail)
    fh.write(_FOOTER.pack(_MAGIC, len(tail)))
    return head.tell() + 4 * n * k + len(tail) + _FOOTER.size


def encode_basis(basis: Basis) -> bytes:
    """``basis`` as bytes in the mapped layout (float32 eigenvectors)."""
    buf = io.BytesIO()
    write_basis(basis, buf)
    return buf.getvalue()


def encode_basis_npz(basis: Basis) -> bytes:
    """The older layout: one uncompressed ``.npz`` (float32 eigenvectors).

    Still what ``lineup basis -o`` exports (a self-describing file for other tools),
    and how entries written before the mapped layout look.
    """
    buf = io.BytesIO()
    np.savez(
        buf,
        eigenvectors=np.ascontiguousarray(basis.eigenvectors, dtype=np.float32),
        eigenvalues=np.asarray(basis.eigenvalues, dtype=np.float64),
        mass=np.asarray(basis.mass, dtype=np.float64),
        meta=np.frombuffer(json.dumps(_meta(basis)).encode(), dtype=np.uint8),
    )
    return buf.getvalue()


def _read_trailer(blob: bytes | memoryview) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
        return z["eigenvalues"], z["mass"], json.loads(bytes(z["meta"]).decode())


def _parse_header(fh: IO[bytes]) -> tuple[int, int, int]:
    """``(n, k, data offset)`` of the eigenvector ``.npy`` at the start of ``fh``."""
    major, _ = np.lib.format.read_magic(fh)
    if major != 1:
        raise ValueError(f"unexpected .npy version {major} in a basis file")
    shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
    if len(shape) != 2 or fortran or dtype != np.dtype("<f4"):
        raise ValueError(f"not a basis file: eigenvectors {dtype} {shape} fortran={fortran}")
    return int(shape[0]), int(shape[1]), fh.tell()


def _check_sizes(n: int, k: int, offset: int, size: int, footer: bytes) -> tuple[int, int]:
    """Where the trailer starts and how long it is; ``ValueError`` for a torn file."""
    end = offset + 4 * n * k
    if size < end + _FOOTER.size:
        raise ValueError("basis file is shorter than its header says (torn?)")
    magic, length = _FOOTER.unpack(footer)
    if magic != _MAGIC or end + length + _FOOTER.size != size:
        raise ValueError("basis file has no valid trailer")
    return end, length


def decode_basis(data: bytes) -> Basis:
    """Inverse of :func:`encode_basis` (and of :func:`encode_basis_npz`).

    The eigenvectors are a read-only view of ``data`` (mapped layout) -- no copy.
    """
    if data[:2] == b"PK":  # a zip: the older .npz layout
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            return _from_parts(z["eigenvectors"], z["eigenvalues"], z["mass"], meta)
    fh = io.BytesIO(data)
    n, k, offset = _parse_header(fh)
    end, length = _check_sizes(n, k, offset, len(data), data[-_FOOTER.size :])
    view = memoryview(data)
    lam, mass, meta = _read_trailer(view[end : end + length])
    E = np.frombuffer(data, dtype="<f4", count=n * k, offset=offset).reshape(n, k)
    return _from_parts(E, lam, mass, meta)


def map_basis(path: str | Path) -> Basis:
    """A basis file of the mapped layout with its eigenvectors memory-mapped read-only.

    Only the header and the trailer (eigenvalues, mass, meta) are read; the mapping is
    made from the same open file, so header and data always belong to one inode even
    if the file is replaced meanwhile.
    """
    with open(path, "rb") as fh:
        n, k, offset = _parse_header(fh)
        size = os.fstat(fh.fileno()).st_size
        fh.seek(max(0, size - _FOOTER.size))
        end, length = _check_sizes(n, k, offset, size, fh.read(_FOOTER.size))
        fh.seek(end)
        lam, mass, meta = _read_trailer(fh.read(length))
        if n * k == 0:  # mmap cannot map 0 bytes
            E = np.zeros((n, k), dtype="<f4")
        else:
            E = np.memmap(fh, dtype="<f4", mode="r", offset=offset, shape=(n, k), order="C")
    return _from_parts(E, lam, mass, meta)


def is_mapped(basis: Basis) -> bool:
    """Whether ``basis``'s eigenvectors are a memory map (of a local cache file)."""
    E = basis.eigenvectors
    while E is not None:
        if isinstance(E, np.memmap):
            return True
        E = E.base if isinstance(E.base, np.ndarray) else None
    return False


class BasisCache:
    """Eigenbases stored under ``<prefix>/<key>.npy`` in an artifact store.

    Parameters
    ----------
    store
        An :class:`ArtifactStore`, a directory / URL for :func:`open_store`, or
        ``None`` for ``$LINEUP_CACHE_DIR`` (or the per-user default).
    prefix
        Key prefix inside the store.
    mmap
        Memory-map hits of a local store (default). ``False`` decodes every hit into
        memory, as before the mapped layout (for benchmarks and comparisons).
    """

    def __init__(
        self,
        store: ArtifactStore | str | Path | None = None,
        prefix: str = "bases",
        *,
        mmap: bool = True,
    ):
        self.store = store if isinstance(store, ArtifactStore) else open_store(store)
        self.prefix = prefix.strip("/")
        self.mmap = mmap
        self.hits = 0
        self.misses = 0
        self._lock = threading.Lock()

    def _key(self, basis_key_: str, ext: str = "npy") -> str:
        return f"{self.prefix}/{basis_key_}.{ext}"

    def _candidates(self, mesh: Any, k: int, laplacian: str, mass: str) -> list[tuple[int, str]]:
        """Stored keys of the same mesh/operator with ``>= k`` modes: smallest ``k``
        first, the mapped layout before the older ``.npz`` of the same ``k``."""
        stem = basis_key(mesh, k, laplacian, mass)
        head = stem[: stem.rindex("-k")]
        found = []
        for key in self.store.list(f"{self.prefix}/"):
            name = key.rsplit("/", 1)[-1]
            if not name.startswith(head + "-k"):
                continue
            if not name.endswith((f"-v{CODE_VERSION}.npy", f"-v{CODE_VERSION}.npz")):
                continue
            m = _K_RE.search(name[len(head) :])
            if m and int(m.group(1)) >= k:
                found.append((int(m.group(1)), name.endswith(".npz"), key))
        return [(kk, key) for kk, _, key in sorted(found)]

    def _load(self, key: str) -> Basis:
        """One stored entry: mapped when the store is local and the layout allows."""
        if self.mmap and key.endswith(".npy"):
            path = self.store.local_path(key)
            if path is not None:
                return map_basis(path)
        return decode_basis(self.store.get_bytes(key))

    def get(
        self, mesh: Any, k: int, laplacian: str = "cotangent", mass: str = "voronoi"
    ) -> Basis | None:
        """The cached basis of ``mesh`` with ``k`` modes (truncated from a larger one)."""
        basis = self.peek(mesh, k, laplacian, mass)
        with self._lock:
            if basis is None:
                self.misses += 1
            else:
                self.hits += 1
        return basis

    def peek(
        self, mesh: Any, k: int, laplacian: str = "cotangent", mass: str = "voronoi"
    ) -> Basis | None:
        """:meth:`get` without counting: whether (and which) a basis is there
        (route ``auto`` asks before it chooses; a miss is no miss of a solve)."""
        bk = basis_key(mesh, k, laplacian, mass)
        keys = [key for key in (self._key(bk), self._key(bk, "npz")) if self.store.exists(key)]
        if not keys:
            keys = [key for _, key in self._candidates(mesh, k, laplacian, mass)]
        for key in keys:
            try:
                basis = self._load(key)
            except _BAD_ENTRY:
                continue  # vanished, torn or corrupt: treat as a miss
            if basis.n != mesh.n_vertices or basis.k < k:
                continue
            return basis if basis.k == k else basis.truncated(k)
        return None

    def has(self, mesh: Any, k: int, laplacian: str = "cotangent", mass: str = "voronoi"
            ) -> bool:
        """Whether a basis of ``mesh`` (anything with the ``geometry_hash`` /
        ``topology_id`` of :func:`basis_key`, a catalogue record too) with at least
        ``k`` modes is stored, as :meth:`peek` finds one, without reading it: the exact
        keys' existence, then one listing of the cache for a larger ``k`` -- what a
        job's estimate asks at submit."""
        bk = basis_key(mesh, k, laplacian, mass)
        if any(self.store.exists(self._key(bk, ext)) for ext in ("npy", "npz")):
            return True
        return bool(self._candidates(mesh, k, laplacian, mass))

    def put(self, basis: Basis) -> str:
        """Store ``basis`` under its key (written in pieces, renamed into place)."""
        key = self._key(basis.key)
        with self.store.open_write(key) as fh:
            write_basis(basis, fh)
        return key

    def _stored(self, basis: Basis, key: str) -> Basis:
        """What a later hit of ``key`` returns, without downloading it again."""
        if self.mmap and self.store.local_path(key) is not None:
            with contextlib.suppress(*_BAD_ENTRY):
                return map_basis(self.store.local_path(key))  # type: ignore[arg-type]
        # float64 -> float32 is the same rounding write_basis does: bit-identical
        E = np.ascontiguousarray(basis.eigenvectors, dtype=np.float32)
        return _from_parts(
            E,
            np.array(basis.eigenvalues, dtype=np.float64),
            np.array(basis.mass, dtype=np.float64),
            _meta(basis),
        )

    def get_or_compute(
        self,
        mesh: Any,
        k: int,
        laplacian: str = "cotangent",
        mass: str = "voronoi",
        *,
        eigensolver: Eigensolver = "auto",
        progress: Progress | None = None,
        solver: Eigensolver | None = None,
    ) -> Basis:
        """A hit, or a solve by ``eigensolver`` that is stored before it is returned.

        On a miss the *stored* (float32; mapped for a local store) version is returned
        too, so the first call and every later hit give bit-identical mixes. ``solver``
        is the deprecated spelling of ``eigensolver``.
        """
        eigensolver = renamed("BasisCache.get_or_compute", "solver", solver, "eigensolver",
                              eigensolver, "auto")
        hit = self.get(mesh, k, laplacian, mass)
        if hit is not None:
            if progress:
                progress(1.0, "basis from cache")
            return hit
        basis = compute_basis(
            mesh, k, laplacian=laplacian, mass=mass, eigensolver=eigensolver, progress=progress
        )
        key = self.put(basis)
        return replace(self._stored(basis, key), extra=dict(basis.extra))

    def get_meta(self, name: str) -> dict[str, Any] | None:
        """A small JSON record stored with :meth:`put_meta` (filter parameters)."""
        try:
            data = self.store.get_bytes(f"{self.prefix}/meta/{name}-v{CODE_VERSION}.json")
            return json.loads(data)
        except (KeyError, ValueError, OSError):
            return None

    def put_meta(self, name: str, record: dict[str, Any]) -> None:
        """Store a small JSON record (keyed like bases; versioned by CODE_VERSION)."""
        key = f"{self.prefix}/meta/{name}-v{CODE_VERSION}.json"
        self.store.put_bytes(key, json.dumps(record).encode())

    def get_arrays(self, name: str) -> dict[str, np.ndarray] | None:
        """Named arrays stored with :meth:`put_arrays` (a decimated coarse level), or
        ``None`` (absent, torn or corrupt)."""
        try:
            data = self.store.get_bytes(f"{self.prefix}/meta/{name}-v{CODE_VERSION}.npz")
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (KeyError, ValueError, OSError, zipfile.BadZipFile, EOFError):
            return None

    def has_arrays(self, name: str) -> bool:
        """Whether :meth:`put_arrays` stored ``name`` (one existence check, no read)."""
        return self.store.exists(f"{self.prefix}/meta/{name}-v{CODE_VERSION}.npz")

    def put_arrays(self, name: str, arrays: dict[str, np.ndarray]) -> None:
        """Store named arrays as one uncompressed ``.npz`` (written to a temporary
        file and renamed into place: a reader never sees half of it)."""
        key = f"{self.prefix}/meta/{name}-v{CODE_VERSION}.npz"
        with self.store.open_write(key) as fh:
            np.savez(fh, **arrays)

    def _mapped_key(self, name: str) -> str:
        return f"{self.prefix}/meta/{name}-v{CODE_VERSION}.arrays"

    def get_mapped(self, name: str) -> dict[str, np.ndarray] | None:
        """Named arrays stored with :meth:`put_mapped` (a subdivision family's level):
        memory-mapped read-only where the store is local and :attr:`mmap` is on,
        read-only views of one download otherwise; ``None`` if absent, torn or
        corrupt (:mod:`.mapped_arrays`)."""
        key = self._mapped_key(name)
        try:
            path = self.store.local_path(key) if self.mmap else None
            if path is not None:
                return map_arrays(path)
            return decode_arrays(self.store.get_bytes(key))
        except _BAD_ENTRY:
            return None

    def has_mapped(self, name: str) -> bool:
        """Whether named arrays are stored (:meth:`put_mapped`), without reading them."""
        return self.store.exists(self._mapped_key(name))

    def put_mapped(self, name: str, arrays: dict[str, np.ndarray]) -> None:
        """Store named arrays in the mapped layout (:mod:`.mapped_arrays`; written in
        place and renamed: a reader never sees half of it)."""
        with self.store.open_write(self._mapped_key(name)) as fh:
            write_arrays(arrays, fh)

    def stats(self) -> dict[str, int]:
        return {"hits": self.hits, "misses": self.misses}

    def __repr__(self) -> str:
        return f"BasisCache({self.store!r}, hits={self.hits}, misses={self.misses})"
