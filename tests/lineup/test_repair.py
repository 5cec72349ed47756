"""The input stage (lineup.meshio.repair): known answers from construction, and every
vectorized step against a naive loop on small inputs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from lineup import cars
from lineup.errors import MeshError
from lineup.mesh import Mesh, face_areas
from lineup.meshio import ZERO_AREA_RELATIVE, MeshLimits, load_mesh, messy, validate
from lineup.meshio.repair import (
    classify_faces,
    flip_slivers,
    orient,
    repair_mesh,
    repair_with_map,
    topology,
    weld_map,
)


@pytest.fixture(scope="module")
def sedan() -> Mesh:
    return cars.car("sedan")


def _canonical(F: np.ndarray) -> np.ndarray:
    """Each oriented triangle rotated to start at its smallest index (orientation kept)."""
    k = np.argmin(F, axis=1)
    r = np.arange(len(F))
    return np.stack([F[r, k], F[r, (k + 1) % 3], F[r, (k + 2) % 3]], axis=1)


# ---------------------------------------------------------------- naive references


def _naive_weld(V: np.ndarray, tol: float) -> np.ndarray:
    """Union-find over all pairs within tol; clusters numbered by their first vertex."""
    parent = list(range(len(V)))

    def find(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    for i, j in itertools.combinations(range(len(V)), 2):
        if np.linalg.norm(V[i] - V[j]) <= tol:
            a, b = find(i), find(j)
            parent[max(a, b)] = min(a, b)
    roots = [find(i) for i in range(len(V))]
    number: dict[int, int] = {}
    out = []
    for r in roots:
        number.setdefault(r, len(number))
        out.append(number[r])
    return np.array(out)


def test_weld_matches_a_naive_union_find() -> None:
    rng = np.random.default_rng(1)
    base = rng.random((40, 3))
    V = np.vstack([base, base[:15] + 1e-8 * rng.standard_normal((15, 3)), base[3:6]])
    V = V[rng.permutation(len(V))]
    got = weld_map(V, 1e-6)
    assert np.array_equal(got, _naive_weld(V, 1e-6))
    assert got.max() + 1 == 40
    # nothing within the tolerance: the identity
    assert np.array_equal(weld_map(base, 1e-6), np.arange(40))


def test_classify_matches_a_naive_loop() -> None:
    rng = np.random.default_rng(2)
    V = rng.random((30, 3))
    V[29] = 0.5 * (V[0] + V[1]) + np.array([0.0, 0.0, 1e-9])  # apex on edge 0-1
    F = [list(rng.choice(29, 3, replace=False)) for _ in range(60)]
    F += [[0, 1, 29], [3, 3, 4], F[5][::-1], F[7][1:] + F[7][:1]]
    F = np.array(F)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    tol = 1e-6 * diag
    deg, sl, dup = classify_faces(V, F, tol, diag)
    seen: set[frozenset[int]] = set()
    for i, f in enumerate(F):
        a, b, c = V[f]
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a))
        longest = max(np.linalg.norm(b - a), np.linalg.norm(c - b), np.linalg.norm(a - c))
        is_deg = len(set(f)) < 3 or area <= ZERO_AREA_RELATIVE * diag**2
        is_sl = not is_deg and 2 * area < tol * longest
        key = frozenset(f.tolist())
        is_dup = not is_deg and not is_sl and key in seen
        if not is_deg and not is_sl:
            seen.add(key)
        assert (deg[i], sl[i], dup[i]) == (is_deg, is_sl, is_dup), i
    assert deg[61] and sl[60] and dup[62] and dup[63]


def test_orient_matches_a_naive_walk(sedan: Mesh) -> None:
    """Consistency on a real car: every manifold edge traversed in opposite directions
    after orienting, whatever subset was flipped; and outward (positive volume)."""
    bad, mask = messy.flipped(sedan, 0.4, seed=3)
    F, n = orient(bad.vertices, bad.faces)
    assert n == int(mask.sum())
    directed = {(int(a), int(b)) for f in F for a, b in ((f[0], f[1]), (f[1], f[2]),
                                                          (f[2], f[0]))}
    assert len(directed) == 3 * len(F)  # no directed edge twice: consistent
    a, b, c = (bad.vertices[F[:, i]] for i in range(3))
    assert np.einsum("ij,ij->i", a, np.cross(b, c)).sum() > 0


def test_topology_matches_the_upload_report(sedan: Mesh) -> None:
    from lineup.meshio import report

    soup = messy.stl_soup(sedan)
    for m in (sedan, soup):
        r = report(m)
        assert topology(m.faces, m.n_vertices) == (r.components, r.watertight)


# ---------------------------------------------------------------- known answers


def test_a_clean_mesh_is_returned_untouched(sedan: Mesh) -> None:
    out, rep = repair_mesh(sedan)
    assert out is sedan and not rep.changed and rep.applied
    assert rep.summary.startswith("nothing to repair")
    assert rep.components_after == 1 and rep.watertight_after


def test_stl_soup_welds_back_to_the_source(sedan: Mesh) -> None:
    soup = messy.stl_soup(sedan)
    assert soup.n_vertices == 3 * sedan.n_faces
    out, rep, vmap = repair_with_map(soup)
    assert out.n_vertices == sedan.n_vertices == rep.vertices_after
    assert rep.welded_vertices == 3 * sedan.n_faces - sedan.n_vertices
    assert rep.components_before == sedan.n_faces and rep.components_after == 1
    assert not rep.watertight_before and rep.watertight_after
    assert rep.flipped_faces == 0 and rep.degenerate_faces == 0
    # the repaired vertices are the source's (as float32) one to one, the faces the
    # source's faces row by row
    src = sedan.vertices.astype(np.float32).astype(np.float64)
    o_src, o_out = np.lexsort(src.T), np.lexsort(out.vertices.T)
    assert np.array_equal(src[o_src], out.vertices[o_out])
    to_src = np.empty(out.n_vertices, dtype=np.int64)
    to_src[o_out] = o_src
    assert np.array_equal(to_src[out.faces], sedan.faces)
    # the vertex map carries the repaired vertices back onto the soup's own
    assert np.array_equal(out.vertices[vmap], soup.vertices)


def test_flipped_panels_come_back_as_the_source(sedan: Mesh) -> None:
    bad, mask = messy.flipped(sedan, 0.3, seed=0)
    out, rep = repair_mesh(bad)
    assert rep.flipped_faces == int(mask.sum()) > 0
    assert np.array_equal(out.faces, sedan.faces)
    assert np.array_equal(out.vertices, sedan.vertices)
    # all faces inward: turned outward
    inward = Mesh(sedan.vertices, sedan.faces[:, [0, 2, 1]])
    out, rep = repair_mesh(inward)
    assert rep.flipped_faces == sedan.n_faces
    assert np.array_equal(out.faces, sedan.faces)


def test_open_component_keeps_the_majority_orientation(sedan: Mesh) -> None:
    """Half a car (open: no volume to say outward): the orientation most faces had."""
    half = Mesh(sedan.vertices, sedan.faces[: sedan.n_faces // 2])
    ref, ref_rep = repair_mesh(half)  # only its unreferenced vertices go
    assert ref_rep.flipped_faces == 0 and ref_rep.components_after == 1
    bad, mask = messy.flipped(half, 0.2, seed=4)
    out, rep = repair_mesh(bad)
    assert rep.flipped_faces == int(mask.sum())
    assert np.array_equal(out.faces, ref.faces)


def test_duplicates_and_unreferenced_vertices_go(sedan: Mesh) -> None:
    dup = messy.with_duplicates(sedan, 50)
    out, rep = repair_mesh(dup)
    assert rep.duplicate_faces == 50 and rep.faces_after == sedan.n_faces
    assert np.array_equal(out.faces, sedan.faces)
    stray = messy.with_unreferenced(sedan, 100)
    out, rep = repair_mesh(stray)
    assert rep.unreferenced_vertices == 100 and rep.welded_vertices == 0
    assert np.array_equal(out.vertices, sedan.vertices)
    assert np.array_equal(out.faces, sedan.faces)


def test_a_sliver_is_flipped_away_not_dropped() -> None:
    """A T-junction: apex ``w`` 1e-9 off the edge ``u v`` of the face below; the sliver
    and that face become the face split at ``w``: a fan round ``w``, no crack."""
    u, v, w, d, e = range(5)
    V = np.array([[0, 0, 0], [2, 0, 0], [1, 1e-9, 0], [1, -1, 0], [1, 1, 0]], float)
    F = np.array([[u, w, e], [w, v, e], [u, v, w], [v, u, d]])
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    _, sl, _ = classify_faces(V, F, 1e-6 * diag, diag)
    assert sl.tolist() == [False, False, True, False]
    G, done = flip_slivers(V, F, sl)
    assert done.tolist() == [False, False, True, False]
    assert sorted(map(tuple, _canonical(G).tolist())) == sorted(map(tuple, _canonical(
        np.array([[u, w, e], [w, v, e], [w, u, d], [v, w, d]])).tolist()))
    out, rep = repair_mesh(Mesh(V, F))
    assert rep.sliver_faces == 1 and rep.sliver_edge_flips == 1
    assert rep.dropped_sliver_faces == 0 and out.n_faces == 4
    assert np.isclose(face_areas(out.vertices, out.faces).sum(), 2.0)


def test_a_decimated_car_is_repaired_not_refused() -> None:
    """fast_simplification output (issue 19): refused as it is by the old check, repaired
    by the stage: no zero-area face, no repeated vertex, one component."""
    bad = messy.decimated(cars.car("suv"), 0.5)
    out, rep = repair_mesh(bad)
    assert rep.applied and rep.degenerate_faces > 0
    assert rep.faces_after == bad.n_faces - rep.degenerate_faces - rep.duplicate_faces \
        - rep.dropped_sliver_faces
    F = out.faces
    assert ((F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])).all()
    assert face_areas(out.vertices, F).min() > ZERO_AREA_RELATIVE * out.diagonal**2
    assert rep.components_after == 1
    validate(bad.vertices, bad.faces)  # no longer refused


def test_keep_order_changes_nothing_and_lists_the_problems(sedan: Mesh) -> None:
    soup = messy.stl_soup(sedan)
    same, rep = repair_mesh(soup, keep_order=True)
    assert same is soup and not rep.applied
    _, applied = repair_mesh(soup)
    assert rep.model_dump(exclude={"applied", "summary", "seconds"}) == \
        applied.model_dump(exclude={"applied", "summary", "seconds"})
    assert rep.summary.startswith("as read, not repaired") and "welded" in rep.summary


def test_what_cannot_be_repaired_is_refused(sedan: Mesh) -> None:
    V = sedan.vertices.copy()
    V[5, 0] = np.nan
    with pytest.raises(MeshError) as ei:
        repair_mesh(Mesh(V, sedan.faces))
    assert ei.value.code == "non-finite-vertices"
    with pytest.raises(MeshError) as ei:
        load_mesh(messy.with_nan(sedan), "obj")
    assert ei.value.code == "non-finite-vertices" and ei.value.status == 422
    flat = Mesh(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0.0]]),
                np.array([[0, 1, 2], [1, 2, 3]]))
    with pytest.raises(MeshError) as ei:
        repair_mesh(flat, keep_order=True)
    assert ei.value.code == "degenerate-faces" and "no surface left" in ei.value.detail


def test_a_triangle_cloud_is_reported_not_crashed() -> None:
    cloud = messy.triangle_cloud(300)
    out, rep = repair_mesh(cloud)
    assert rep.components_before == rep.components_after == 300
    assert not rep.watertight_after and rep.flipped_faces == 0
    assert out is cloud


def test_validate_as_is_keeps_the_old_refusal() -> None:
    bad = messy.decimated(cars.car("suv"), 0.5, subdivide=True)
    F = bad.faces.copy()
    F[: bad.n_faces // 50, 1] = F[: bad.n_faces // 50, 0]  # 2 % repeated-index faces
    validate(bad.vertices, F)
    with pytest.raises(MeshError) as ei:
        validate(bad.vertices, F, MeshLimits(), as_is=True)
    assert ei.value.code == "degenerate-faces"


def test_cubic_stylization_of_a_soup_lands_on_the_soups_own_vertices() -> None:
    """The input stage inside cubic stylization: a soup is stylized as the shell it
    welds to and carried back (count and order of the soup's vertices)."""
    from lineup.cubic import CubicParams, cubic_stylize

    ball = messy.stl_soup(Mesh(*_icosphere(), "ball"))
    shell, _ = repair_mesh(ball)
    p = CubicParams(iterations=5)
    soup_res = cubic_stylize(ball, p)
    shell_res = cubic_stylize(shell, p)
    assert soup_res.mesh.n_vertices == ball.n_vertices
    assert soup_res.metrics["repair"]["welded_vertices"] > 0
    _, _, vmap = repair_with_map(ball)
    assert np.allclose(soup_res.mesh.vertices, shell_res.mesh.vertices[vmap], atol=1e-9)


def _icosphere() -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=2)
    return np.asarray(s.vertices), np.asarray(s.faces)


def test_panels_facing_inwards_weld_into_one_outward_shell(sedan: Mesh) -> None:
    """A per-panel export (8 bodies, cut edges duplicated, 3 panels inwards): one
    watertight component again, the source's vertices, every face outward."""
    bad, flipped_mask = messy.panels(sedan, 8, flip=(1, 4, 6))
    out, rep = repair_mesh(bad)
    assert rep.components_before == 8 and rep.components_after == 1
    assert out.n_vertices == sedan.n_vertices and rep.watertight_after
    assert rep.flipped_faces == int(flipped_mask.sum())
    # the same oriented triangles as the source, by position
    key = {tuple(v): i for i, v in enumerate(sedan.vertices.tolist())}
    to_src = np.array([key[tuple(v)] for v in out.vertices.tolist()])
    got = {tuple(f) for f in _canonical(to_src[out.faces]).tolist()}
    assert got == {tuple(f) for f in _canonical(sedan.faces).tolist()}


def test_a_triangle_cloud_ends_in_fit_quality_too_low() -> None:
    """Issue 19: bad input (a cloud of disconnected triangles) through the fit ends in a
    clear refusal with the report, its repair included -- not a crash."""
    from lineup.errors import FitQualityError
    from lineup.fit import fit_mesh

    fam = cars.prototype_family()
    with pytest.raises(FitQualityError) as ei:
        fit_mesh(messy.triangle_cloud(300), fam["sedan"], list(fam.values()))
    assert ei.value.code == "fit-quality-too-low"
    rep = ei.value.extra["report"]["repair"]
    assert rep["components_after"] == 300 and rep["applied"]
