"""Discrete Laplacians of triangle meshes: stiffness ``L`` and lumped mass ``M``.

Every operator here is returned in *generalized* form: a symmetric positive
semi-definite stiffness matrix ``L`` with zero row sums and a positive diagonal mass
``M``, so that the eigenproblem is ``L e = lambda M e`` and the paper's operators are
``M^-1 L``:

* cotangent (the paper's geometric Laplacian, Eq. 7, Pinkall & Polthier 1993):
  ``L_ij = -1/2 (cot a_ij + cot b_ij)``, ``L_ii = -sum_j L_ij``; mass ``|Omega_i|`` is
  the mixed Voronoi area of Meyer et al. 2003 (default) or the barycentric third of
  the incident triangle areas;
* combinatorial (the paper's Eq. 3, ``1 - D^-1 A``): stiffness ``D - A`` with mass
  ``D`` (vertex degrees), since ``(D - A) e = lambda D e  <=>  (1 - D^-1 A) e = lambda e``;
* robust: the intrinsic-Delaunay Laplacian of Sharp & Crane 2020
  (``robust_laplacian.mesh_laplacian``), for meshes with bad triangles.

Degenerate triangles (the clamp)
--------------------------------
For a triangle with area ``A`` and squared edge lengths ``l_i^2`` the cotangent of the
angle at corner ``i`` is ``cot_i = (l_j^2 + l_k^2 - l_i^2) / (4 A)``. As ``A -> 0`` (a
sliver or a collinear triangle) these entries explode. We floor the area used in
that formula::

    A_eff = max(A, (l_0^2 + l_1^2 + l_2^2) / (4 * COT_SUM_MAX))

which scales *all three* cotangents of the triangle by ``A / A_eff <= 1``. Because
``cot_0 cot_1 + cot_1 cot_2 + cot_2 cot_0 = 1`` for every real triangle, the scaled
element keeps that sum ``(A/A_eff)^2 >= 0``, i.e. its 3x3 element matrix stays
positive semi-definite: the clamped ``L`` is still symmetric PSD with zero row sums
and every entry is bounded by ``COT_SUM_MAX / 2`` per incident triangle. (Clamping
each cotangent separately to ``[-c, c]`` would *not* keep PSD-ness: a sliver with
angles ``(eps, eps, pi - 2 eps)`` would get an indefinite element.) The sum of the three
cotangents equals ``sum l^2 / (4A)`` and is >= sqrt(3), so the clamp only touches
triangles with a smallest angle below roughly ``1 / COT_SUM_MAX`` radians
(``COT_SUM_MAX = 1e6``: about 6e-5 degrees). Real meshes (the Umetani cars, bunny,
spot) never reach it, so on them we agree with libigl to rounding. Triangles with a
repeated vertex index have no edges of their own and are skipped. The mixed Voronoi
mass needs no clamp: degenerate triangles are obtuse and get the ``A/2, A/4, A/4``
split of Meyer et al., which tends to 0 with ``A``.

Unreferenced vertices
---------------------
Real files contain vertices no face uses (``stanford-bunny.obj`` has 1113). They get
mass 0 and an empty row/column in ``L``; :mod:`lineup.spectral.basis` solves on the
referenced subset only and the mixing code passes such vertices through unchanged.

Scale
-----
Cotangents are dimensionless, so ``L`` is unchanged when the mesh is scaled by ``s``
while ``M`` scales by ``s^2``: eigenvalues scale by ``1/s^2`` and M-orthonormal
eigenvectors by ``1/s`` (directions identical). The combinatorial operator does not
depend on positions at all.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from ..errors import MeshError

if TYPE_CHECKING:  # annotations only; scipy is imported where it is used
    import scipy.sparse as sp

LaplacianKind = Literal["cotangent", "combinatorial", "robust"]
MassKind = Literal["voronoi", "barycentric"]

#: Upper bound on the sum of a triangle's three cotangents (see the module docstring).
COT_SUM_MAX = 1e6

LAPLACIAN_KINDS: tuple[str, ...] = ("cotangent", "combinatorial", "robust")
MASS_KINDS: tuple[str, ...] = ("voronoi", "barycentric")


def _check(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise MeshError(f"vertices must be an (n, 3) array, got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or F.shape[0] == 0:
        raise MeshError(
            f"faces must be a non-empty (m, 3) array, got shape {F.shape}", code="no-faces"
        )
    if F.min() < 0 or F.max() >= V.shape[0]:
        raise MeshError("face indices out of range", code="face-index-out-of-range")
    if not np.isfinite(V).all():
        raise MeshError("vertices contain NaN or inf", code="non-finite-vertices")
    return V, F


def _proper_faces(F: np.ndarray) -> np.ndarray:
    """Faces without a repeated vertex index (those have no area and no own edges)."""
    ok = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])
    return F[ok]


def _triangle_geometry(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Squared edge lengths ``l2[:, i]`` (edge opposite corner i) and areas ``A``."""
    p0, p1, p2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e0, e1, e2 = p2 - p1, p0 - p2, p1 - p0  # edge i is opposite corner i
    l2 = np.stack([np.einsum("ij,ij->i", e, e) for e in (e0, e1, e2)], axis=1)
    area = 0.5 * np.linalg.norm(np.cross(e2, -e1), axis=1)
    return l2, area


def cotangents(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Clamped corner cotangents ``(m, 3)``: ``cot_i = (l_j^2 + l_k^2 - l_i^2) / (4 A_eff)``.

    ``A_eff`` is the area floored as described in the module docstring.
    """
    V, F = _check(V, F)
    l2, area = _triangle_geometry(V, F)
    floor = l2.sum(axis=1) / (4.0 * COT_SUM_MAX)
    a_eff = np.maximum(area, floor)
    num = l2.sum(axis=1, keepdims=True) - 2.0 * l2  # l_j^2 + l_k^2 - l_i^2
    with np.errstate(divide="ignore", invalid="ignore"):
        cot = num / (4.0 * a_eff[:, None])
    # all three vertices coincide: l2 == 0 and a_eff == 0; the triangle contributes nothing
    cot[~np.isfinite(cot)] = 0.0
    return cot


def cotangent_stiffness(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """Cotangent stiffness matrix (Pinkall & Polthier 1993; the paper's Eq. 7 numerator).

    ``L_ij = -1/2 (cot a_ij + cot b_ij)`` for an edge ``ij`` with opposite angles
    ``a_ij, b_ij`` (one of them for a boundary edge), ``L_ii = -sum_{j != i} L_ij``.
    Symmetric positive semi-definite, rows sum to 0; equals ``-igl.cotmatrix``.
    Degenerate triangles are clamped, see the module docstring.

    Returns
    -------
    scipy.sparse.csr_matrix
        ``(n, n)`` float64.
    """
    import scipy.sparse as sp  # lazy: a cached basis's line-up never needs scipy

    V, F = _check(V, F)
    n = V.shape[0]
    F = _proper_faces(F)
    cot = cotangents(V, F)
    # corner i's cotangent weights the opposite edge (j, k)
    rows, cols, vals = [], [], []
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        w = -0.5 * cot[:, i]
        rows += [F[:, j], F[:, k]]
        cols += [F[:, k], F[:, j]]
        vals += [w, w]
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    v = np.concatenate(vals)
    off = sp.coo_matrix((v, (r, c)), shape=(n, n)).tocsr()
    off.sum_duplicates()
    # the diagonal from the assembled off-diagonal rows: exact zero row sums
    diag = -np.asarray(off.sum(axis=1)).ravel()
    L = (off + sp.diags(diag)).tocsr()
    L.sort_indices()
    return L


def mass_matrix(V: np.ndarray, F: np.ndarray, kind: MassKind = "voronoi") -> np.ndarray:
    """Lumped (diagonal) mass ``|Omega_i|`` as an ``(n,)`` array.

    ``voronoi``: the mixed Voronoi area of Meyer et al. 2003 ("Discrete
    differential-geometry operators", Fig. 4): for a non-obtuse triangle corner ``i``
    gets ``1/8 (|ij|^2 cot k + |ik|^2 cot j)``; if the triangle is obtuse, the obtuse
    corner gets ``A/2`` and the others ``A/4``. Equals
    ``igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI)``.

    ``barycentric``: ``A/3`` to each corner.

    Unreferenced vertices get 0. The entries sum to the surface area in both cases.
    """
    V, F = _check(V, F)
    if kind not in MASS_KINDS:
        raise ValueError(f"unknown mass kind {kind!r}; use one of {MASS_KINDS}")
    n = V.shape[0]
    F = _proper_faces(F)
    l2, area = _triangle_geometry(V, F)
    if kind == "barycentric":
        corner = np.repeat(area[:, None] / 3.0, 3, axis=1)
    else:
        # angle at corner i is obtuse iff l_i^2 > l_j^2 + l_k^2
        num = l2.sum(axis=1, keepdims=True) - 2.0 * l2
        obtuse = num < 0
        any_obtuse = obtuse.any(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            cot = num / (4.0 * area[:, None])
        corner = np.empty_like(l2)
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            # edge ij is opposite k (length l2[:, k]), edge ik is opposite j
            corner[:, i] = 0.125 * (l2[:, k] * cot[:, k] + l2[:, j] * cot[:, j])
        split = np.where(obtuse, 0.5, 0.25) * area[:, None]
        corner = np.where(any_obtuse[:, None], split, corner)
        corner[~np.isfinite(corner)] = 0.0
    mass = np.zeros(n)
    np.add.at(mass, F.ravel(), corner.ravel())
    return mass


def adjacency(F: np.ndarray, n: int) -> sp.csr_matrix:
    """Binary symmetric vertex adjacency of the mesh edges (the paper's Eq. 4)."""
    import scipy.sparse as sp  # lazy: a cached basis's line-up never needs scipy

    F = _proper_faces(np.asarray(F, dtype=np.int64))
    e = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    r = np.concatenate([e[:, 0], e[:, 1]])
    c = np.concatenate([e[:, 1], e[:, 0]])
    A = sp.coo_matrix((np.ones(len(r)), (r, c)), shape=(n, n)).tocsr()
    A.data[:] = 1.0  # edges shared by two triangles were summed twice
    return A


def combinatorial_laplacian(
    F: np.ndarray,
    n: int,
    normalized: Literal["random-walk", "symmetric"] = "random-walk",
) -> sp.csr_matrix:
    """Graph Laplacian of the mesh connectivity.

    ``random-walk``: ``1 - D^-1 A`` (the paper's Eq. 3; not symmetric).
    ``symmetric``: ``1 - D^-1/2 A D^-1/2`` (same spectrum, symmetric).
    Isolated (unreferenced) vertices get an all-zero row.
    """
    import scipy.sparse as sp  # lazy: a cached basis's line-up never needs scipy

    A = adjacency(F, n)
    d = np.asarray(A.sum(axis=1)).ravel()
    present = d > 0
    inv = np.zeros(n)
    if normalized == "random-walk":
        inv[present] = 1.0 / d[present]
        return (sp.diags(present.astype(float)) - sp.diags(inv) @ A).tocsr()
    if normalized == "symmetric":
        inv[present] = 1.0 / np.sqrt(d[present])
        Dh = sp.diags(inv)
        return (sp.diags(present.astype(float)) - Dh @ A @ Dh).tocsr()
    raise ValueError(f"normalized must be 'random-walk' or 'symmetric', got {normalized!r}")


@dataclass(frozen=True, eq=False)
class Operator:
    """A Laplacian in generalized form: ``L e = lambda diag(mass) e``.

    Attributes
    ----------
    L
        ``(n, n)`` symmetric PSD csr stiffness, zero row sums.
    mass
        ``(n,)`` lumped mass; 0 exactly on unreferenced vertices.
    laplacian, mass_kind
        What was built (``mass_kind`` is ``"degree"`` for the combinatorial operator,
        ``"robust"`` for the intrinsic-Delaunay one).
    """

    L: sp.csr_matrix
    mass: np.ndarray
    laplacian: str
    mass_kind: str
    faces: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.mass.shape[0])

    @property
    def referenced(self) -> np.ndarray:
        """Boolean mask of the vertices that carry mass (are used by a face)."""
        return self.mass > 0

    def component_labels(self) -> np.ndarray:
        """Connected-component label per vertex, from the faces (edge weights can be 0)."""
        from scipy.sparse.csgraph import connected_components  # lazy: as scipy.sparse

        graph = adjacency(self.faces, self.n) if self.faces is not None else self.L
        return connected_components(graph, directed=False)[1]


def effective_mass_kind(laplacian: str, mass: str) -> str:
    """The mass actually used: the combinatorial operator always uses degrees."""
    if laplacian == "combinatorial":
        return "degree"
    if laplacian == "robust":
        return "robust"
    return mass


def _robust(V: np.ndarray, F: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    import robust_laplacian  # lazy: only for laplacian='robust'
    import scipy.sparse as sp  # lazy: a cached basis's line-up never needs scipy

    n = V.shape[0]
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    idx = np.flatnonzero(used)
    remap = -np.ones(n, dtype=np.int64)
    remap[idx] = np.arange(len(idx))
    Ls, Ms = robust_laplacian.mesh_laplacian(
        np.ascontiguousarray(V[idx]), np.ascontiguousarray(remap[F])
    )
    Ls = sp.coo_matrix(Ls)
    L = sp.coo_matrix((Ls.data, (idx[Ls.row], idx[Ls.col])), shape=(n, n)).tocsr()
    mass = np.zeros(n)
    mass[idx] = np.asarray(Ms.diagonal()).ravel()
    return L, mass


def operator(
    mesh: object,
    laplacian: LaplacianKind = "cotangent",
    mass: MassKind = "voronoi",
) -> Operator:
    """Build the generalized operator of ``mesh`` (a :class:`lineup.meshio.Mesh`).

    Parameters
    ----------
    laplacian
        ``cotangent`` (default, the paper's geometric Laplacian), ``combinatorial``
        (``1 - D^-1 A`` as ``(D - A, D)``) or ``robust`` (intrinsic Delaunay).
    mass
        ``voronoi`` (default) or ``barycentric``; ignored by the combinatorial and
        robust operators, which bring their own.
    """
    import scipy.sparse as sp  # lazy: a cached basis's line-up never needs scipy

    V = np.asarray(mesh.vertices, dtype=np.float64)  # type: ignore[attr-defined]
    F = np.asarray(mesh.faces, dtype=np.int64)  # type: ignore[attr-defined]
    V, F = _check(V, F)
    if laplacian == "cotangent":
        if mass not in MASS_KINDS:
            raise ValueError(f"unknown mass kind {mass!r}; use one of {MASS_KINDS}")
        return Operator(cotangent_stiffness(V, F), mass_matrix(V, F, mass), "cotangent", mass, F)
    if laplacian == "combinatorial":
        A = adjacency(F, V.shape[0])
        d = np.asarray(A.sum(axis=1)).ravel()
        L = (sp.diags(d) - A).tocsr()
        return Operator(L, d.astype(np.float64), "combinatorial", "degree", F)
    if laplacian == "robust":
        L, m = _robust(V, F)
        return Operator(L, m, "robust", "robust", F)
    raise ValueError(f"unknown laplacian {laplacian!r}; use one of {LAPLACIAN_KINDS}")
