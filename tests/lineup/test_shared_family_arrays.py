"""What a line-up's members share is written and hashed once (issue 22).

A family's members have one connectivity: the line-up GLB holds one indices accessor
that every member's primitive refers to, and a face array that several meshes share
(a family read from the store) is hashed once for its topology id.
"""

from __future__ import annotations

import gc

import numpy as np

from lineup import cars
from lineup import mesh as mesh_mod
from lineup.gltf import lineup_to_glb, read_glb_json, read_lineup_glb
from lineup.mesh import LineupMember, Mesh, shared_topology_id, topology_id
from tests.gltf_validator import assert_valid_glb


def _members(copies: bool) -> list[LineupMember]:
    family = cars.prototype_family()
    first = next(iter(family.values()))
    out = []
    for i, (name, m) in enumerate(family.items()):
        faces = first.faces.copy() if copies else first.faces
        moved = Mesh(m.vertices + 1e-3 * i, faces, name)
        out.append(LineupMember(name, moved, m, {"i": i}))
    return out


def test_a_line_up_glb_writes_its_members_indices_once() -> None:
    for copies in (False, True):  # the same array, or equal arrays (the CLI's files)
        members = _members(copies)
        glb = lineup_to_glb(members, displacement_colors=True)
        doc = read_glb_json(glb)
        indices = {p["indices"] for m in doc["meshes"] for p in m["primitives"]}
        assert len(indices) == 1
        assert len([v for v in doc["bufferViews"] if v.get("target") == 34963]) == 1
        back, _ = read_lineup_glb(glb)
        for m, b in zip(members, back, strict=True):
            assert np.array_equal(b.mesh.faces, m.mesh.faces)
            assert np.array_equal(b.mesh.vertices, m.mesh.vertices.astype(np.float32))
        assert_valid_glb(glb, allow_warnings=False)


def test_other_connectivities_keep_their_own_indices() -> None:
    members = _members(False)
    other = members[1].mesh
    members[1] = LineupMember("flipped", Mesh(other.vertices, other.faces[:, ::-1], "flipped"),
                              None, {})
    doc = read_glb_json(lineup_to_glb(members))
    assert len({p["indices"] for m in doc["meshes"] for p in m["primitives"]}) == 2


def test_a_shared_face_array_is_hashed_once(monkeypatch) -> None:
    calls = []
    real = mesh_mod.topology_id
    monkeypatch.setattr(mesh_mod, "topology_id", lambda f, n: calls.append(1) or real(f, n))
    monkeypatch.setattr(mesh_mod, "SHARED_TOPOLOGY_MIN_BYTES", 0)
    F = np.random.default_rng(0).integers(0, 500, (2000, 3))
    V = np.zeros((500, 3))
    a, b = Mesh(V, F), Mesh(V + 1.0, F)
    assert a.faces is b.faces
    assert a.topology_id == b.topology_id == topology_id(F, 500)
    assert len(calls) == 1
    # an equal copy is hashed again (only the identity is remembered), to the same id
    assert Mesh(V, F.copy()).topology_id == a.topology_id and len(calls) == 2
    # another vertex count is another topology
    assert shared_topology_id(a.faces, 501) != a.topology_id
    key = id(a.faces)
    del a, b, F
    gc.collect()
    assert key not in mesh_mod._TOPOLOGY_IDS
