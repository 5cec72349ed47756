"""The stylization loss of the neural mesh style paper, term by term.

``Loss(C, S, M) = Lc(C, M) + lambda_s Ls(S, M) + lambda_r Lr(M)``           (Eq. 1)

``Lc = sum_l |F_l(C) - F_l(M)|^2``  over content layers (spatial features)  (Eq. 2)
``G(F) = F^T F``  (channels x channels; F is faces x channels)
``Ls = sum_l |G(F_l(S)) - G(F_l(M))|^2``  over style layers                 (Eq. 3)
``Lr = lambda_e Ledge + lambda_n Lnormal + lambda_l Llaplacian``            (Eq. 4)
``Ledge = 1/ne sum_{(v, v') in E} |v - v'|^2``                               (Eq. 5)
``Lnormal = 1/np sum_{adjacent faces (f, g)} 1 - cos(n_f, n_g)``             (Eq. 6)
``Llaplacian = 1/nv sum_i |(L V)_i|``, ``L = I - D^-1 A`` (uniform Laplacian) (Eq. 7)

Choices the paper leaves open, made explicit here: Eq. 5 uses the *squared* edge
length (the form of the regularizer the paper cites, and the one that is smooth);
Eq. 6 runs over pairs of faces sharing an edge (``np`` of them; a boundary edge has
none, a non-manifold edge with ``k`` faces contributes all ``k(k-1)/2`` pairs).

Eq. 7 is printed as ``|L V|_1``. The paper's weights ``lambda_e = 1, lambda_n = 0.01,
lambda_l = 0.1`` are exactly those of PyTorch3D's mesh-deformation recipe
(``mesh_edge_loss``, ``mesh_normal_consistency``, ``mesh_laplacian_smoothing``), whose
Laplacian term is the 1-norm over vertices of the Laplacian-coordinate lengths
*averaged* over the vertices, ``1/nv sum_i |(L V)_i|_2``; that is what we compute.
The un-averaged entry-wise sum would be ~3 nv times larger (measured on Spot at 2000
faces: 38 instead of 0.026) and would dominate every other regularizer term.

The paper samples content and style to the same face count, so the unnormalised
Gram matrices are comparable. We allow different counts by caching the style Gram
per face, ``G(F_S) / m_S``, and scaling it by the generated mesh's ``m_M``: equal to
the paper's formula whenever ``m_S = m_M``. ``StylizeParams.gram_norm="faces"``
compares per-face Grams instead (``Ls / m^2``), which makes ``lambda_s`` independent
of the face count (see ``docs/neural.md`` for why that matters with our network).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


def content_loss(f_content: torch.Tensor, f_generated: torch.Tensor) -> torch.Tensor:
    """Squared Frobenius distance of two ``(C, m)`` feature maps (Eq. 2)."""
    return ((f_content - f_generated) ** 2).sum()


def gram(features: torch.Tensor) -> torch.Tensor:
    """``G = F^T F`` for ``(C, m)`` features given channels first: ``F F^T`` (C x C)."""
    return features @ features.T


def style_loss(g_style: torch.Tensor, g_generated: torch.Tensor) -> torch.Tensor:
    """Squared Frobenius distance of two Gram matrices (Eq. 3)."""
    return ((g_style - g_generated) ** 2).sum()


@dataclass(frozen=True)
class Topology:
    """Connectivity the regularizers need, computed once per mesh.

    Attributes
    ----------
    edges
        ``(ne, 2)`` unique undirected edges.
    face_pairs
        ``(np, 2)`` pairs of faces sharing an edge.
    laplacian
        Sparse ``(n, n)`` uniform Laplacian ``I - D^-1 A`` (float32 COO tensor).
    """

    edges: torch.Tensor
    face_pairs: torch.Tensor
    laplacian: torch.Tensor

    def to(self, device: torch.device | str) -> Topology:
        return Topology(self.edges.to(device), self.face_pairs.to(device),
                        self.laplacian.to(device))


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """``(ne, 2)`` sorted unique undirected edges of a triangle list."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    return np.unique(e, axis=0)


def adjacent_face_pairs(faces: np.ndarray) -> np.ndarray:
    """All pairs ``(f, g)``, ``f < g``, of faces that share an edge."""
    f = np.asarray(faces, dtype=np.int64)
    m = f.shape[0]
    e = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    face_of = np.repeat(np.arange(m), 3)
    _, inv, counts = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    order = np.argsort(inv, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts)])
    pairs = []
    # manifold edges (count 2) vectorised; the rare non-manifold ones in a loop
    two = np.flatnonzero(counts == 2)
    if two.size:
        a = face_of[order[starts[two]]]
        b = face_of[order[starts[two] + 1]]
        pairs.append(np.stack([np.minimum(a, b), np.maximum(a, b)], 1))
    for g in np.flatnonzero(counts > 2):
        fs = face_of[order[starts[g] : starts[g + 1]]]
        pairs.append(np.array([(min(x, y), max(x, y)) for i, x in enumerate(fs)
                               for y in fs[i + 1 :]], dtype=np.int64))
    if not pairs:
        return np.zeros((0, 2), dtype=np.int64)
    out = np.concatenate(pairs)
    return out[out[:, 0] != out[:, 1]]


def uniform_laplacian(edges: np.ndarray, n: int) -> torch.Tensor:
    """Sparse ``I - D^-1 A`` from the undirected edge list (isolated vertices: 0 row)."""
    i = np.concatenate([edges[:, 0], edges[:, 1]])
    j = np.concatenate([edges[:, 1], edges[:, 0]])
    deg = np.bincount(i, minlength=n).astype(np.float64)
    inv = np.where(deg > 0, 1.0 / np.maximum(deg, 1), 0.0)
    diag = np.arange(n)
    rows = np.concatenate([diag, i])
    cols = np.concatenate([diag, j])
    vals = np.concatenate([(deg > 0).astype(np.float64), -inv[i]])
    idx = torch.from_numpy(np.stack([rows, cols]))
    return torch.sparse_coo_tensor(
        idx, torch.from_numpy(vals).float(), (n, n), check_invariants=True
    ).coalesce()


def topology(faces: np.ndarray, n_vertices: int) -> Topology:
    """Edges, adjacent face pairs and the uniform Laplacian of a mesh."""
    e = unique_edges(faces)
    return Topology(
        torch.from_numpy(e),
        torch.from_numpy(adjacent_face_pairs(faces)),
        uniform_laplacian(e, n_vertices),
    )


def edge_loss(V: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
    """Mean squared edge length (Eq. 5)."""
    d = V[edges[:, 0]] - V[edges[:, 1]]
    return (d * d).sum(dim=1).mean()


def normal_consistency(normals: torch.Tensor, face_pairs: torch.Tensor) -> torch.Tensor:
    """Mean of ``1 - cos`` between the unit normals of adjacent faces (Eq. 6)."""
    if face_pairs.shape[0] == 0:
        return normals.sum() * 0.0
    cos = (normals[face_pairs[:, 0]] * normals[face_pairs[:, 1]]).sum(dim=1)
    return (1.0 - cos).mean()


def laplacian_loss(V: torch.Tensor, L: torch.Tensor) -> torch.Tensor:
    """Mean length of the uniform Laplacian coordinates, ``1/nv sum_i |(L V)_i|`` (Eq. 7)."""
    d = torch.sparse.mm(L, V)
    # sqrt(|d|^2 + tiny): the plain norm has an infinite gradient at d = 0 (flat regions)
    return torch.sqrt((d * d).sum(dim=1) + 1e-20).mean()
