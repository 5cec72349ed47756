"""lineup.fit.materials: which input material each region of a fitted car came from.

Known answers: a template fitted onto itself finds each face's own index (under any
face order of the input), its area shares are the input's own, and a symmetric car
painted left / right reports half and half up to the faces near the mid-plane.
"""

from __future__ import annotations

import numpy as np
import pytest

from lineup import cars
from lineup.fit import fit_mesh, synthetic
from lineup.fit.frame import Similarity
from lineup.fit.materials import input_materials, source_faces
from lineup.fit.surface import face_normals
from lineup.mesh import Mesh
from lineup.surface import Material, Surface, with_surface

IDENTITY = Similarity(np.eye(3), 1.0, np.zeros(3))
PAINT, GLASS = Material("paint", (0.7, 0.1, 0.1, 1.0)), Material("glass", (0.2, 0.3, 0.4, 0.3))


@pytest.fixture(scope="module")
def sedan() -> Mesh:
    return cars.prototype_family()["sedan"]


def _painted(mesh: Mesh, glass: np.ndarray) -> Mesh:
    return with_surface(mesh, Surface(mesh.n_faces, materials=(PAINT, GLASS),
                                      face_material=glass.astype(np.int32)))


def test_each_fitted_face_finds_its_own_face_in_any_face_order(sedan: Mesh) -> None:
    perm = np.random.default_rng(5).permutation(sedan.n_faces)
    shuffled = Mesh(sedan.vertices, sedan.faces[perm], "shuffled")
    found = source_faces(shuffled, IDENTITY, sedan.vertices, sedan.faces)
    # input face j is template face perm[j]: template face i is input face argsort(perm)[i]
    np.testing.assert_array_equal(found, np.argsort(perm))


def test_area_shares_of_a_self_fit_are_the_inputs(sedan: Mesh) -> None:
    centroid_x = sedan.vertices[sedan.faces].mean(axis=1)[:, 0]
    glass = centroid_x > 0.3
    rep = input_materials(_painted(sedan, glass), sedan, IDENTITY, sedan.vertices)
    _, area = face_normals(sedan.vertices, sedan.faces)
    assert rep["materials"] == [
        {"material": "paint", "faces": int((~glass).sum()),
         "area_fraction": pytest.approx(area[~glass].sum() / area.sum(), rel=1e-12)},
        {"material": "glass", "faces": int(glass.sum()),
         "area_fraction": pytest.approx(area[glass].sum() / area.sum(), rel=1e-12)},
    ]
    assert "parts" not in rep  # the template names no parts


def test_each_template_part_gets_its_dominant_input_material(sedan: Mesh) -> None:
    centroid_x = sedan.vertices[sedan.faces].mean(axis=1)[:, 0]
    # template parts: the left and right halves
    part = (centroid_x > 0).astype(np.int32)
    template = with_surface(sedan, Surface(sedan.n_faces, parts=("left", "right"),
                                           face_part=part))
    everything_glass = _painted(sedan, np.ones(sedan.n_faces, bool))
    rep = input_materials(everything_glass, template, IDENTITY, sedan.vertices)
    assert rep["parts"] == {"left": "glass", "right": "glass"}
    rep = input_materials(_painted(sedan, centroid_x < 0), template, IDENTITY, sedan.vertices)
    assert rep["parts"] == {"left": "glass", "right": "paint"}


def test_an_input_without_materials_reports_none(sedan: Mesh) -> None:
    assert input_materials(sedan, sedan, IDENTITY, sedan.vertices) == {}


@pytest.mark.slow
def test_a_fit_reports_a_left_right_paint_of_a_symmetric_car(sedan: Mesh) -> None:
    """Through fit_mesh: the sedan shuffled, Z-up, in mm, painted by the side of the
    mid-plane (input axis 1 is the template's x: :data:`synthetic.ZUP_ROTATION`)."""
    fam = cars.prototype_family()
    case = synthetic.remesh(sedan, "shuffle,zup_mm")
    V = case.mesh.vertices
    mid = 0.5 * (V[:, 1].min() + V[:, 1].max())
    left = V[case.mesh.faces].mean(axis=1)[:, 1] < mid
    r = fit_mesh(_painted(case.mesh, left), sedan, list(fam.values()))
    rep = r.report.input_materials
    shares = {m["material"]: m["area_fraction"] for m in rep["materials"]}
    assert sum(m["faces"] for m in rep["materials"]) == sedan.n_faces
    assert shares["paint"] + shares["glass"] == pytest.approx(1.0, abs=1e-12)
    # the car is mirror-symmetric (x in [-0.9, 0.9]): half its area each side, up to the
    # faces a fit within two mean edge lengths of the mid-plane may put on either side
    Y, F = r.mesh.vertices, r.mesh.faces
    _, area = face_normals(Y, F)
    edge = np.linalg.norm(Y[F[:, [1, 2, 0]]] - Y[F], axis=2).mean()
    near = np.abs(Y[F].mean(axis=1)[:, 0]) < 2 * edge
    slack = area[near].sum() / area.sum()
    assert abs(shares["glass"] - 0.5) <= 0.5 * slack + 1e-9
    assert r.mesh.metadata["fit_report"]["input_materials"] == rep
