"""The outer skin (lineup.fit.outer): what a fit is fitted to (issue 19).

Every case is built from a built-in car whose answer is known from the construction
(lineup.meshio.messy): interior boxes shrunk until every vertex is inside the closed
shell, inner walls behind its sides, panels cut apart with a gap and turned inwards.
"""

from __future__ import annotations

import numpy as np
import pytest

from lineup import cars
from lineup.fit import fit_mesh
from lineup.fit.outer import body_labels, outer_skin
from lineup.fit.surface import face_normals
from lineup.meshio import messy
from lineup.meshio.repair import repair_with_maps

METHODS = ("visibility", "shrinkwrap")


@pytest.fixture(scope="module")
def car():
    return cars.car("sedan")


@pytest.fixture(scope="module")
def boxed(car):
    return messy.with_parts(car, messy.interior_parts(car))


def test_a_clean_closed_car_sets_aside_nothing(car) -> None:
    skin = outer_skin(car.vertices, car.faces)
    assert skin.report.method == "shortcut"
    assert skin.report.interior_faces == 0 and skin.report.interior_area_fraction == 0.0
    assert skin.outer.all() and np.array_equal(skin.faces, car.faces)


@pytest.mark.parametrize("method", METHODS)
def test_interior_parts_inside_the_shell_are_all_set_aside(boxed, car, method) -> None:
    mesh, interior = boxed
    assert interior.sum() == 5 * 192  # five boxes, each 12 triangles subdivided twice
    skin = outer_skin(mesh.vertices, mesh.faces, method,
                      *body_labels(mesh.metadata, mesh.n_faces))
    assert (~skin.outer[interior]).all()  # 100 % of the interior set aside
    assert skin.outer[~interior].all()  # the whole shell kept
    _, area = face_normals(mesh.vertices, mesh.faces)
    assert skin.report.interior_faces == interior.sum()
    assert skin.report.interior_area_fraction == pytest.approx(
        area[interior].sum() / area.sum())
    by_body = {b["body"]: (b["faces"], b["interior_faces"]) for b in skin.report.bodies}
    assert by_body.pop("body") == (car.n_faces, 0)
    assert by_body == {name: (192, 192) for name in messy.INTERIOR_PARTS}


def test_inner_walls_behind_the_sides_are_set_aside_by_visibility(car) -> None:
    walls = messy.inner_walls(car)
    mesh, interior = messy.with_parts(car, walls)
    skin = outer_skin(mesh.vertices, mesh.faces, "visibility")
    assert (~skin.outer[interior]).all() and skin.outer[~interior].all()


@pytest.mark.parametrize("method", METHODS)
def test_panels_with_gaps_are_kept_and_those_facing_inwards_turned(car, method) -> None:
    mesh, flipped = messy.gapped_panels(car)
    assert flipped.any() and len(mesh.metadata["bodies"]) == 6
    skin = outer_skin(mesh.vertices, mesh.faces, method)
    assert skin.outer.all()
    turned = (skin.faces != mesh.faces).any(axis=1)
    assert np.array_equal(turned, flipped)  # exactly the panels turned inwards
    assert skin.report.reoriented_faces == flipped.sum()


def test_the_winding_number_needs_the_orientation_the_visibility_does_not(car) -> None:
    """Measured against each other: with panels facing inwards and a box inside, the
    winding number keeps some of the box (its sign is off near the turned panels)."""
    gapped, _ = messy.gapped_panels(car)
    shell = messy.interior_parts(car)
    mesh, interior = messy.with_parts(gapped, shell)
    wind = outer_skin(mesh.vertices, mesh.faces, "winding")
    vis = outer_skin(mesh.vertices, mesh.faces, "visibility")
    assert (~vis.outer[interior]).all()
    assert (~wind.outer[interior]).sum() < interior.sum()


def test_the_repair_face_map_follows_the_dropped_faces(car) -> None:
    mesh = messy.with_duplicates(car, 50)  # 50 faces appended again: the ones dropped
    out, report, _, face_map = repair_with_maps(mesh)
    assert report.duplicate_faces == 50
    assert np.array_equal(face_map, np.arange(car.n_faces))
    assert np.array_equal(out.faces, car.faces)


def test_body_labels_need_runs_that_cover_the_faces() -> None:
    meta = {"bodies": [{"name": "a", "faces": 2}, {"name": "b", "faces": 3}]}
    labels, names = body_labels(meta, 5)
    assert names == ["a", "b"] and labels.tolist() == [0, 0, 1, 1, 1]
    assert body_labels(meta, 6) is None and body_labels({}, 5) is None


@pytest.mark.slow
def test_the_fit_is_fitted_to_the_outer_skin_and_reports_the_interior(boxed) -> None:
    mesh, interior = boxed
    fam = cars.prototype_family()
    result = fit_mesh(mesh, fam["sedan"], list(fam.values()))
    inter = result.report.interior
    assert inter["interior_faces"] == interior.sum() == 960
    assert {b["body"]: b["interior_faces"] for b in inter["bodies"]} == {
        "body": 0, **{name: 192 for name in messy.INTERIOR_PARTS}}
    assert result.report.passed
    assert result.report.fit_faces == int((~interior).sum())
    # the boxes were appended after the car: one range of the input's own faces
    assert [list(r) for r in inter["interior_ranges"]] == [[mesh.n_faces - 960, mesh.n_faces]]
    assert inter["ranges_complete"] is True


def test_index_ranges() -> None:
    from lineup.fit.outer import index_ranges

    assert index_ranges(np.array([7, 1, 2, 3, 9, 8])) == ([(1, 4), (7, 10)], True)
    assert index_ranges(np.array([], dtype=int)) == ([], True)
    assert index_ranges(np.arange(0, 10, 2), limit=2) == ([(0, 1), (2, 3)], False)


def test_a_glb_scene_names_its_bodies_and_they_survive_into_the_outer_skin(car) -> None:
    import trimesh

    from lineup.meshio import load_mesh

    engine = messy.interior_parts(car, ("engine",))
    scene = trimesh.Scene()
    scene.add_geometry(car.to_trimesh(), node_name="shell", geom_name="shell-mesh")
    scene.add_geometry(engine.to_trimesh(), node_name="engine-block", geom_name="block")
    mesh = load_mesh(scene.export(file_type="glb"), "glb")
    runs = {r["name"]: r["faces"] for r in mesh.metadata["bodies"]}
    assert runs == {"shell": car.n_faces, "engine-block": engine.n_faces}
    skin = outer_skin(mesh.vertices, mesh.faces, "visibility",
                      *body_labels(mesh.metadata, mesh.n_faces))
    by_body = {b["body"]: b["interior_faces"] for b in skin.report.bodies}
    assert by_body == {"shell": 0, "engine-block": engine.n_faces}
