"""The mesh and line-up member types every part of Lineup passes around.

:class:`Mesh` is an immutable triangle mesh whose vertex order is fixed (the
correspondence between the meshes of a family); :class:`LineupMember` is one car of a
line-up. They live here, apart from reading and writing (:mod:`lineup.meshio`) and the
GLB writer (:mod:`lineup.gltf`), so that neither of those imports the other, and with
the per-mesh quantities several modules need (:func:`topology_id`, :func:`face_areas`,
:func:`vertex_normals`).
"""

from __future__ import annotations

import hashlib
import threading
import weakref
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import MeshError

if TYPE_CHECKING:  # trimesh costs ~0.8 s of imports (scipy.spatial, networkx): lazy
    import trimesh


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh with fixed vertex order.

    Attributes
    ----------
    vertices
        ``(n, 3)`` float64 positions.
    faces
        ``(m, 3)`` int64 vertex indices, counter-clockwise as read.
    name
        A human label (file stem by default).
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str = "mesh"
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        v = np.ascontiguousarray(self.vertices, dtype=np.float64)
        f = np.ascontiguousarray(self.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise MeshError(f"vertices must be an (n, 3) array, got shape {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise MeshError(f"faces must be an (m, 3) array of triangles, got shape {f.shape}")
        v.setflags(write=False)
        f.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @cached_property
    def topology_id(self) -> str:
        """Stable id of the connectivity: meshes with equal ids can be mixed."""
        return shared_topology_id(self.faces, self.n_vertices)

    @cached_property
    def geometry_hash(self) -> str:
        """Hash of connectivity *and* positions: the cache key of anything derived."""
        h = hashlib.sha256()
        h.update(self.topology_id.encode())
        # the array's own buffer: no bytes copy (37 MB per 1.56M-vertex member)
        h.update(np.ascontiguousarray(self.vertices, dtype="<f8").data)
        return h.hexdigest()[:32]

    @cached_property
    def normals(self) -> np.ndarray:
        """Unit area-weighted vertex normals as the glTF ``NORMAL`` accessor stores
        them (float32, read-only; :func:`lineup.normals.shared_vertex_normals`),
        computed once per mesh: a line-up's GLB and the member's own GLB read the same
        array, and :func:`lineup.normals.prime_normals` fills it for all the members
        of one connectivity in one pass."""
        from .normals import shared_vertex_normals

        return shared_vertex_normals([self.vertices], self.faces)[0]

    @cached_property
    def bounds(self) -> np.ndarray:
        """``(2, 3)`` array of the axis-aligned bounding box corners (computed once: a
        line-up's layout and its GLB's accessors read them several times; read-only)."""
        # column by column: min(axis=0) over (n, 3) rows is ~13x slower (64 ms against
        # 5 ms per 1.56M-vertex member, and a line-up's layout reads every member's)
        cols = [self.vertices[:, j] for j in range(self.vertices.shape[1])]
        b = np.array([[c.min() for c in cols], [c.max() for c in cols]],
                     dtype=self.vertices.dtype)
        b.setflags(write=False)
        return b

    @property
    def diagonal(self) -> float:
        """Length of the bounding-box diagonal (the scale all tolerances use)."""
        lo, hi = self.bounds
        return float(np.linalg.norm(hi - lo))

    def with_vertices(self, vertices: np.ndarray, name: str | None = None) -> Mesh:
        """Same connectivity, new positions."""
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.shape != self.vertices.shape:
            raise MeshError(
                f"new vertices have shape {vertices.shape}, expected {self.vertices.shape}"
            )
        out = Mesh(vertices, self.faces, name or self.name, dict(self.metadata))
        if "topology_id" in self.__dict__:
            # same face array: its hash (75 MB of faces at 1.6M vertices) carries over
            out.__dict__["topology_id"] = self.__dict__["topology_id"]
        if vertices is self.vertices:
            # the same positions (a rename): what was derived from them carries over
            for name in ("geometry_hash", "normals", "bounds"):
                if name in self.__dict__:
                    out.__dict__[name] = self.__dict__[name]
        return out

    def to_trimesh(self) -> trimesh.Trimesh:
        """A trimesh view that will not merge or reorder anything."""
        import trimesh  # lazy: a CLI run that reads plain OBJs never imports it

        return trimesh.Trimesh(
            vertices=np.array(self.vertices), faces=np.array(self.faces), process=False
        )


def topology_id(faces: np.ndarray, n_vertices: int) -> str:
    """Hash of the face array and the vertex count.

    Two meshes with the same id have identical triangle lists over the same number of
    vertices, which is exactly what eigenspace mixing needs.
    """
    h = hashlib.sha256()
    h.update(f"v{int(n_vertices)}:".encode())
    # the array's own buffer: no bytes copy (75 MB at 1.56M vertices)
    h.update(np.ascontiguousarray(faces, dtype="<i8").data)
    return "t" + h.hexdigest()[:20]


#: Topology ids of large face arrays, by the array's identity while it lives: a
#: family's meshes read from the store share one face array (lineup.store.decode_mesh),
#: so its 75 MB (1.56M vertices) are hashed once per line-up, not once per mesh.
_TOPOLOGY_IDS: dict[int, tuple[weakref.ReferenceType, int, str]] = {}
_TOPOLOGY_LOCK = threading.Lock()
#: Face arrays below this many bytes are hashed each time (nothing worth remembering).
SHARED_TOPOLOGY_MIN_BYTES = 1 << 20


def shared_topology_id(faces: np.ndarray, n_vertices: int) -> str:
    """:func:`topology_id`, remembered for the very array object ``faces`` (not for an
    equal copy: only the identity is looked up) as long as it lives. An entry is no
    more stale than each :class:`Mesh`'s own cached id of the same array."""
    if faces.nbytes < SHARED_TOPOLOGY_MIN_BYTES:
        return topology_id(faces, n_vertices)
    key = id(faces)
    with _TOPOLOGY_LOCK:
        entry = _TOPOLOGY_IDS.get(key)
    if entry is not None and entry[0]() is faces and entry[1] == n_vertices:
        return entry[2]
    tid = topology_id(faces, n_vertices)

    def forget(ref: weakref.ReferenceType) -> None:
        with _TOPOLOGY_LOCK:
            if _TOPOLOGY_IDS.get(key, (None,))[0] is ref:
                del _TOPOLOGY_IDS[key]

    with _TOPOLOGY_LOCK:
        _TOPOLOGY_IDS[key] = (weakref.ref(faces, forget), int(n_vertices), tid)
    return tid


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Triangle areas, ``0.5 * |(b - a) x (c - a)|``."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


#: Faces per block of :func:`vertex_normals` (its temporaries are ~6 MB each, whatever
#: the mesh size: the GLB writer calls it for every member of a 1.6M-vertex line-up).
NORMAL_BLOCK_FACES = 1 << 18


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals ``n_i = normalize(sum_{f ni i} (b - a) x (c - a))``.

    The cross product's length is twice the face area, so summing unnormalised face
    normals weights by area. Vertices with a zero sum (isolated or only degenerate
    faces) get ``+y`` so that the accessor is still unit length (validator rule).
    Faces are processed in blocks of ``NORMAL_BLOCK_FACES``, so the gathered corners
    and face normals never exist for the whole mesh at once.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    n = np.zeros_like(v)
    # the coordinates as three contiguous columns: a gather of one float64 per corner
    # from each is ~2x faster than of (n, 3) rows (the GLB writer runs this for every
    # member of a 1.56M-vertex line-up); the arithmetic is np.cross's, term for term,
    # so the normals are bit for bit what np.cross(b - a, c - a) gave
    xyz = [np.ascontiguousarray(v[:, j]) for j in range(3)]
    for s in range(0, f.shape[0], NORMAL_BLOCK_FACES):
        fb = f[s : s + NORMAL_BLOCK_FACES]
        fn = _face_normals(xyz, fb)
        # one bincount per axis over the block's three corners: ~30x faster than
        # np.add.at on 3M faces (ravel of C-order faces lists each face's corners in
        # turn, so each face normal is repeated three times to match)
        # Over the block's vertex range only: a block's faces mostly reference nearby
        # vertices, and a bincount of minlength nv per block (and per axis) was 9.6 of
        # the 15.7 s of a 1.56M-vertex line-up's GLB files.
        corners = fb.reshape(-1)
        lo = int(corners.min())
        corners = corners - lo
        span = int(corners.max()) + 1
        for j in range(3):
            n[lo : lo + span, j] += np.bincount(corners, weights=np.repeat(fn[j], 3),
                                                minlength=span)
    # in place: no (n, 3) temporaries besides the result
    length = np.sqrt(np.einsum("ij,ij->i", n, n))
    ok = length > 0
    np.divide(n, length[:, None], out=n, where=ok[:, None])
    n[~ok] = (0.0, 1.0, 0.0)
    return n


def _face_normals(xyz: list[np.ndarray], fb: np.ndarray) -> list[np.ndarray]:
    """``(b - a) x (c - a)`` of the faces ``fb`` as three component arrays, computed as
    ``np.cross`` computes it (``u1 w2 - u2 w1``, ...) from the coordinate columns."""
    i0, i1, i2 = (np.ascontiguousarray(fb[:, k]) for k in range(3))
    u = [c[i1] - c[i0] for c in xyz]  # b - a
    w = [c[i2] - c[i0] for c in xyz]  # c - a
    return [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]]


@dataclass
class LineupMember:
    """One car of a line-up.

    Attributes
    ----------
    name
        Node and mesh name in the GLB (e.g. the prototype name ``"sedan"``).
    mesh
        The stylized geometry.
    source_mesh
        The prototype it was made from (same vertex count); used for displacement
        colours and the ``max_displacement`` extra.
    extras
        JSON-able metadata put on the node and the mesh (method, weights, source ids).
    """

    name: str
    mesh: Mesh
    source_mesh: Mesh | None = None
    extras: dict[str, Any] = field(default_factory=dict)
