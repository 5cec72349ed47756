"""The mesh and prototype-set catalogue: tenants, the built-in tenant, updates."""

from __future__ import annotations

import pytest

from jobs.store import (
    BUILTIN_SET,
    BUILTIN_TENANT,
    JobStore,
    MeshRecord,
    PrototypeSetRecord,
    mesh_id_for,
)

pytestmark = pytest.mark.integration


def test_mesh_catalogue(jobs: JobStore) -> None:
    gh = "g" * 40
    mid = mesh_id_for("tenant-m", gh)
    assert mid.startswith("m_") and len(mid) == 22
    assert mesh_id_for("tenant-n", gh) != mid  # ids do not leak across tenants
    rec = MeshRecord(
        id=mid, tenant="tenant-m", name="car", key=f"meshes/{gh}.npz", geometry_hash=gh,
        topology_id="t1", n_vertices=3, n_faces=1,
    )
    assert jobs.put_mesh(rec).name == "car"
    # the same mesh again keeps the first record (same id, first name)
    again, created = jobs.add_mesh(rec.model_copy(update={"name": "renamed"}))
    assert again.name == "car" and not created
    assert [m.id for m in jobs.list_meshes("tenant-m")] == [mid]
    assert jobs.list_meshes("tenant-m", topology_id="other") == []
    assert jobs.get_mesh(mid, "tenant-n") is None
    assert jobs.delete_mesh(mid, "tenant-m") and jobs.get_mesh(mid, "tenant-m") is None


def test_builtin_set_visible_to_all_tenants(jobs: JobStore) -> None:
    builtin = PrototypeSetRecord(
        name=BUILTIN_SET, tenant=BUILTIN_TENANT, members={"a": "m_1"},
        member_keys={"a": "meshes/x.npz"}, topology_id="t", builtin=True,
    )
    jobs.put_prototype_set(builtin)
    own = PrototypeSetRecord(
        name="mine", tenant="tenant-p", members={}, member_keys={}, topology_id="t"
    )
    jobs.put_prototype_set(own)
    assert jobs.get_prototype_set(BUILTIN_SET, "tenant-p") is not None
    assert jobs.get_prototype_set("mine", "tenant-q") is None
    names = [p.name for p in jobs.list_prototype_sets("tenant-p")]
    assert names == ["mine", BUILTIN_SET]
    got = jobs.update_prototype_set(
        "mine", "tenant-p", lambda p: setattr(p, "basis_status", "ready")
    )
    assert got is not None and jobs.get_prototype_set("mine", "tenant-p").basis_status == "ready"  # type: ignore[union-attr]
    # stored under the glossary's names
    assert jobs.r.exists(jobs.keys.prototype_set("tenant-p", "mine"))
    assert jobs.delete_prototype_set("mine", "tenant-p")
    assert [p.name for p in jobs.list_prototype_sets("tenant-p")] == [BUILTIN_SET]
