"""Neighbour tables, per-face features and MeshNet's order invariances."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from lineup.neural.features import face_geometry, face_neighbors, mesh_input
from lineup.neural.meshnet import MeshNet, MeshNetConfig

TINY = MeshNetConfig(num_classes=3, spatial=8, frc_hidden=4, frc_out=8, num_kernel=6,
                     structural=11, conv1=(16, 12), conv2=(16, 16), fusion=16, concat=16,
                     classifier=(8, 8))


def _net(seed: int = 0, double: bool = True) -> MeshNet:
    torch.manual_seed(seed)
    net = MeshNet(TINY)
    # non-trivial batch-norm statistics, so eval mode is not the identity
    for mod in net.modules():
        if isinstance(mod, torch.nn.BatchNorm1d | torch.nn.BatchNorm2d):
            mod.running_mean.uniform_(-0.5, 0.5)
            mod.running_var.uniform_(0.5, 2.0)
    net.eval()
    return net.double() if double else net


def _sphere(sub: int = 1) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.icosphere(subdivisions=sub)
    return np.array(m.vertices), np.array(m.faces)


def test_tetrahedron_neighbours_by_hand() -> None:
    # faces of a tetrahedron; every face touches every other one
    f = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [0, 2, 3]])
    nb = face_neighbors(f)
    # face 0: edge (0,1) -> face 1, edge (1,2) -> face 2, edge (2,0) -> face 3
    assert nb[0].tolist() == [1, 2, 3]
    # face 1 = (0,3,1): (0,3) -> 3, (3,1) -> 2, (1,0) -> 0
    assert nb[1].tolist() == [3, 2, 0]
    for i in range(4):
        assert set(nb[i]) == set(range(4)) - {i}


def test_boundary_edges_point_to_self() -> None:
    # two triangles forming a square: one interior edge, four boundary edges
    f = np.array([[0, 1, 2], [0, 2, 3]])
    nb = face_neighbors(f)
    assert nb.tolist() == [[0, 0, 1], [0, 1, 1]]
    assert face_neighbors(np.array([[0, 1, 2]])).tolist() == [[0, 0, 0]]


def test_non_manifold_edge_takes_first_other_face() -> None:
    # three triangles hinged on edge (0, 1): a non-manifold "book"
    f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    nb = face_neighbors(f)
    # across (0,1): face 0 -> first other = 1; faces 1 and 2 -> first other = 0
    assert nb[:, 0].tolist() == [1, 0, 0]
    # all other edges are boundary edges -> self
    assert nb[:, 1:].tolist() == [[0, 0], [1, 1], [2, 2]]


def test_neighbours_follow_a_face_permutation() -> None:
    _, f = _sphere(2)
    rng = np.random.default_rng(1)
    perm = rng.permutation(len(f))
    inv = np.argsort(perm)
    nb = face_neighbors(f)
    nb_p = face_neighbors(f[perm])
    # face i of the permuted mesh is face perm[i]; its neighbours are the images
    np.testing.assert_array_equal(nb_p, inv[nb[perm]])


def test_geometry_by_hand() -> None:
    V = torch.tensor([[0.0, 0, 0], [3, 0, 0], [0, 3, 0]], dtype=torch.float64)
    c, k, n = face_geometry(V, torch.tensor([[0, 1, 2]]))
    assert c.tolist() == [[1.0, 1.0, 0.0]]
    assert k.reshape(3, 3).tolist() == [[-1, -1, 0], [2, -1, 0], [-1, 2, 0]]
    assert n.tolist() == [[0.0, 0.0, 1.0]]


def _features(net: MeshNet, v: np.ndarray, f: np.ndarray) -> dict[str, torch.Tensor]:
    V = torch.tensor(v, dtype=torch.float64)
    F = torch.tensor(f)
    x = mesh_input(V, F, torch.tensor(face_neighbors(f)))
    with torch.no_grad():
        feats = net.features(x)
        feats["logits"] = net(x)
    return feats


def test_features_are_equivariant_to_face_order() -> None:
    v, f = _sphere(2)
    v = v * np.array([1.0, 0.7, 1.3])  # break the symmetry
    net = _net()
    perm = np.random.default_rng(0).permutation(len(f))
    a = _features(net, v, f)
    b = _features(net, v, f[perm])
    for layer in ("L1", "L2", "L3", "L4"):
        fa, fb = a[layer][0], b[layer][0]
        torch.testing.assert_close(fb, fa[:, perm], rtol=1e-10, atol=1e-12)
        # Gram matrices (the style representation) are identical
        torch.testing.assert_close(fb @ fb.T, fa @ fa.T, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(a["logits"], b["logits"], rtol=1e-10, atol=1e-12)


def test_structural_features_invariant_to_cyclic_vertex_order() -> None:
    v, f = _sphere(1)
    net = _net()
    rolled = np.roll(f, 1, axis=1)  # (a, b, c) -> (c, a, b): same triangle, same normal
    a, b = _features(net, v, f), _features(net, v, rolled)
    for layer in ("L1", "L2", "L3", "L4"):
        torch.testing.assert_close(a[layer], b[layer], rtol=1e-10, atol=1e-12)


def test_any_face_count_and_degenerate_topology() -> None:
    net = _net()
    rng = np.random.default_rng(0)
    for f in (np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]]), np.array([[0, 1, 2]]),
              _sphere(3)[1]):
        v = rng.normal(size=(int(f.max()) + 1, 3))
        out = _features(net, v, f)
        assert out["L4"].shape == (1, sum(TINY.conv2), len(f))
        assert torch.isfinite(out["logits"]).all()


def test_gradients_reach_vertices_and_match_finite_differences() -> None:
    v, f = _sphere(1)
    v = v * np.array([1.0, 0.8, 1.2])
    net = _net()
    F = torch.tensor(f)
    nb = torch.tensor(face_neighbors(f))

    def loss(V: torch.Tensor) -> torch.Tensor:
        feats = net.features(mesh_input(V, F, nb), ("L1", "L3"))
        g = feats["L3"][0] @ feats["L3"][0].T
        return (g * g).sum() / 1e4 + (feats["L1"] ** 2).sum()

    V = torch.tensor(v, requires_grad=True)
    loss(V).backward()
    grad = V.grad
    assert torch.isfinite(grad).all()
    # every vertex influences the loss (each is a corner of some face)
    assert (grad.norm(dim=1) > 0).all()
    # central differences on a few coordinates
    eps = 1e-6
    for i, k in [(0, 0), (5, 1), (17, 2), (30, 0)]:
        Vp, Vm = V.detach().clone(), V.detach().clone()
        Vp[i, k] += eps
        Vm[i, k] -= eps
        fd = (loss(Vp) - loss(Vm)).item() / (2 * eps)
        assert fd == pytest.approx(grad[i, k].item(), rel=1e-4, abs=1e-6)


def _kernel_correlation_naive(fkc, normals: torch.Tensor, neighbors: torch.Tensor) -> torch.Tensor:
    """Feng et al.'s face kernel correlation spelt out: for every face, the mean over its
    4 normals (own + 3 neighbours) and each kernel's 4 points of exp(-|p - w|^2 / 2s^2),
    one explicit difference vector per pair, then the layer's batch norm and ReLU."""
    from lineup.neural.meshnet import gather_neighbors

    nb = gather_neighbors(normals, neighbors)
    pts = torch.cat([normals.unsqueeze(3), nb], 3).permute(0, 2, 3, 1)  # (B, m, 4, 3)
    w = fkc.kernel_points()  # (K, 4, 3)
    diff = pts[:, :, None, :, None, :] - w[None, None, :, None, :, :]  # (B, m, K, 4, 4, 3)
    corr = torch.exp(-(diff * diff).sum(-1) / (2 * fkc.sigma**2)).mean(dim=(3, 4))
    return fkc.relu(fkc.bn(corr.transpose(1, 2)))


def test_kernel_correlation_matches_the_explicit_pairwise_form() -> None:
    from lineup.neural.meshnet import FaceKernelCorrelation

    torch.manual_seed(0)
    fkc = FaceKernelCorrelation(num_kernel=16, sigma=0.2).double().eval()
    with torch.no_grad():  # non-trivial batch-norm statistics, so they are exercised too
        fkc.bn.running_mean.uniform_(0.0, 0.5)
        fkc.bn.running_var.uniform_(0.5, 2.0)
    m = 50
    normals = torch.nn.functional.normalize(torch.randn(2, 3, m, dtype=torch.float64), dim=1)
    normals[0, :, 3] = 0.0  # a degenerate face: zero normal, |p| = 0 (not a unit vector)
    neighbors = torch.randint(0, m, (2, m, 3))
    torch.testing.assert_close(
        fkc(normals, neighbors), _kernel_correlation_naive(fkc, normals, neighbors),
        rtol=1e-12, atol=1e-12,
    )


def test_kernel_correlation_gradients_match_finite_differences() -> None:
    from lineup.neural.meshnet import FaceKernelCorrelation, _exp_sum

    torch.manual_seed(1)
    x = torch.randn(4, 16, 5, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(_exp_sum, (x,))
    fkc = FaceKernelCorrelation(num_kernel=4, sigma=0.3).double().eval()
    m = 8
    normals = torch.randn(1, 3, m, dtype=torch.float64, requires_grad=True)
    neighbors = torch.randint(0, m, (1, m, 3))
    assert torch.autograd.gradcheck(lambda n: fkc(n, neighbors), (normals,))
