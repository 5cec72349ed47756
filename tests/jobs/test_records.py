"""Job records and the catalogue in the real Redis: CRUD, isolation, atomicity, survival."""

from __future__ import annotations

import threading

import pytest
from redis import Redis

from jobs.config import Settings
from jobs.records import (
    BUILTIN_SET,
    BUILTIN_TENANT,
    JobRecord,
    JobStatus,
    JobStore,
    MeshRecord,
    PrototypeSetRecord,
    body_hash,
    mesh_id_for,
)

pytestmark = pytest.mark.integration


def _job(tenant: str = "tenant-a", kind: str = "mix", **kw: object) -> JobRecord:
    return JobRecord(tenant=tenant, kind=kind, **kw)  # type: ignore[arg-type]


def test_create_get_unknown_and_other_tenant(jobs: JobStore) -> None:
    rec = jobs.create(_job(params={"x": 1}))
    got = jobs.get(rec.id)
    assert got is not None and got.model_dump() == rec.model_dump()
    assert jobs.get(rec.id, "tenant-a") is not None
    # another tenant sees nothing, an unknown id is None (never "pending")
    assert jobs.get(rec.id, "tenant-b") is None
    assert jobs.get("j_doesnotexist") is None
    assert jobs.request_cancel(rec.id, "tenant-b") is None


def test_lifecycle_fields(jobs: JobStore) -> None:
    rec = jobs.create(_job())
    assert rec.status is JobStatus.queued and rec.attempts == 0
    r1 = jobs.mark_running(rec.id, worker="w1")
    assert r1 is not None and r1.status is JobStatus.running and r1.attempts == 1
    assert r1.started_at is not None and r1.worker == "w1"
    r2 = jobs.set_progress(rec.id, 0.25, "eigensolve", {"iteration": 3})
    assert r2 is not None
    assert (r2.progress, r2.stage, r2.info) == (0.25, "eigensolve", {"iteration": 3})
    # out-of-range fractions are clamped, not stored
    assert jobs.set_progress(rec.id, 7.0, "x").progress == 1.0  # type: ignore[union-attr]
    done = jobs.mark_succeeded(rec.id, {"glb": "results/x/lineup.glb"})
    assert done is not None and done.status is JobStatus.succeeded and done.progress == 1.0
    assert done.finished_at is not None and done.finished_at >= done.started_at  # type: ignore[operator]
    # terminal is final: no more progress, no failing, no cancel
    assert jobs.set_progress(rec.id, 0.1, "late").status is JobStatus.succeeded  # type: ignore[union-attr]
    assert jobs.mark_failed(rec.id, {"code": "x"}).status is JobStatus.succeeded  # type: ignore[union-attr]
    assert jobs.request_cancel(rec.id).status is JobStatus.succeeded  # type: ignore[union-attr]
    # a finished record expires (result_ttl_days), a running one does not
    assert 0 < jobs.r.ttl(jobs._job_key(rec.id)) <= jobs.ttl
    other = jobs.create(_job())
    assert jobs.r.ttl(jobs._job_key(other.id)) == -1


def test_list_by_tenant_and_status(jobs: JobStore) -> None:
    t = "tenant-list"
    ids = [jobs.create(_job(t)).id for _ in range(5)]
    jobs.mark_running(ids[1])
    jobs.mark_failed(ids[1], {"code": "boom", "kind": "internal"})
    listed = [r.id for r in jobs.list(t)]
    assert listed == ids[::-1]  # newest first
    assert [r.id for r in jobs.list(t, status="failed")] == [ids[1]]
    assert [r.id for r in jobs.list(t, limit=2)] == ids[::-1][:2]
    assert [r.id for r in jobs.list(t, limit=2, offset=2)] == ids[::-1][2:4]
    assert jobs.list("tenant-nobody") == []


def test_cancel_queued_is_immediate(jobs: JobStore) -> None:
    rec = jobs.create(_job())
    got = jobs.request_cancel(rec.id, "tenant-a")
    assert got is not None and got.status is JobStatus.canceled and got.cancel_requested
    assert jobs.is_cancel_requested(rec.id)
    running = jobs.create(_job())
    jobs.mark_running(running.id)
    got = jobs.request_cancel(running.id)
    # a running job only gets the flag; the worker stops it at its next progress report
    assert got is not None and got.status is JobStatus.running and got.cancel_requested
    assert jobs.is_cancel_requested(running.id)


def test_update_is_atomic_under_concurrency(jobs: JobStore) -> None:
    """8 threads x 25 read-modify-writes each: no update is lost (WATCH/MULTI)."""
    rec = jobs.create(_job(info={"n": 0}))

    def bump() -> None:
        for _ in range(25):
            jobs.update(rec.id, lambda r: r.info.__setitem__("n", r.info["n"] + 1))

    threads = [threading.Thread(target=bump) for _ in range(8)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert jobs.get(rec.id).info["n"] == 200  # type: ignore[union-attr]


def test_records_survive_a_new_connection(jobs: JobStore, wsettings: Settings) -> None:
    """What an API restart sees: a fresh client and store object read the same history."""
    rec = jobs.create(_job("tenant-restart"))
    jobs.mark_running(rec.id)
    jobs.mark_succeeded(rec.id, {"glb": "k"})
    fresh = JobStore(Redis.from_url(wsettings.redis_url), wsettings.namespace)
    got = fresh.get(rec.id)
    assert got is not None and got.status is JobStatus.succeeded and got.result == {"glb": "k"}
    assert [r.id for r in fresh.list("tenant-restart")] == [rec.id]


def test_state_counts_follow_transitions(jobs: JobStore, wsettings: Settings) -> None:
    store = JobStore(jobs.r, wsettings.namespace + "-counts")
    try:
        a, b, c = (store.create(_job(kind="basis")) for _ in range(3))
        store.mark_running(a.id)
        store.mark_running(b.id)
        store.mark_failed(b.id, {"code": "x"})
        assert store.state_counts() == {
            "queued": 1, "running": 1, "succeeded": 0, "failed": 1, "canceled": 0
        }
        store.request_cancel(c.id)
        store.mark_succeeded(a.id, {})
        assert store.state_counts() == {
            "queued": 0, "running": 0, "succeeded": 1, "failed": 1, "canceled": 1
        }
    finally:
        store.purge_namespace()


def test_idempotency_first_writer_wins(jobs: JobStore) -> None:
    h1, h2 = body_hash({"a": 1, "b": [1, 2]}), body_hash({"b": [1, 2], "a": 1})
    assert h1 == h2  # key order does not matter
    assert body_hash({"a": 2}) != h1
    assert jobs.get_idempotency("t1", "key-1") is None
    assert jobs.set_idempotency("t1", "key-1", "j_first", h1) == ("j_first", h1)
    # a second request with the same key gets the first job, whatever it sends
    assert jobs.set_idempotency("t1", "key-1", "j_second", "other") == ("j_first", h1)
    assert jobs.get_idempotency("t1", "key-1") == ("j_first", h1)
    # keys are per tenant
    assert jobs.get_idempotency("t2", "key-1") is None


def test_cache_lookup_is_tenant_scoped(jobs: JobStore) -> None:
    rec = jobs.create(_job("tenant-c", cache_key="ck-1"))
    assert jobs.find_cached("ck-1", "tenant-c") is None  # not succeeded yet
    jobs.mark_running(rec.id)
    jobs.mark_succeeded(rec.id, {"glb": "g"})
    assert jobs.find_cached("ck-1", "tenant-c").id == rec.id  # type: ignore[union-attr]
    assert jobs.find_cached("ck-1", "tenant-d") is None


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
    again = jobs.put_mesh(rec.model_copy(update={"name": "renamed"}))
    assert again.name == "car"
    assert [m.id for m in jobs.list_meshes("tenant-m")] == [mid]
    assert jobs.list_meshes("tenant-m", topology_id="other") == []
    assert jobs.get_mesh(mid, "tenant-n") is None
    assert jobs.delete_mesh(mid, "tenant-m") and jobs.get_mesh(mid, "tenant-m") is None


def test_builtin_set_visible_to_all_tenants(jobs: JobStore) -> None:
    pset = PrototypeSetRecord(
        name=BUILTIN_SET, tenant=BUILTIN_TENANT, members={"a": "m_1"},
        member_keys={"a": "meshes/x.npz"}, topology_id="t", builtin=True,
    )
    jobs.put_prototype_set(pset)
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


def test_tenant_usage_counts_active_jobs_and_their_estimates(jobs: JobStore) -> None:
    tenant = "t-usage"
    a = jobs.create(JobRecord(tenant=tenant, kind="sleep", estimate_s=2.5))
    jobs.create(JobRecord(tenant=tenant, kind="sleep", estimate_s=4.0))
    jobs.create(JobRecord(tenant=tenant, kind="sleep"))  # no estimate: counts 0 s
    assert jobs.tenant_usage(tenant) == (3, 6.5)
    jobs.request_cancel(a.id, tenant)  # a queued job ends at once and frees its share
    assert jobs.tenant_usage(tenant) == (2, 4.0)
    # an entry whose record vanished by another path (a lost key) is pruned, not counted
    ghost = jobs.create(JobRecord(tenant=tenant, kind="sleep", estimate_s=100.0))
    jobs.r.delete(jobs.job_key(ghost.id))
    assert jobs.tenant_usage(tenant) == (2, 4.0)
    assert ghost.id.encode() not in jobs.r.zrange(jobs.active_key(tenant), 0, -1)
