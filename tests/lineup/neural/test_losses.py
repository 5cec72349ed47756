"""The loss terms against naive Python loops and hand-derived values."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
import trimesh

from lineup.neural import losses as lo
from lineup.neural.features import face_geometry


def _mesh_with_boundary_and_non_manifold() -> tuple[np.ndarray, np.ndarray]:
    """An open, bumpy patch of an icosphere plus a fin on one of its edges."""
    s = trimesh.creation.icosphere(subdivisions=1)
    v, f = np.array(s.vertices), np.array(s.faces)
    f = f[v[f].mean(1)[:, 2] > -0.3]  # cut off the bottom: a boundary loop
    a, b = f[0, 0], f[0, 1]
    v = np.vstack([v, [[2.0, 0.1, 0.3]]])  # a third face on edge (a, b): non-manifold
    f = np.vstack([f, [[a, b, len(v) - 1]]])
    rng = np.random.default_rng(0)
    return v + 0.05 * rng.normal(size=v.shape), f


def _naive_edges(f: np.ndarray) -> set[tuple[int, int]]:
    out = set()
    for tri in f.tolist():
        for k in range(3):
            a, b = tri[k], tri[(k + 1) % 3]
            out.add((min(a, b), max(a, b)))
    return out


def test_edge_loss_matches_loop() -> None:
    v, f = _mesh_with_boundary_and_non_manifold()
    edges = _naive_edges(f)
    naive = sum(float(np.sum((v[a] - v[b]) ** 2)) for a, b in edges) / len(edges)
    topo = lo.topology(f, len(v))
    assert topo.edges.shape[0] == len(edges)
    got = lo.edge_loss(torch.tensor(v), topo.edges).item()
    assert got == pytest.approx(naive, rel=1e-12)


def test_normal_consistency_matches_loop() -> None:
    v, f = _mesh_with_boundary_and_non_manifold()
    # all pairs of faces sharing (at least) an edge, by brute force
    def unit_normal(t: list[int]) -> np.ndarray:
        n = np.cross(v[t[1]] - v[t[0]], v[t[2]] - v[t[0]])
        return n / np.linalg.norm(n)

    terms = []
    for i, j in itertools.combinations(range(len(f)), 2):
        shared = len(set(f[i].tolist()) & set(f[j].tolist()))
        if shared >= 2:
            terms.append(1.0 - float(unit_normal(f[i]) @ unit_normal(f[j])))
    naive = sum(terms) / len(terms)
    topo = lo.topology(f, len(v))
    assert topo.face_pairs.shape[0] == len(terms)
    _, _, normals = face_geometry(torch.tensor(v), torch.tensor(f))
    got = lo.normal_consistency(normals, topo.face_pairs).item()
    assert got == pytest.approx(naive, rel=1e-10)


def test_laplacian_matches_loop() -> None:
    v, f = _mesh_with_boundary_and_non_manifold()
    nbrs: dict[int, set[int]] = {i: set() for i in range(len(v))}
    for a, b in _naive_edges(f):
        nbrs[a].add(b)
        nbrs[b].add(a)
    used = [i for i in range(len(v)) if nbrs[i]]
    assert len(used) < len(v)  # the cut leaves unreferenced vertices: zero rows
    total = 0.0
    for i in range(len(v)):
        if nbrs[i]:
            mean = sum(v[j] for j in nbrs[i]) / len(nbrs[i])
            total += math.sqrt(float(np.sum((v[i] - mean) ** 2)))
    naive = total / len(v)
    topo = lo.topology(f, len(v))
    got = lo.laplacian_loss(torch.tensor(v, dtype=torch.float32), topo.laplacian).item()
    assert got == pytest.approx(naive, rel=1e-5)  # float32 sparse operator


def test_regularizers_hand_values() -> None:
    # regular tetrahedron with unit edges: edge loss 1, every dihedral pair has
    # cos = -1/3 between outward normals -> 1 - cos = 4/3
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) / math.sqrt(8)
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    topo = lo.topology(f, 4)
    V = torch.tensor(v)
    assert lo.edge_loss(V, topo.edges).item() == pytest.approx(1.0)
    _, _, n = face_geometry(V, torch.tensor(f))
    assert lo.normal_consistency(n, topo.face_pairs).item() == pytest.approx(4 / 3)
    # each vertex: v_i - mean(others) = v_i - (-v_i / 3) = 4/3 v_i, |v_i| = sqrt(3/8)
    lap = lo.laplacian_loss(V.float(), topo.laplacian).item()
    assert lap == pytest.approx(4 / 3 * math.sqrt(3 / 8), rel=1e-6)
    # a flat (subdivided, planar) square: all normals agree -> exactly 0
    s, sf = trimesh.remesh.subdivide(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]]),
                                     np.array([[0, 1, 2], [0, 2, 3]]))
    _, _, n = face_geometry(torch.tensor(s), torch.tensor(sf))
    assert lo.normal_consistency(n, lo.topology(sf, len(s)).face_pairs).item() == 0.0


def test_gram_and_style_loss_match_loops() -> None:
    rng = np.random.default_rng(0)
    F1 = rng.normal(size=(5, 40))
    F2 = rng.normal(size=(5, 40))
    G = np.zeros((5, 5))
    for i in range(5):
        for j in range(5):
            G[i, j] = sum(F1[i, k] * F1[j, k] for k in range(40))
    t1, t2 = torch.tensor(F1), torch.tensor(F2)
    np.testing.assert_allclose(lo.gram(t1).numpy(), G, rtol=1e-12)
    G2 = F2 @ F2.T
    naive = sum((G[i, j] - G2[i, j]) ** 2 for i in range(5) for j in range(5))
    assert lo.style_loss(lo.gram(t1), lo.gram(t2)).item() == pytest.approx(naive, rel=1e-12)
    naive_c = sum((F1[i, k] - F2[i, k]) ** 2 for i in range(5) for k in range(40))
    assert lo.content_loss(t1, t2).item() == pytest.approx(naive_c, rel=1e-12)
