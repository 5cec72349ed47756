"""lineup.normals: the GLB's float32 vertex normals, several meshes of one connectivity
at once, against a naive loop and against themselves alone."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from lineup import cars, normals
from lineup.mesh import Mesh
from lineup.normals import prime_normals, shared_vertex_normals


def _naive(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """float64, one face at a time: n_i = normalize(sum over faces of (b - a) x (c - a))."""
    n = np.zeros((len(V), 3))
    for a, b, c in F:
        fn = np.cross(V[b] - V[a], V[c] - V[a])
        n[a] += fn
        n[b] += fn
        n[c] += fn
    length = np.linalg.norm(n, axis=1)
    n[length > 0] /= length[length > 0, None]
    n[length == 0] = (0.0, 1.0, 0.0)
    return n


def test_sphere_normals_are_radial_and_match_a_naive_loop():
    """On an icosphere the area-weighted normal of a vertex is its radial direction (by
    symmetry, to the mesh's own discretisation) and equals the float64 loop to float32
    rounding: positions ~1 and edges ~0.08 put the rounding at ~1e-7 / 0.08 ~ 1e-6."""
    s = trimesh.creation.icosphere(subdivisions=3)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    (n,) = shared_vertex_normals([V], F)
    assert n.dtype == np.float32 and not n.flags.writeable
    np.testing.assert_allclose(n, _naive(V, F), rtol=0, atol=1e-5)
    radial = V / np.linalg.norm(V, axis=1, keepdims=True)
    assert float(np.min(np.einsum("ij,ij->i", n, radial))) > 0.999


def test_together_equals_alone_bit_for_bit(monkeypatch):
    """Stacked members, small face blocks and groups split by the byte budget: every
    member's normals are the same bits it gets alone (the sums run over the faces in one
    order for every column)."""
    base = cars.car("sedan")
    rng = np.random.default_rng(0)
    sets = [base.vertices + rng.normal(0, 0.01, base.vertices.shape) for _ in range(5)]
    alone = [shared_vertex_normals([V], base.faces)[0] for V in sets]
    together = shared_vertex_normals(sets, base.faces)
    for a, b in zip(alone, together, strict=True):
        np.testing.assert_array_equal(a, b)
    monkeypatch.setattr(normals, "NORMAL_BLOCK_FACES", 777)
    monkeypatch.setattr(normals, "NORMAL_GROUP_BYTES", 2 * 12 * base.n_vertices)  # groups of 2
    for a, b in zip(alone, shared_vertex_normals(sets, base.faces), strict=True):
        np.testing.assert_array_equal(a, b)
    monkeypatch.setattr(normals, "SPARSE_MIN_FACES", 1)  # the large meshes' way, too
    alone = [shared_vertex_normals([V], base.faces)[0] for V in sets]
    for a, b in zip(alone, shared_vertex_normals(sets, base.faces), strict=True):
        np.testing.assert_array_equal(a, b)
    _assert_within_float32_rounding(together[2], sets[2], base.faces)


def _assert_within_float32_rounding(n: np.ndarray, V: np.ndarray, F: np.ndarray) -> None:
    """Against the float64 loop, per vertex within what float32 arithmetic can do: an
    edge ``b - a`` is off by ~eps |x| (eps = 2^-24, |x| the largest coordinate), i.e.
    relatively eps |x| / |e| for the vertex's shortest edge ``e``; the sum of the face
    normals then amplifies it by ``sum |fn| / |sum fn|`` (cancelling faces). A factor
    of 8 covers the few roundings of each term."""
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    total, mag = np.zeros((len(V), 3)), np.zeros(len(V))
    shortest = np.full(len(V), np.inf)
    for k in range(3):
        np.add.at(total, F[:, k], fn)
        np.add.at(mag, F[:, k], np.linalg.norm(fn, axis=1))
        e = np.linalg.norm(V[F[:, (k + 1) % 3]] - V[F[:, k]], axis=1)
        np.minimum.at(shortest, F[:, k], e)
        np.minimum.at(shortest, F[:, (k + 1) % 3], e)
    bound = 8 * 2.0**-24 * np.abs(V).max() / shortest * mag / np.linalg.norm(total, axis=1)
    err = np.abs(n - _naive(V, F)).max(axis=1)
    assert np.all(err <= bound + 2.0**-23), float(np.max(err - bound))


def test_the_three_ways_of_adding_give_the_same_normals(monkeypatch):
    """np.add.at (small meshes), scipy's in-place product (large ones) and the public
    product (a scipy without the private routine): the same sums in other orders, equal
    to float32 rounding; each is deterministic, alone or with others."""
    import builtins

    base = cars.car("gt")
    small = shared_vertex_normals([base.vertices], base.faces)[0]
    monkeypatch.setattr(normals, "SPARSE_MIN_FACES", 1)
    monkeypatch.setattr(normals, "NORMAL_BLOCK_FACES", 1000)
    sparse = shared_vertex_normals([base.vertices], base.faces)[0]
    np.testing.assert_allclose(sparse, small, rtol=0, atol=1e-6)
    real_import = builtins.__import__

    def no_private(name, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003
        if name == "scipy.sparse._sparsetools":
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_private)
    public = shared_vertex_normals([base.vertices, base.vertices * 2], base.faces)
    np.testing.assert_allclose(public[0], sparse, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(public[0], shared_vertex_normals([base.vertices],
                                                                   base.faces)[0])


def test_isolated_degenerate_and_nan_vertices_get_plus_y():
    """A vertex no face uses, one whose faces have no area and one at NaN: unit +y
    (the accessor must stay unit length)."""
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5],          # a triangle, isolated
                  [2, 0, 0], [3, 0, 0], [4, 0, 0],                     # collinear: no area
                  [np.nan, 0, 0], [0, 0, 1], [0, 1, 1]], float)        # NaN corner
    F = np.array([[0, 1, 2], [4, 5, 6], [7, 8, 9]])
    (n,) = shared_vertex_normals([V], F)
    np.testing.assert_allclose(n[:3], [[0, 0, 1]] * 3, atol=1e-7)
    np.testing.assert_array_equal(n[3:], [[0, 1, 0]] * 7)


def test_shapes_are_checked():
    F = np.array([[0, 1, 2]])
    with pytest.raises(ValueError, match="expected"):
        shared_vertex_normals([np.zeros((3, 3)), np.zeros((4, 3))], F)
    assert shared_vertex_normals([], F) == []


def test_prime_normals_groups_by_connectivity_and_keeps_what_is_there(monkeypatch):
    """Meshes of one connectivity (one face array or equal ones) share one pass; another
    connectivity gets its own; a mesh that has its normals keeps them."""
    calls: list[int] = []
    real = normals.shared_vertex_normals
    monkeypatch.setattr(normals, "shared_vertex_normals",
                        lambda sets, F: calls.append(len(sets)) or real(sets, F))
    a = cars.car("sedan")
    b = a.with_vertices(a.vertices * 1.1)
    c = Mesh(a.vertices * 0.9, a.faces.copy())  # equal faces, another array
    other = Mesh(np.asarray(trimesh.creation.box().vertices), trimesh.creation.box().faces)
    done = a.with_vertices(a.vertices + 1.0)
    kept = done.normals
    prime_normals([a, other, b, done, c])
    assert sorted(calls) == [1, 1, 3]  # `done`'s own pass above, then {a, b, c} and {other}
    assert done.normals is kept
    for m in (a, b, c, other):
        np.testing.assert_array_equal(m.normals, real([m.vertices], m.faces)[0])


def test_the_kept_workspace_gives_the_same_bits_and_yields_to_another_thread():
    """The workspace's buffers are reused pass after pass (stale contents from a larger
    mesh, then a smaller one, must not leak into the sums); a pass that finds them in use
    gets its own arrays; release() frees them. Each result equals a fresh workspace's and
    the float64 loop to float32 rounding."""
    ws = normals.Workspace()
    small = cars.car("sedan")
    big = trimesh.creation.icosphere(subdivisions=5)
    Vb, Fb = np.asarray(big.vertices), np.asarray(big.faces)
    rng = np.random.default_rng(1)
    sets = [small.vertices + rng.normal(0, 0.01, small.vertices.shape) for _ in range(3)]
    expected = shared_vertex_normals(sets, small.faces)  # the module's own workspace
    old, normals.WORKSPACE = normals.WORKSPACE, ws
    try:
        # six sets of 10242 vertices: more than three of 6146 (stale sums left behind)
        nb, *_ = shared_vertex_normals([Vb] * 6, Fb)
        kept = ws.nbytes
        assert kept == 2 * 4 * 18 * len(Vb) > 2 * 4 * 9 * small.n_vertices
        for a, b in zip(expected, shared_vertex_normals(sets, small.faces), strict=True):
            np.testing.assert_array_equal(a, b)
        assert ws.nbytes == kept  # the smaller pass used the kept pair, no new one
        np.testing.assert_allclose(nb, _naive(Vb, Fb), rtol=0, atol=1e-5)
        with ws.arrays(len(Vb), 3) as (X, N):  # another thread's pass holds the pair
            X.fill(np.nan)
            N.fill(np.nan)
            for a, b in zip(expected, shared_vertex_normals(sets, small.faces), strict=True):
                np.testing.assert_array_equal(a, b)
        ws.release()
        assert ws.nbytes == 0
        for a, b in zip(expected, shared_vertex_normals(sets, small.faces), strict=True):
            np.testing.assert_array_equal(a, b)
    finally:
        normals.WORKSPACE = old
