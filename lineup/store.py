"""The artifact store: uploaded meshes, eigenbases and results behind one interface.

Keys are ``/``-separated relative paths (``meshes/<tenant>/<id>.npz``,
``bases/<key>.npy``, ``results/<job>/lineup.glb``). Two back ends:

* :class:`LocalStore` -- a directory; writes go to a temporary file first and are
  renamed into place, so a reader never sees half a file even with several worker
  processes on one machine.
* :class:`FsspecStore` -- any fsspec URL (``s3://bucket/prefix`` through s3fs for
  MinIO / S3, ``memory://`` in tests), for several machines.

Large values can be written in pieces (:meth:`ArtifactStore.open_write`), and a local
store names the file behind a key (:meth:`ArtifactStore.local_path`) so that cached
eigenbases are memory-mapped instead of read (:mod:`lineup.spectral.cache`).

:func:`open_store` picks one from a URL or path.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import re
import struct
import tempfile
import threading
import weakref
import zipfile
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from .mesh import Mesh
from .surface import Material, Surface, Texture, surface_of, with_surface

_KEY_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._\-]*(/[A-Za-z0-9][A-Za-z0-9._\-]*)*$")


def check_key(key: str) -> str:
    """Reject keys that could escape the store (``..``, absolute paths, odd characters)."""
    if not _KEY_RE.match(key) or ".." in key.split("/"):
        raise ValueError(f"invalid artifact key {key!r}")
    return key


class ArtifactStore(ABC):
    """Minimal blob store interface; all methods are safe to call from many processes."""

    @abstractmethod
    def put_bytes(self, key: str, data: bytes) -> None:
        """Store ``data`` under ``key`` atomically (replacing any old value)."""

    @abstractmethod
    def get_bytes(self, key: str) -> bytes:
        """Return the bytes under ``key``; raise :class:`KeyError` if absent."""

    def get_range(self, key: str, offset: int, length: int) -> bytes:
        """``length`` bytes of ``key`` from ``offset`` (fewer at its end); raise
        :class:`KeyError` if absent. This default reads the whole value; the local and
        fsspec stores read the range only (a member's GLB is assembled from ranges of
        its line-up's: :mod:`lineup.glb_parts`)."""
        return self.get_bytes(key)[offset : offset + length]

    @abstractmethod
    def exists(self, key: str) -> bool:
        """Whether ``key`` is present."""

    @abstractmethod
    def delete(self, key: str) -> None:
        """Remove ``key`` (no error if absent)."""

    @abstractmethod
    def list(self, prefix: str = "") -> Iterator[str]:
        """Keys under ``prefix``."""

    def age_seconds(self, key: str) -> float | None:
        """Seconds since ``key`` was last written (``None``: absent or unknown)."""
        return None

    @property
    def location(self) -> str | None:
        """Where another process opens this same store (:func:`open_store`), or ``None``
        when it cannot (an in-memory store, or one opened with options a URL does not
        carry): a parse child that stores an upload's blob itself needs it."""
        return None

    def local_path(self, key: str) -> Path | None:
        """The file that holds ``key`` on this machine, for memory-mapping; ``None``
        when the store is remote or ``key`` is absent.

        A caller may map the file (``np.memmap(..., mode="r")``) but must never write
        to it: values are replaced by rename, so a mapping keeps the old contents.
        """
        return None

    @contextlib.contextmanager
    def open_write(self, key: str) -> Iterator[BinaryIO]:
        """A binary file object whose contents become ``key`` when the block exits
        without an exception (nothing is stored otherwise), for writers that produce a
        large value in pieces (GLBs, bases) instead of one ``bytes``.

        This default buffers in memory and calls :meth:`put_bytes`; :class:`LocalStore`
        writes a temporary file in place and renames it.
        """
        buf = io.BytesIO()
        yield buf
        # getvalue() hands over the buffer itself (no copy) when nothing else holds it
        self.put_bytes(key, buf.getvalue())

    def delete_prefix(self, prefix: str) -> int:
        """Remove every key under ``prefix/`` (artifact expiry); returns the count."""
        keys = list(self.list(prefix.rstrip("/") + "/"))
        for k in keys:
            self.delete(k)
        return len(keys)

    def ping(self) -> bool:
        """Whether the store is reachable (for ``/readyz``)."""
        try:
            # any valid key will do: a round trip to the back end is what is checked
            self.exists("readyz-ping")
            return True
        except Exception:
            return False


class LocalStore(ArtifactStore):
    """A directory on local disk."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root).expanduser().resolve()
        self.root.mkdir(parents=True, exist_ok=True)

    @property
    def location(self) -> str | None:
        return str(self.root)

    def _path(self, key: str) -> Path:
        return self.root / check_key(key)

    def put_bytes(self, key: str, data: bytes) -> None:
        path = self._path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        # write-then-rename: rename is atomic on POSIX, so concurrent readers see the
        # old file or the new one, never a torn write
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @contextlib.contextmanager
    def open_write(self, key: str) -> Iterator[BinaryIO]:
        # the same write-then-rename as put_bytes, with the caller writing the pieces
        path = self._path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
        try:
            with os.fdopen(fd, "wb") as fh:
                yield fh
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    def get_bytes(self, key: str) -> bytes:
        try:
            return self._path(key).read_bytes()
        except FileNotFoundError:
            raise KeyError(key) from None

    def get_range(self, key: str, offset: int, length: int) -> bytes:
        try:
            with self._path(key).open("rb") as fh:
                fh.seek(offset)
                return fh.read(length)
        except FileNotFoundError:
            raise KeyError(key) from None

    def local_path(self, key: str) -> Path | None:
        path = self._path(key)
        return path if path.is_file() else None

    def exists(self, key: str) -> bool:
        return self._path(key).is_file()

    def delete(self, key: str) -> None:
        self._path(key).unlink(missing_ok=True)

    def list(self, prefix: str = "") -> Iterator[str]:
        base = self.root / prefix if prefix else self.root
        if not base.exists():
            return
        for p in sorted(base.rglob("*")):
            if p.is_file() and not p.name.startswith(".tmp-"):
                yield p.relative_to(self.root).as_posix()

    def age_seconds(self, key: str) -> float | None:
        import time

        try:
            return time.time() - self._path(key).stat().st_mtime
        except FileNotFoundError:
            return None

    def delete_prefix(self, prefix: str) -> int:
        n = super().delete_prefix(prefix)
        # empty directories left behind (results/<job>/members/)
        base = self.root / check_key(prefix.rstrip("/"))
        for d in sorted((p for p in base.rglob("*") if p.is_dir()), reverse=True):
            with contextlib.suppress(OSError):
                d.rmdir()
        with contextlib.suppress(OSError):
            base.rmdir()
        return n

    def ping(self) -> bool:
        return self.root.is_dir() and os.access(self.root, os.W_OK)

    def __repr__(self) -> str:
        return f"LocalStore({str(self.root)!r})"


class FsspecStore(ArtifactStore):
    """Any fsspec file system: ``s3://bucket/prefix`` (MinIO, S3), ``memory://x``."""

    def __init__(self, url: str, **storage_options: object) -> None:
        import fsspec  # lazy: only for remote stores

        self.url = url.rstrip("/")
        self.fs, self.base = fsspec.core.url_to_fs(self.url, **storage_options)
        self.base = self.base.rstrip("/")
        protocols = (self.fs.protocol,) if isinstance(self.fs.protocol, str) else \
            tuple(self.fs.protocol)
        # memory:// lives in this process only; options (credentials) are not in the URL
        self._shared = not storage_options and "memory" not in protocols

    @property
    def location(self) -> str | None:
        return self.url if self._shared else None

    def _path(self, key: str) -> str:
        return f"{self.base}/{check_key(key)}"

    def put_bytes(self, key: str, data: bytes) -> None:
        # object stores replace whole objects atomically on PUT
        self.fs.pipe_file(self._path(key), data)

    def get_bytes(self, key: str) -> bytes:
        try:
            return self.fs.cat_file(self._path(key))
        except FileNotFoundError:
            raise KeyError(key) from None

    def get_range(self, key: str, offset: int, length: int) -> bytes:
        try:  # a ranged GET on object stores
            return self.fs.cat_file(self._path(key), start=offset, end=offset + length)
        except FileNotFoundError:
            raise KeyError(key) from None

    def exists(self, key: str) -> bool:
        return bool(self.fs.exists(self._path(key)))

    def delete(self, key: str) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.fs.rm_file(self._path(key))

    def age_seconds(self, key: str) -> float | None:
        import time
        from datetime import datetime

        try:
            info = self.fs.info(self._path(key))
        except FileNotFoundError:
            return None
        when = info.get("mtime") or info.get("LastModified") or info.get("created")
        if isinstance(when, datetime):
            return time.time() - when.timestamp()
        return time.time() - float(when) if isinstance(when, int | float) else None

    def list(self, prefix: str = "") -> Iterator[str]:
        root = f"{self.base}/{prefix}".rstrip("/")
        try:
            found = self.fs.find(root)
        except FileNotFoundError:
            return
        for p in sorted(found):
            yield p[len(self.base) + 1 :]

    def __repr__(self) -> str:
        return f"FsspecStore({self.url!r})"


def default_data_dir() -> Path:
    """Per-user data directory: ``$XDG_CACHE_HOME/lineup`` or ``~/.cache/lineup``."""
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "lineup"


def open_store(location: str | Path | None = None) -> ArtifactStore:
    """Open a store from a URL (``s3://``, ``memory://``, ``file://``) or a directory.

    ``None`` means ``$LINEUP_CACHE_DIR`` or :func:`default_data_dir`.
    """
    if location is None:
        location = os.environ.get("LINEUP_CACHE_DIR") or default_data_dir()
    loc = str(location)
    if loc.startswith("file://"):
        return LocalStore(loc[len("file://") :])
    if "://" in loc:
        return FsspecStore(loc)
    return LocalStore(loc)


# ----------------------------------------------------------------- mesh blobs


def mesh_key(geometry_hash: str) -> str:
    """Store key of a parsed mesh; content-addressed, so equal meshes share one blob."""
    return f"meshes/{check_key(geometry_hash)}.npz"


#: the blob layout :func:`put_mesh` writes (readers take every older one too)
MESH_BLOB_VERSION = 2


def encode_mesh(mesh: Mesh) -> bytes:
    """The compact, lossless blob of a mesh (an ``.npz``, layout 2).

    Exact on the way back (:func:`decode_mesh` gives the same float64 vertices, in the
    same order, and the same faces), smaller than the decoded arrays:

    * ``vertices``: float32 when every coordinate is a float32 exactly (meshes read
      from glTF, STL and most binary PLY), else float64 with its bytes regrouped by
      significance (``vertex_planes``: the sign/exponent bytes of all coordinates, then
      the next ones...), which deflates far better than interleaved doubles;
    * ``faces``: int32 differences of the flattened corner list (neighbouring corners
      are near each other, and an instanced scene repeats one pattern), summed back in
      int64;
    * every member deflated at level 1 (fast: ~2 s for 1.8M vertices);
    * with a :class:`~lineup.surface.Surface`: ``uv`` (float32 per corner),
      ``face_material`` / ``face_part``, ``surface`` (the materials and parts as JSON) and
      ``texture<i>`` (each texture's bytes as they came).

    Layout 1 (``np.savez``, float64 + int64, uncompressed) stored a 313 KB GLB that
    instances one car 300 times as 131 MB; see docs/api.md (storage quotas) for sizes.
    """
    V = np.ascontiguousarray(mesh.vertices, dtype="<f8")  # the planes are little-endian
    v32 = V.astype(np.float32)
    members: dict[str, np.ndarray] = {
        "version": np.array(MESH_BLOB_VERSION), "name": np.array(mesh.name),
        "vertex_shape": np.array(V.shape),
    }
    if np.array_equal(v32.astype(np.float64), V):
        members["vertices32"] = v32
    else:
        members["vertex_planes"] = np.ascontiguousarray(
            V.reshape(-1).view(np.uint8).reshape(-1, 8).T)
    flat = np.asarray(mesh.faces, dtype=np.int64).reshape(-1)
    deltas = np.diff(flat, prepend=np.int64(0))
    i32 = np.iinfo(np.int32)
    fits = not deltas.size or (deltas.min() >= i32.min and deltas.max() <= i32.max)
    members["face_deltas"] = deltas.astype(np.int32) if fits else deltas
    members["face_shape"] = np.array(np.shape(mesh.faces))
    members.update(_surface_arrays(surface_of(mesh)))  # what it wears, when it does
    if mesh.metadata.get("bodies"):  # an assembly's bodies, as runs (put_mesh)
        members["bodies"] = np.array(json.dumps(mesh.metadata["bodies"]))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for name, arr in members.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, arr, allow_pickle=False)
    return buf.getvalue()


def decode_mesh(data: bytes) -> Mesh:
    """The mesh of a blob of any layout :func:`put_mesh` ever wrote."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        if "face_deltas" not in z.files:  # layout 1
            return Mesh(z["vertices"], z["faces"], str(z["name"]))
        shape = tuple(int(n) for n in z["vertex_shape"])
        if "vertices32" in z.files:
            V = z["vertices32"].astype(np.float64)
        else:
            V = np.ascontiguousarray(z["vertex_planes"].T).view("<f8").reshape(shape)
        face_shape = tuple(int(n) for n in z["face_shape"])
        F = _shared_faces(data, face_shape, lambda: np.cumsum(
            z["face_deltas"], dtype=np.int64).reshape(face_shape))
        meta = {"bodies": json.loads(str(z["bodies"]))} if "bodies" in z.files else {}
        mesh = Mesh(V.reshape(shape), F, str(z["name"]), meta)
        if "surface" in z.files:
            mesh = with_surface(mesh, _surface_from(z, mesh.n_faces))
        return mesh


#: Decoded face arrays by the digest of their compressed bytes, held weakly: while a
#: mesh of that connectivity is alive (a line-up's six meshes of one family), another
#: decode of the same faces returns the same array -- decoded once, one copy in memory.
_FACES: weakref.WeakValueDictionary[tuple[bytes, tuple[int, ...]], np.ndarray] = (
    weakref.WeakValueDictionary())
_FACES_LOCK = threading.Lock()


def _raw_member(data: bytes, name: str) -> bytes | None:
    """The stored (compressed) bytes of one member of a zip blob, without inflating."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            info = zf.getinfo(name)
        at = info.header_offset
        if data[at : at + 4] != b"PK\x03\x04":
            return None
        n_name, n_extra = struct.unpack("<HH", data[at + 26 : at + 30])
        start = at + 30 + n_name + n_extra
        return data[start : start + info.compress_size]
    except (KeyError, ValueError, zipfile.BadZipFile, struct.error):
        return None


def _shared_faces(data: bytes, shape: tuple[int, ...], decode: Callable[[], np.ndarray]
                  ) -> np.ndarray:
    """The faces of a layout-2 blob: the array decoded earlier from the same compressed
    bytes (equal bytes, equal faces: exact), else ``decode()`` -- read-only either way.

    The inflate and the prefix sum of a 1.56M-vertex mesh's face deltas took ~1.7 s of
    its 1.9 s decode; a line-up reads six meshes of one connectivity."""
    raw = _raw_member(data, "face_deltas.npy")
    key = (hashlib.blake2b(raw, digest_size=32).digest(), shape) if raw is not None else None
    if key is not None:
        with _FACES_LOCK:
            hit = _FACES.get(key)
        if hit is not None:
            return hit
    F = decode()
    F.setflags(write=False)
    if key is not None:
        with _FACES_LOCK:
            _FACES[key] = F
    return F


def put_mesh(store: ArtifactStore, mesh: Mesh) -> str:
    """Store the parsed mesh (exact: :func:`encode_mesh`) and return its key.

    What it wears (:mod:`lineup.surface`) is stored with it (:func:`encode_mesh`), and
    so is an assembly's ``metadata["bodies"]`` (the body of every face, as runs: a glTF
    scene's nodes, a STEP file's solids), so that a fit of the stored mesh reports what
    it set aside per body (:mod:`lineup.fit.outer`). The key is the geometry's, so the
    first upload of a geometry decides what it wears and its bodies.
    """
    key = mesh_key(mesh.geometry_hash)
    if not store.exists(key):
        store.put_bytes(key, encode_mesh(mesh))
    return key


def _map_npz_member(path: Path, zf: zipfile.ZipFile, name: str) -> np.ndarray:
    """A read-only ``np.memmap`` of one stored (uncompressed) ``.npy`` member of an
    ``.npz``; ``ValueError`` when it cannot be mapped (compressed, Fortran order)."""
    info = zf.getinfo(name)
    if info.compress_type != zipfile.ZIP_STORED:
        raise ValueError(f"{name} is compressed")
    with open(path, "rb") as fh:
        fh.seek(info.header_offset)
        local = fh.read(30)
        if local[:4] != b"PK\x03\x04":
            raise ValueError("not a zip local header")
        n_name, n_extra = struct.unpack("<HH", local[26:30])
        start = info.header_offset + 30 + n_name + n_extra
        fh.seek(start)
        version = np.lib.format.read_magic(fh)
        read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                       else np.lib.format.read_array_header_2_0)
        shape, fortran, dtype = read_header(fh)
        offset = fh.tell()
    if fortran or dtype.hasobject:
        raise ValueError(f"{name} cannot be mapped")
    if int(np.prod(shape)) == 0:
        return np.zeros(shape, dtype)
    return np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape)


def map_mesh(path: str | Path) -> Mesh:
    """A layout-1 mesh file (uncompressed float64 / int64 ``.npz``) with its vertices
    and faces memory-mapped read-only (no bytes read until used; the pages are the
    kernel's page cache, shared by every process that maps the same mesh).
    ``ValueError`` / ``OSError`` / ``KeyError`` when the file cannot be mapped -- a
    compact layout-2 blob (:func:`encode_mesh`: deflated, face deltas) never can."""
    path = Path(path)
    with zipfile.ZipFile(path) as zf:
        V = _map_npz_member(path, zf, "vertices.npy")
        F = _map_npz_member(path, zf, "faces.npy")
        name = str(np.load(io.BytesIO(zf.read("name.npy")), allow_pickle=False))
    if V.dtype != np.float64 or F.dtype != np.int64:
        raise ValueError("stored mesh of other dtypes: decoded instead")
    return Mesh(V, F, name)


def get_mesh(store: ArtifactStore, key: str, *, mmap: bool = True) -> Mesh:
    """Load a mesh stored by :func:`put_mesh`; raises :class:`KeyError` if absent.

    A layout-1 blob in a local store is memory-mapped (:func:`map_mesh`), any other
    is decoded (:func:`decode_mesh`; ``mmap=False`` decodes a layout-1 blob too).
    """
    path = store.local_path(key) if mmap else None
    if path is not None:
        with contextlib.suppress(ValueError, OSError, KeyError, zipfile.BadZipFile):
            return map_mesh(path)
    return decode_mesh(store.get_bytes(key))


def _surface_arrays(surf: Surface | None) -> dict[str, np.ndarray]:
    if surf is None:
        return {}
    mats = []
    out: dict[str, np.ndarray] = {}
    for i, m in enumerate(surf.materials):
        doc = {"name": m.name, "base_color": list(m.base_color), "metallic": m.metallic,
               "roughness": m.roughness, "double_sided": m.double_sided, "source": m.source}
        if m.texture is not None:
            doc["texture"] = {"mime": m.texture.mime, "name": m.texture.name}
            out[f"texture{i}"] = np.frombuffer(m.texture.data, np.uint8)
        mats.append(doc)
    out["surface"] = np.array(json.dumps({"materials": mats, "parts": list(surf.parts)}))
    for name in ("uv", "face_material", "face_part"):
        if getattr(surf, name) is not None:
            out[name] = getattr(surf, name)
    return out


def _surface_from(z: Any, n_faces: int) -> Surface:
    doc = json.loads(str(z["surface"]))
    mats = []
    for i, m in enumerate(doc["materials"]):
        tex = m.pop("texture", None)
        texture = (Texture(z[f"texture{i}"].tobytes(), tex["mime"], tex["name"])
                   if tex is not None else None)
        mats.append(Material(**{**m, "base_color": tuple(m["base_color"])}, texture=texture))
    get = {k: (z[k] if k in z.files else None) for k in ("uv", "face_material", "face_part")}
    return Surface(n_faces, get["uv"], tuple(mats), get["face_material"], tuple(doc["parts"]),
                   get["face_part"])
