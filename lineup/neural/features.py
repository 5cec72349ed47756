"""MeshNet's per-face input: centre, corners relative to the centre, normal, neighbours.

Feng et al., "MeshNet: Mesh Neural Network for 3D Shape Representation" (AAAI 2019)
describe every triangle ``f = (a, b, c)`` by

* its centre ``c_f = (a + b + c) / 3``                                (3 values)
* its corner vectors ``(a - c_f, b - c_f, c - c_f)``                   (9 values)
* its unit normal ``n_f = (b - a) x (c - a) / |(b - a) x (c - a)|``    (3 values)
* the indices of the three faces sharing its edges ``ab``, ``bc``, ``ca``.

The geometric part is computed in torch from the vertex positions so that every
feature of the network is differentiable w.r.t. the vertices -- the stylization
optimises vertex positions through these functions. The neighbour indices depend
on connectivity only and are computed once in numpy.

Neighbour rules (the reference implementation's, made explicit):

* a **boundary** edge (one face) has no neighbour: the face's *own* index is used, so
  the aggregation sees the face itself there;
* a **non-manifold** edge (three or more faces) contributes the *first* other face in
  face order, so every face still has exactly three neighbours.

Only the non-manifold rule depends on face order; on manifold meshes (with or without
boundary) a permutation of the faces permutes the neighbour table consistently.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..errors import MeshError

#: Added to |cross| before dividing, so zero-area faces get a zero (not NaN) normal.
NORMAL_EPS = 1e-12


def face_neighbors(faces: np.ndarray) -> np.ndarray:
    """Indices of the three edge-adjacent faces of every face.

    Parameters
    ----------
    faces
        ``(m, 3)`` vertex indices.

    Returns
    -------
    np.ndarray
        ``(m, 3)`` int64; column ``k`` is the face across edge ``(f[k], f[(k+1) % 3])``.
        Boundary edges give the face itself, non-manifold edges the lowest-index other
        face sharing the edge (see the module docstring).
    """
    f = np.asarray(faces, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(f"faces must be an (m, 3) array, got shape {f.shape}")
    m = f.shape[0]
    if m == 0:
        return np.zeros((0, 3), dtype=np.int64)
    # half-edge h = 3 * face + k with undirected key (min, max)
    a = f[:, [0, 1, 2]].reshape(-1)
    b = f[:, [1, 2, 0]].reshape(-1)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    n = int(f.max()) + 1
    key = lo * n + hi
    face_of = np.repeat(np.arange(m, dtype=np.int64), 3)
    # sort by edge key, then by face index, so each group lists its faces in face order
    order = np.lexsort((face_of, key))
    key_s, face_s = key[order], face_of[order]
    start = np.ones(key_s.shape[0], dtype=bool)
    start[1:] = key_s[1:] != key_s[:-1]
    group = np.cumsum(start) - 1
    first_idx = np.flatnonzero(start)  # position of each group's first half-edge
    group_size = np.diff(np.append(first_idx, key_s.shape[0]))
    g_first = face_s[first_idx]
    # second face of the group (or the first again when the edge is a boundary edge)
    second_pos = np.minimum(first_idx + 1, key_s.shape[0] - 1)
    g_second = np.where(group_size > 1, face_s[second_pos], g_first)
    gi = group
    first = g_first[gi]
    second = g_second[gi]
    nb_sorted = np.where(first != face_s, first, second)
    nb = np.empty_like(nb_sorted)
    nb[order] = nb_sorted
    return nb.reshape(m, 3)


@dataclass
class FaceInput:
    """A batch of MeshNet inputs, channels first as ``Conv1d`` wants them.

    Attributes
    ----------
    centers
        ``(B, 3, m)``.
    corners
        ``(B, 9, m)``, corners relative to the centre.
    normals
        ``(B, 3, m)`` unit normals.
    neighbors
        ``(B, m, 3)`` int64 face indices.
    """

    centers: torch.Tensor
    corners: torch.Tensor
    normals: torch.Tensor
    neighbors: torch.Tensor

    @property
    def n_faces(self) -> int:
        return int(self.centers.shape[-1])

    def to(self, device: torch.device | str) -> FaceInput:
        return FaceInput(
            self.centers.to(device),
            self.corners.to(device),
            self.normals.to(device),
            self.neighbors.to(device),
        )


def face_geometry(
    vertices: torch.Tensor, faces: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Differentiable centres, relative corners and unit normals.

    Parameters
    ----------
    vertices
        ``(n, 3)`` float tensor (may require grad).
    faces
        ``(m, 3)`` int64 tensor.

    Returns
    -------
    centers, corners, normals
        ``(m, 3)``, ``(m, 9)`` and ``(m, 3)``.
    """
    tri = vertices[faces]  # (m, 3, 3)
    centers = tri.mean(dim=1)
    corners = (tri - centers[:, None, :]).reshape(-1, 9)
    cross = torch.linalg.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], dim=1)
    # sqrt(|x|^2 + eps^2) instead of |x| + eps: smooth at 0, so grads stay finite
    norm = torch.sqrt((cross * cross).sum(dim=1, keepdim=True) + NORMAL_EPS**2)
    normals = cross / norm
    return centers, corners, normals


def mesh_input(
    vertices: torch.Tensor, faces: torch.Tensor, neighbors: torch.Tensor
) -> FaceInput:
    """One mesh as a batch of size 1 (see :class:`FaceInput`)."""
    centers, corners, normals = face_geometry(vertices, faces)
    return FaceInput(
        centers.T.unsqueeze(0),
        corners.T.unsqueeze(0),
        normals.T.unsqueeze(0),
        neighbors.unsqueeze(0),
    )


def numpy_face_input(vertices: np.ndarray, faces: np.ndarray) -> dict[str, np.ndarray]:
    """Features of one mesh as float32 numpy arrays, faces first (for datasets).

    Returns a dict with ``centers (m, 3)``, ``corners (m, 9)``, ``normals (m, 3)`` and
    ``neighbors (m, 3)``.
    """
    V = torch.as_tensor(np.asarray(vertices, dtype=np.float64))
    F = torch.as_tensor(np.asarray(faces, dtype=np.int64))
    c, k, n = face_geometry(V, F)
    return {
        "centers": c.numpy().astype(np.float32),
        "corners": k.numpy().astype(np.float32),
        "normals": n.numpy().astype(np.float32),
        "neighbors": face_neighbors(np.asarray(faces)),
    }
