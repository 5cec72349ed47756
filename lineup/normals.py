"""Vertex normals as the GLB stores them, computed together for meshes of one connectivity.

A line-up's members share their prototypes' faces, and every member's GLB needs its
``NORMAL`` accessor (float32). :func:`shared_vertex_normals` computes the normals of
several vertex sets over one face array in a single pass over the faces: the
positions of all of them are stacked side by side, so each corner's gather fetches
one row of ``3k`` floats (one or two cache lines) instead of ``3k`` scattered ones, and
the face normals are added into their vertices by one sparse product per block of
faces (``N += A_b F_b``, ``A_b`` the block's vertex-face incidence). At 1.56M vertices
five members' normals took 1.2 s with the float64 per-member routine
(:func:`lineup.mesh.vertex_normals`) and take ~0.27 s here (``bench/normals.py``; the
corners gathered by ``np.take``, the workspace kept).

The pass's two large arrays (the stacked positions and the sums, ``n x 3k`` float32 each)
are kept between passes in a process (:class:`Workspace`): numpy asks for transparent
huge pages for large arrays, and on a machine whose memory has been through a line-up
and a store write the kernel must compact memory to find them on every fresh
allocation; measured at 1.56M vertices x 5 members, each pass right after a line-up
(``bench/normals.py``): fresh arrays 0.37-0.66 s (median 0.44), kept 0.27-0.48 s
(median 0.30).

The arithmetic is float32, which is what the accessor holds: against the float64
normals cast to float32 the difference is ~2e-6 per component at the median and at
most ~3e-3 (a 0.2 degree turn) where faces of very different size meet at a vertex
whose normals nearly cancel -- far below what a viewer's shading shows. Geometry
code (the fit) keeps the float64 routine.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, Protocol

import numpy as np

from .allocator import huge_page_buffer


class _Geometry(Protocol):
    """What :func:`prime_normals` reads of a :class:`lineup.mesh.Mesh` (named by
    shape, not imported: the mesh module calls this one)."""

    vertices: np.ndarray
    faces: np.ndarray
    __dict__: dict[str, Any]

    @property
    def n_vertices(self) -> int: ...

#: Meshes of fewer faces add their face normals with ``np.add.at`` (numpy only: a
#: command-line line-up of 6k-vertex cars never imports scipy, whose sparse package
#: costs ~0.14 s to import); larger ones with scipy's sparse product, ~4x faster at
#: 3.1M faces. The choice depends on the face count only, so a mesh's normals are the
#: same bits alone and with others.
SPARSE_MIN_FACES = 1 << 17

#: Faces per block: the block's gathered corners and face normals are
#: ``3 x block x 3k`` float32 (~2.4 MB each for five members), whatever the mesh size.
NORMAL_BLOCK_FACES = 1 << 16

#: Bytes of stacked positions (and of the normals being summed) per pass: the members
#: are taken in groups of at most this many ``n x 3`` float32 arrays (six at 1.56M
#: vertices), so the pass's own arrays stay within ~2 x this whatever the family size.
NORMAL_GROUP_BYTES = 128 << 20


def shared_vertex_normals(vertex_sets: Sequence[np.ndarray], faces: np.ndarray
                          ) -> list[np.ndarray]:
    """Unit area-weighted vertex normals of meshes that share ``faces``, float32.

    ``n_i = normalize(sum_{f ni i} (b - a) x (c - a))``: the cross product's length is
    twice the face area, so the plain sum weights by area (the rule of
    :func:`lineup.mesh.vertex_normals`). Vertices with a zero (or non-finite) sum get
    ``+y``, so that the accessor stays unit length (glTF validator rule).

    Args:
        vertex_sets: ``k`` arrays of shape ``(n, 3)`` (any float dtype), the positions
            of ``k`` meshes over the same faces.
        faces: ``(m, 3)`` vertex indices into each of them.

    Returns:
        ``k`` read-only ``(n, 3)`` float32 arrays, in the order given; each is the same
        to the last bit whether computed alone or with others (the sums run over the
        faces in the same order for every column).
    """
    sets = list(vertex_sets)
    if not sets:
        return []
    n = int(np.shape(sets[0])[0])
    f = np.asarray(faces)
    # int32 corners: half the index bytes of every gather; the product's indices too
    flat = np.ascontiguousarray(f, dtype=np.int32).reshape(-1) if n < 2**31 else None
    if flat is None:  # pragma: no cover - beyond int32 vertex ids
        raise ValueError("more than 2**31 vertices")
    corners = [flat[k::3] for k in range(3)]
    group = max(1, NORMAL_GROUP_BYTES // max(1, 12 * n))
    out: list[np.ndarray] = []
    for s in range(0, len(sets), group):
        out.extend(_normals_of_group(sets[s : s + group], n, corners, flat))
    return out


def _normals_of_group(sets: list[np.ndarray], n: int, corners: list[np.ndarray],
                      flat: np.ndarray) -> list[np.ndarray]:
    k = len(sets)
    for j, V in enumerate(sets):
        if np.shape(V) != (n, 3):
            raise ValueError(f"vertex set {j} has shape {np.shape(V)}, expected {(n, 3)}")
    with WORKSPACE.arrays(n, 3 * k) as (X, N):
        for j, V in enumerate(sets):  # member j's x, y, z in columns 3j .. 3j + 2
            X[:, 3 * j : 3 * j + 3] = V
        N.fill(0.0)
        return _summed_normals(X, N, n, k, corners, flat)


def _summed_normals(X: np.ndarray, N: np.ndarray, n: int, k: int,
                    corners: list[np.ndarray], flat: np.ndarray) -> list[np.ndarray]:
    """Sum the face normals of the stacked positions ``X`` into ``N`` (zero), then
    normalise into one new array per member (the members outlive the workspace)."""
    m = len(corners[0])
    add = _sparse_adder(n, k) if m >= SPARSE_MIN_FACES else None
    for s in range(0, m, NORMAL_BLOCK_FACES):
        e = min(m, s + NORMAL_BLOCK_FACES)
        idx = [c[s:e] for c in corners]
        fn = _face_normals(X, idx, k)
        if add is not None:
            add(N, fn, flat[3 * s : 3 * e])
        else:  # face by face, its corners in turn (as the sparse product adds): the
            # order does not depend on the blocks nor on the column
            np.add.at(N, flat[3 * s : 3 * e], np.repeat(fn, 3, axis=0))
    N3 = N.reshape(n, k, 3)
    length = np.sqrt(np.einsum("ikj,ikj->ik", N3, N3))
    # the (rare) zero / non-finite sums, found once: not a masked pass per member
    bad_rows, bad_cols = np.nonzero(~(np.isfinite(length) & (length > 0)))
    out = []
    for j in range(k):
        # divided straight into the member's own array: one pass, no in-place copy
        nj = np.empty((n, 3), np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):  # those rows are set below
            np.divide(N3[:, j], length[:, j, None], out=nj)
        nj[bad_rows[bad_cols == j]] = (0.0, 1.0, 0.0)
        nj.setflags(write=False)
        out.append(nj)
    return out


class Workspace:
    """The stacked positions and the sums of :func:`shared_vertex_normals`, kept
    between passes (see the module docstring: fresh huge pages cost a compaction).

    At most two float32 buffers of ``NORMAL_GROUP_BYTES`` (plus one group's row) stay
    allocated after a pass; a pass that finds them in use by another thread (the
    API's request threads) allocates its own for that pass instead of waiting.
    :meth:`release` frees them (a process that is done with large meshes).
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._buffers: list[np.ndarray] = []

    @contextmanager
    def arrays(self, rows: int, cols: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Two ``(rows, cols)`` float32 arrays (contents undefined) for one pass."""
        if not self._lock.acquire(blocking=False):  # another thread's pass: its own pair
            yield np.empty((rows, cols), np.float32), np.empty((rows, cols), np.float32)
            return
        try:
            size = rows * cols
            if len(self._buffers) != 2 or self._buffers[0].size < size:
                self._buffers = []  # the old pair goes before the new one is made
                # in huge pages whatever numpy does for its own arrays: the pass gathers
                # and scatters rows at random all over them (lineup.allocator)
                self._buffers = [np.frombuffer(huge_page_buffer(4 * size), np.float32)
                                 for _ in range(2)]
            a, b = (buf[:size].reshape(rows, cols) for buf in self._buffers)
            yield a, b
        finally:
            self._lock.release()

    @property
    def nbytes(self) -> int:
        """Bytes kept now."""
        return sum(b.nbytes for b in self._buffers)

    def release(self) -> None:
        """Free the kept buffers (the next pass allocates afresh)."""
        with self._lock:
            self._buffers = []


#: The process's workspace (one pass at a time uses it; see :class:`Workspace`).
WORKSPACE = Workspace()


def _sparse_adder(n: int, k: int) -> Callable[[np.ndarray, np.ndarray, np.ndarray], None]:
    """``N += A_b F_b`` for a block's face normals ``F_b`` (faces x 3k) and its corners
    ``cols`` (face q's are ``cols[3q : 3q + 3]``: the column q of the incidence ``A_b``,
    a CSC matrix with ones), in place by scipy's routine, else by the public product."""
    ones = np.ones(3 * NORMAL_BLOCK_FACES, np.float32)
    ptr = np.arange(0, 3 * NORMAL_BLOCK_FACES + 1, 3, dtype=np.int32)
    try:  # Y += A X for a CSC matrix, in place (what ``A @ X`` runs, without its new Y)
        from scipy.sparse._sparsetools import csc_matvecs
    except ImportError:  # a scipy without the private routine: one new (n, 3k) per block
        import scipy.sparse as sp

        def add(N: np.ndarray, fn: np.ndarray, cols: np.ndarray) -> None:
            q = len(fn)
            N += sp.csc_matrix((ones[: 3 * q], cols, ptr[: q + 1]), shape=(n, q)) @ fn

        return add

    def add_in_place(N: np.ndarray, fn: np.ndarray, cols: np.ndarray) -> None:
        q = len(fn)
        csc_matvecs(n, q, 3 * k, ptr[: q + 1], cols, ones[: 3 * q], fn.reshape(-1),
                    N.reshape(-1))

    return add_in_place


def _face_normals(X: np.ndarray, idx: list[np.ndarray], k: int) -> np.ndarray:
    """``(b - a) x (c - a)`` of one block of faces for each of the ``k`` stacked vertex
    sets, as ``(faces, 3k)``; the terms as ``np.cross`` forms them (``u1 w2 - u2 w1``...)."""
    # np.take, not X[i]: the same rows, 4.5x faster for (n, 15) float32 (measured:
    # 0.24 against 1.09 ms per block of 65536 corners; fancy indexing takes a slow path)
    a, b, c = (np.take(X, i, axis=0) for i in idx)  # one row of 3k floats per corner
    b -= a
    c -= a
    u, w = b.reshape(-1, k, 3), c.reshape(-1, k, 3)
    fn = np.empty_like(b)
    o = fn.reshape(-1, k, 3)
    np.multiply(u[..., 1], w[..., 2], out=o[..., 0])
    o[..., 0] -= u[..., 2] * w[..., 1]
    np.multiply(u[..., 2], w[..., 0], out=o[..., 1])
    o[..., 1] -= u[..., 0] * w[..., 2]
    np.multiply(u[..., 0], w[..., 1], out=o[..., 2])
    o[..., 2] -= u[..., 1] * w[..., 0]
    return fn


def prime_normals(meshes: Sequence[_Geometry]) -> None:
    """Compute :attr:`lineup.mesh.Mesh.normals` of every mesh that has none yet,
    together for the meshes that share one face array (a line-up's members): after
    this, each mesh's normals are what it alone would have computed (bit for bit), in
    one pass over the faces per connectivity."""
    groups: list[list[_Geometry]] = []
    for m in meshes:
        if "normals" in m.__dict__:
            continue
        for group in groups:
            if _same_faces(group[0], m):
                group.append(m)
                break
        else:
            groups.append([m])
    for group in groups:
        for m, nrm in zip(group, shared_vertex_normals([m.vertices for m in group],
                                                       group[0].faces), strict=True):
            m.__dict__["normals"] = nrm


def _same_faces(a: _Geometry, b: _Geometry) -> bool:
    """One connectivity: the same face array, else equal ones (a cached topology id
    that differs settles it without comparing ~75 MB of faces at 1.56M vertices)."""
    if a.faces is b.faces:
        return True
    if a.faces.shape != b.faces.shape or a.n_vertices != b.n_vertices:
        return False
    ta, tb = a.__dict__.get("topology_id"), b.__dict__.get("topology_id")
    if ta is not None and tb is not None:
        return bool(ta == tb)
    return bool(np.array_equal(a.faces, b.faces))
