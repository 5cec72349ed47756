"""The built-in car family: one closed genus-0 template, car-like proportions, smooth
prototypes and style cars whose details are high frequency."""

from __future__ import annotations

import numpy as np
import pytest

from lineup import cars
from lineup.errors import LineupInputError
from lineup.meshio import Mesh, report, validate


@pytest.fixture(scope="module")
def family() -> dict[str, Mesh]:
    return cars.builtin_cars()


def test_names_and_shared_topology(family):
    protos, styles = cars.prototype_family(), cars.style_cars()
    assert list(protos) == ["compact", "sedan", "suv", "sport", "van"]
    assert len(styles) >= 3
    for m in family.values():
        assert m.topology_id == cars.CAR_TOPOLOGY_ID
        assert m.n_vertices == cars.N_VERTICES == (cars.N_RINGS - 1) * cars.N_AROUND + 2
        assert m.faces is cars.template_faces() or np.array_equal(m.faces, cars.template_faces())
    assert len({m.geometry_hash for m in family.values()}) == len(family)  # all different


def test_template_is_a_closed_oriented_sphere(family):
    F = cars.template_faces()
    n = cars.N_VERTICES
    # counts derived from the construction: 2 triangles per quad, a fan at each pole
    assert F.shape[0] == 2 * cars.N_AROUND * (cars.N_RINGS - 2) + 2 * cars.N_AROUND
    edges = np.unique(np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    assert n - len(edges) + len(F) == 2  # Euler characteristic of a sphere
    # every directed edge appears once and its reverse once: closed and consistently oriented
    directed = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    as_set = {tuple(e) for e in directed.tolist()}
    assert len(as_set) == len(directed)
    assert all((b, a) in as_set for a, b in as_set)
    for m in family.values():
        rep = report(m)
        assert rep.watertight and rep.components == 1 and rep.unreferenced_vertices == 0
        validate(m.vertices, m.faces)  # no degenerate or duplicate faces at all
        V = m.vertices
        signed_volume = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]]))
        signed_volume = signed_volume.sum() / 6.0
        assert signed_volume > 0  # outward normals


def test_left_right_mirror_symmetry(family):
    """Vertex j of a ring mirrors to N_AROUND - j: x -> -x maps the car onto itself."""
    j = np.arange(cars.N_AROUND)
    ring_mirror = (cars.N_AROUND - j) % cars.N_AROUND
    mirror = np.concatenate(
        [[0], (1 + np.arange(cars.N_RINGS - 1)[:, None] * cars.N_AROUND + ring_mirror).ravel(),
         [cars.N_VERTICES - 1]]
    )
    for m in family.values():
        # (1e-9 m: the style details use vertex normals summed in floating point)
        np.testing.assert_allclose(m.vertices[mirror], m.vertices * [-1, 1, 1], atol=1e-9)


def test_proportions_are_car_like(family):
    """y up, length along z, front at +z, wheels on the ground; sizes from the specs."""
    for name, m in family.items():
        spec = cars.PROTOTYPE_SPECS.get(name) or cars.STYLE_SPECS[name][0]
        lo, hi = m.bounds
        size = hi - lo
        assert size[2] > 2.0 * size[0] and size[2] > 2.0 * size[1]
        assert size[2] == pytest.approx(spec.length, abs=0.12)
        bulge = 0.0  # details that stand out of the flanks widen a style car
        if name in cars.STYLE_SPECS:
            det = cars.STYLE_SPECS[name][1]
            bulge = max(det.flare, det.skirt, det.character_line)
        assert 2 * spec.half_width - 0.1 < size[0] < 2 * spec.half_width + 2 * bulge + 0.05
        assert lo[1] == pytest.approx(0.0, abs=0.02)  # tyres touch the ground
        assert hi[1] == pytest.approx(spec.roof, abs=0.12)
    h = {n: family[n].bounds[1, 1] for n in cars.PROTOTYPE_NAMES}
    assert h["sport"] < h["sedan"] < h["suv"] < h["van"]
    assert family["compact"].bounds[1, 2] - family["compact"].bounds[0, 2] < (
        family["sedan"].bounds[1, 2] - family["sedan"].bounds[0, 2])


def test_wheels_share_rings_across_the_family(family):
    """The landmark map puts the same rings over the axles of every car."""
    rings = {}
    for name in cars.PROTOTYPE_NAMES:
        spec = cars.PROTOTYPE_SPECS[name]
        z = family[name].vertices[1:-1:cars.N_AROUND, 2]
        za = spec.length / 2 - spec.front_overhang
        rings[name] = int(np.argmin(np.abs(z - za)))
        assert np.min(np.abs(z - za)) < 0.05
    assert len(set(rings.values())) == 1


def test_deterministic_and_cached():
    a = cars.car("gt")
    assert cars.car("gt").vertices is a.vertices  # in-process cache
    cars._car_vertices.cache_clear()
    b = cars.car("gt")
    assert b.vertices is not a.vertices
    np.testing.assert_array_equal(a.vertices, b.vertices)
    assert a.geometry_hash == b.geometry_hash
    with pytest.raises(ValueError):
        b.vertices[0, 0] = 1.0  # callers cannot corrupt the cache


def test_unknown_car():
    with pytest.raises(LineupInputError) as ei:
        cars.car("tractor")
    assert ei.value.code == "unknown-car"


def test_part_labels_and_matching(family):
    for name, m in family.items():
        lab = cars.part_labels(name)
        assert lab.shape == (m.n_vertices,)
        counts = np.bincount(lab, minlength=5)
        assert all(counts > 20), (name, counts)
        tyres = m.vertices[(lab == cars.PART_TYRE) | (lab == cars.PART_RIM)]
        assert tyres[:, 1].max() < 2.1 * (cars.PROTOTYPE_SPECS.get(name)
                                         or cars.STYLE_SPECS[name][0]).wheel_radius
        glass = m.vertices[lab == cars.PART_GLASS]
        assert glass[:, 1].min() > tyres[:, 1].max()
        assert cars.match_builtin(m) == name
    moved = family["sedan"].with_vertices(family["sedan"].vertices + 1e-3)
    assert cars.match_builtin(moved) is None


@pytest.mark.slow
def test_style_details_are_high_frequency():
    """The paper's style band [100, ...) must carry the details: the low-pass of the
    detail field (style car minus its own smooth base) over the first 100 modes of the
    base keeps < 25 % of it (M-norm); the rest lies above mode 100."""
    from lineup.spectral import compute_basis
    from lineup.spectral.mixing import lowpass

    spec, _ = cars.STYLE_SPECS["gt"]
    Vb, _, _ = cars._assemble(spec)
    base = Mesh(Vb, cars.template_faces(), "gt-base")
    basis = compute_basis(base, 100)
    D = cars.car("gt").vertices - Vb
    assert np.abs(D).max() > 0.03  # details of several centimetres
    low = lowpass(basis, D, 100)
    m = basis.mass[:, None]
    frac = np.sqrt(np.sum(m * low**2) / np.sum(m * D**2))
    assert frac < 0.25
