"""Whether a mesh can be used, what is wrong with it if not, and what it looks like.

:func:`validate` rejects what would make a Laplacian meaningless; every rejection of
:mod:`lineup.meshio` is a :class:`~lineup.errors.MeshError` whose ``code`` says what is
wrong (these codes are the API's problem types, so they never change):

``no-faces``            the file has no triangles
``face-index-out-of-range``  a face refers to a vertex that does not exist
``non-finite-vertices`` NaN or inf coordinates
``coordinates-out-of-range``  a coordinate beyond ``MeshLimits.max_coordinate`` (1e6)
``degenerate-faces``    the mesh has zero extent, or no face with area is left once
                        the repair (:mod:`lineup.meshio.repair`) dropped the zero-area,
                        sliver and duplicate ones; with ``validate(as_is=True)`` also:
                        more than ``degenerate_tolerance`` (default 0.1 %) of the faces
                        have zero area (area <= 1e-14 * bbox_diagonal**2, or a repeated
                        vertex index)
``duplicate-faces``     only with ``validate(as_is=True)``: more than
                        ``degenerate_tolerance`` of the faces repeat another face's
                        vertex set

Zero-area, sliver and duplicate faces are *repairable*: :func:`validate` does not refuse
them (the repair drops them where a mesh is repaired, and reports them where its vertex
order must be kept). ``as_is=True`` keeps the old refusal for a caller that uses a mesh
exactly as read and wants no more than a few such faces.
``mesh-too-large``      more vertices/faces than the configured cap (HTTP 413)
``unparseable-mesh``    not a mesh file of that type: random or truncated bytes, a
                        GLB whose header length disagrees with the file, binary data
                        in a text format (any NUL or > 1 % control bytes), an STL
                        whose triangle count does not fit the file
``external-reference``  a glTF names a buffer or image by URI: never resolved against
                        the disk or the network (embed it: .glb or ``data:`` URIs)
``gltf-too-deep``       glTF JSON nested deeper than 64 levels
``unsupported-gltf-feature``  Draco / meshopt compression, quantized positions: named
                        in the message (sparse accessors and accessors without a buffer
                        view are read, see :mod:`lineup.meshio.formats.gltf`)
``mesh-too-complex``    a parse isolated in a child (``MeshLimits.isolate_above_bytes``)
                        needed more memory or time than allowed
``unsupported-format``  an extension we do not read or write
``cad-*``               STEP / IGES (``.step .stp .iges .igs``, also recognised by
                        content under another name): see :mod:`lineup.cad`
``no-vertices``, ``not-found``  an empty vertex list; a path that does not exist

:func:`report` summarises the topology users see on upload (components, boundary and
non-manifold edges, watertightness).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MeshError
from ..mesh import Mesh, face_areas
from .limits import DEFAULT_LIMITS, MeshLimits, check_size

#: Relative area (area / bbox_diagonal**2) below which a triangle counts as degenerate.
ZERO_AREA_RELATIVE = 1e-14


def validate(
    vertices: np.ndarray,
    faces: np.ndarray,
    limits: MeshLimits = DEFAULT_LIMITS,
    *,
    as_is: bool = False,
) -> None:
    """Raise :class:`MeshError` if the mesh cannot be used (codes: the module docstring).

    The checks run cheapest first: shapes and sizes, face indices, coordinates, the
    extent; with ``as_is`` then the per-face ones (degenerate, duplicated) that cost a
    pass over the faces each -- without it those are left to the repair, which drops
    or reports them.
    """
    v = np.asarray(vertices)
    f = np.asarray(faces)
    check_structure(v, f, limits)
    check_coordinates(v, limits)
    check_extent(v)
    if not as_is:
        return
    allowed = int(np.floor(limits.degenerate_tolerance * f.shape[0]))
    check_degenerate_faces(v, f, allowed, limits.degenerate_tolerance)
    check_duplicate_faces(f, allowed)


def check_structure(v: np.ndarray, f: np.ndarray, limits: MeshLimits = DEFAULT_LIMITS) -> None:
    """Vertices ``(n, 3)``, triangles ``(m, 3)`` of integer indices into them, within the
    caps (``no-vertices``, ``no-faces``, ``mesh-too-large``, ``face-index-out-of-range``)."""
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
        raise MeshError("the mesh has no vertices", code="no-vertices")
    if f.size == 0:
        raise MeshError("the mesh has no faces", code="no-faces")
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(f"faces must be triangles, got shape {f.shape}", code="no-faces")
    check_size(int(v.shape[0]), int(f.shape[0]), limits)
    if not np.issubdtype(f.dtype, np.integer):
        raise MeshError("face indices must be integers", code="face-index-out-of-range")
    lo, hi = int(f.min()), int(f.max())
    if lo < 0 or hi >= v.shape[0]:
        raise MeshError(
            f"face indices must be in [0, {v.shape[0] - 1}]; found {lo if lo < 0 else hi}",
            code="face-index-out-of-range",
        )


def check_coordinates(v: np.ndarray, limits: MeshLimits = DEFAULT_LIMITS) -> None:
    """Finite coordinates no larger than ``limits.max_coordinate``
    (``non-finite-vertices``, ``coordinates-out-of-range``)."""
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise MeshError(
            f"{int(bad.sum())} vertices have NaN or infinite coordinates (first: vertex {first})",
            code="non-finite-vertices",
        )
    big = float(np.abs(v).max())
    if big > limits.max_coordinate:
        raise MeshError(
            f"a vertex coordinate has magnitude {big:.3g}; the limit is "
            f"{limits.max_coordinate:g} (rescale the model, e.g. to metres)",
            code="coordinates-out-of-range", limit=limits.max_coordinate,
        )


def check_extent(v: np.ndarray) -> None:
    """Not every vertex in one point (``degenerate-faces``: no repair gives it a surface)."""
    if float(np.ptp(v, axis=0).max()) == 0.0:
        raise MeshError("all vertices coincide: the mesh has zero extent (no surface to "
                        "use; check the export's units and precision)",
                        code="degenerate-faces")


def check_degenerate_faces(v: np.ndarray, f: np.ndarray, allowed: int, tolerance: float
                           ) -> None:
    """At most ``allowed`` faces of zero area (relative to the bounding box, see
    :data:`ZERO_AREA_RELATIVE`) or with a repeated vertex (``degenerate-faces``);
    ``tolerance`` is the fraction ``allowed`` came from, for the message."""
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    if diag == 0.0:
        raise MeshError("all vertices coincide: the mesh has zero extent", code="degenerate-faces")
    areas = face_areas(v, f)
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    degenerate = repeated | (areas <= ZERO_AREA_RELATIVE * diag * diag)
    n_deg = int(degenerate.sum())
    if n_deg > allowed:
        raise MeshError(
            f"{n_deg} of {f.shape[0]} faces are degenerate (zero area or a repeated vertex); "
            f"at most {allowed} ({tolerance:.2%}) are tolerated",
            code="degenerate-faces",
            count=n_deg,
        )


def check_duplicate_faces(f: np.ndarray, allowed: int) -> None:
    """At most ``allowed`` faces repeating another face's vertex set (``duplicate-faces``)."""
    # duplicates = rows equal to their predecessor in lexicographic order (a lexsort of
    # three int columns: ~4x faster than np.unique(axis=0)'s void-row sort)
    sorted_f = np.sort(f, axis=1)
    rows = sorted_f[np.lexsort(sorted_f.T[::-1])]
    n_dup = int(np.all(rows[1:] == rows[:-1], axis=1).sum())
    if n_dup > allowed:
        raise MeshError(
            f"{n_dup} faces duplicate another face; at most {allowed} are tolerated",
            code="duplicate-faces",
            count=n_dup,
        )


@dataclass(frozen=True)
class MeshReport:
    """Facts about a mesh that users see on upload."""

    n_vertices: int
    n_faces: int
    topology_id: str
    bounds: list[list[float]]
    watertight: bool
    components: int
    boundary_edges: int
    non_manifold_edges: int
    unreferenced_vertices: int


def edge_counts(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges ``(e, 2)`` (rows sorted, in lexicographic order) and how
    many faces hold each. One int64 key per edge (``lo * n + hi`` < 2^63 for any n
    below 3e9): ``np.unique`` of a 1-D key is ~10x faster than of ``(e, 2)`` rows
    (2.1 s -> 0.2 s for the 2.3M edges of a 389k-vertex upload)."""
    F = np.asarray(faces, dtype=np.int64)
    a, b = F.ravel(), F[:, [1, 2, 0]].ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    base = np.int64(hi.max() + 1 if hi.size else 1)
    keys, counts = np.unique(lo * base + hi, return_counts=True)
    return np.stack([keys // base, keys % base], axis=1), counts


def report(mesh: Mesh) -> MeshReport:
    """Summarise topology: components, boundary / non-manifold edges, watertightness."""
    import scipy.sparse as sp  # lazy: scipy.sparse, only for reports
    from scipy.sparse.csgraph import connected_components  # lazy: scipy.sparse, only for reports

    edges, counts = edge_counts(mesh.faces)
    used = np.zeros(mesh.n_vertices, dtype=bool)
    used[mesh.faces.ravel()] = True
    n = mesh.n_vertices
    adj = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    n_comp, labels = connected_components(adj, directed=False)
    # isolated (unreferenced) vertices are their own components; do not count them
    components = len(np.unique(labels[used]))
    boundary = int((counts == 1).sum())
    non_manifold = int((counts > 2).sum())
    return MeshReport(
        n_vertices=n,
        n_faces=mesh.n_faces,
        topology_id=mesh.topology_id,
        bounds=mesh.bounds.tolist(),
        watertight=boundary == 0 and non_manifold == 0,
        components=int(components),
        boundary_edges=boundary,
        non_manifold_edges=non_manifold,
        unreferenced_vertices=int((~used).sum()),
    )
