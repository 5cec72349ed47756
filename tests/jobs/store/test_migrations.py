"""The one-time move of layout-1 keys (``pset``) to the glossary's names."""

from __future__ import annotations

import pytest

from jobs.store import JobStore, PrototypeSetRecord
from jobs.store.keys import LAYOUT_VERSION

pytestmark = pytest.mark.integration


def _legacy_set(store: JobStore, tenant: str, name: str) -> PrototypeSetRecord:
    """A set as layout 1 stored it."""
    rec = PrototypeSetRecord(name=name, tenant=tenant, members={"a": "m_1"},
                             member_keys={"a": "meshes/a.npz"}, topology_id="t")
    store.r.set(f"{store.ns}:pset:{tenant}:{name}", rec.model_dump_json())
    store.r.sadd(f"{store.ns}:psets:{tenant}", name)
    return rec


def test_legacy_prototype_set_keys_are_renamed_once(own_store: JobStore) -> None:
    store = own_store
    old = _legacy_set(store, "tenant-old", "cars")
    assert store.layout_version() == 1 and store.get_prototype_set("cars", "tenant-old") is None
    assert store.migrate_keys() == 2  # the record and the name set
    assert store.layout_version() == LAYOUT_VERSION
    assert store.get_prototype_set("cars", "tenant-old") == old
    assert [p.name for p in store.list_prototype_sets("tenant-old", include_builtin=False)] \
        == ["cars"]
    assert not store.r.keys(f"{store.ns}:pset*")
    # idempotent: a second start finds the layout current and touches nothing
    _legacy_set(store, "tenant-late", "vans")
    assert store.migrate_keys() == 0


def test_a_set_written_by_new_code_first_wins_and_names_merge(own_store: JobStore) -> None:
    """Processes of both layouts briefly side by side: the new record is kept, the
    name sets are merged, nothing is lost."""
    store = own_store
    _legacy_set(store, "t", "cars")
    _legacy_set(store, "t", "vans")
    newer = PrototypeSetRecord(name="cars", tenant="t", members={}, member_keys={},
                               topology_id="t2", basis_status="ready")
    store.put_prototype_set(newer)
    assert store.migrate_keys() == 3  # two records (one dropped for the newer), one set
    assert store.get_prototype_set("cars", "t") == newer
    assert {p.name for p in store.list_prototype_sets("t", include_builtin=False)} \
        == {"cars", "vans"}
