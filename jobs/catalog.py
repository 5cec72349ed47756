"""The mesh and prototype-set catalogue: registering meshes and sets, and the built-in set.

Shared by the API (uploads, ``POST /v1/prototype-sets``) and the workers (the built-in
car family is registered when a worker starts). Mesh blobs are content-addressed in
the artifact store (:func:`lineup.store.put_mesh`); the ids users see are scoped by
tenant (:func:`jobs.store.mesh_id_for`), so the same file uploaded twice is one
mesh, and ids say nothing across tenants.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from typing import Any

from jobs.config import Settings, get_settings
from jobs.dispatch import submit
from jobs.recovery import write_mesh_witness
from jobs.runtime import get_job_store, get_store
from jobs.store import (
    BUILTIN_SET,
    BUILTIN_TENANT,
    JobRecord,
    JobStatus,
    JobStore,
    MeshRecord,
    PrototypeSetRecord,
    StorageQuotaExceeded,
    mesh_charge,
    mesh_id_for,
)
from jobs.uploads import PreparedMesh, StorageBudget, prepare_mesh, storage_budget
from lineup.errors import LineupInputError, TopologyMismatchError
from lineup.mesh import Mesh
from lineup.store import ArtifactStore

log = logging.getLogger("lineup.jobs.catalog")


def register_mesh(
    jobs: JobStore, store: ArtifactStore, tenant: str, mesh: Mesh, name: str | None = None,
    *, fitted_from: str | None = None, fit_report: dict[str, Any] | None = None,
) -> MeshRecord:
    """Store the mesh blob and its catalogue record; the same mesh again -> same record.

    ``fitted_from`` / ``fit_report``: a mesh made by a fit job (the source mesh id and
    the quality report).
    """
    return add_mesh(jobs, store, tenant, mesh, name, fitted_from=fitted_from,
                    fit_report=fit_report)[0]


class StorageQuotaError(LineupInputError):
    """One more mesh would pass the tenant's storage quota (413 bytes, 429 meshes)."""

    code = "storage-quota-exceeded"
    status = 413


def _quota_error(exc: StorageQuotaExceeded) -> StorageQuotaError:
    if exc.which == "meshes":
        err = StorageQuotaError(
            f"this tenant has {exc.used} meshes stored, the most it may (the mesh quota, "
            f"LINEUP_TENANT_MAX_MESHES = {exc.limit}); delete meshes it no longer needs "
            "(DELETE /v1/meshes/{id}) and upload again",
            code="mesh-quota-exceeded", quota="meshes", used=exc.used, limit=exc.limit)
        err.status = 429
        return err
    return StorageQuotaError(
        f"this mesh needs {exc.needed} bytes of storage and this tenant uses {exc.used} of "
        f"its {exc.limit} (the storage quota, LINEUP_TENANT_MAX_STORED_BYTES); delete "
        "meshes it no longer needs (DELETE /v1/meshes/{id}) and upload again",
        quota="bytes", used=exc.used, limit=exc.limit, needed=exc.needed)


def add_mesh(
    jobs: JobStore, store: ArtifactStore, tenant: str, mesh: Mesh, name: str | None = None,
    *, fitted_from: str | None = None, fit_report: dict[str, Any] | None = None,
    cad_report: dict[str, Any] | None = None, repair: dict[str, Any] | None = None,
    quota: Settings | None = None,
) -> tuple[MeshRecord, bool]:
    """:func:`register_mesh`, and whether this call created the record (exactly one of
    concurrent identical uploads does: the API's one 201). ``cad_report``: a mesh
    tessellated from STEP / IGES (:func:`lineup.cad.tessellate`'s report); ``repair``:
    :func:`lineup.meshio.repair_mesh`'s report on the mesh as stored.

    ``quota``: the settings whose storage quotas (``tenant_max_stored_bytes``,
    ``tenant_max_meshes``) the new record must fit (an upload); a refusal is a
    :class:`StorageQuotaError` and stores nothing. (The API's uploads prepare the
    record where the mesh was parsed, :mod:`jobs.uploads`, and call
    :func:`add_prepared`; this is the same for a mesh in this process.)
    """
    budget = storage_budget(jobs, tenant, quota) if quota is not None else None
    if budget is not None:
        # before the blob is written: a repeat upload is the record it made
        existing = jobs.get_mesh(mesh_id_for(tenant, mesh.geometry_hash), tenant,
                                 builtin=False)
        if existing is not None:
            return existing, False
    prepared = prepare_mesh(mesh, tenant=tenant, store=store, name=name, budget=budget,
                            repair=repair, fitted_from=fitted_from, fit_report=fit_report)
    if cad_report is not None:
        prepared = PreparedMesh(prepared.record.model_copy(update={"cad_report": cad_report}),
                                prepared.stored)
    return add_prepared(jobs, store, prepared, quota=quota, budget=budget)


def add_prepared(
    jobs: JobStore, store: ArtifactStore, prepared: PreparedMesh, *,
    quota: Settings | None = None, budget: StorageBudget | None = None,
) -> tuple[MeshRecord, bool]:
    """Register a record :func:`jobs.uploads.prepare_mesh` made (in the parse child or
    here; its blob is stored already), without any array: ``(record, created)``, where
    exactly one of concurrent identical uploads creates it (``SET NX``).

    ``quota`` / ``budget``: an upload's, as :func:`add_mesh` says; a repeat upload is
    the existing record (200) even at the quota, a new one past the budget the prepared
    mesh was given (its blob then not written) or past the quotas now (checked with
    the creation, atomically) a :class:`StorageQuotaError`.
    """
    rec = prepared.record
    if quota is None:
        out = jobs.add_mesh(rec)
        if out[1]:
            write_mesh_witness(store, jobs.ns, out[0])
        return out
    if rec.tenant != BUILTIN_TENANT:
        existing = jobs.get_mesh(rec.id, rec.tenant, builtin=False)
        if existing is not None:
            return existing, False
    if not prepared.stored:
        refusal = budget.refusal(rec.n_vertices, rec.n_faces) if budget else None
        raise _quota_error(refusal or StorageQuotaExceeded(
            "bytes", 0, quota.tenant_max_stored_bytes, mesh_charge(rec.n_vertices,
                                                                   rec.n_faces)))
    try:
        created = jobs.add_mesh_within_quota(rec, max_bytes=quota.tenant_max_stored_bytes,
                                             max_meshes=quota.tenant_max_meshes)
    except StorageQuotaExceeded as exc:
        raise _quota_error(exc) from None
    if created:
        write_mesh_witness(store, jobs.ns, rec)  # what a later Redis data loss re-indexes
        return rec, True
    existing = jobs.get_mesh(rec.id, tenant=rec.tenant, builtin=False)
    return (existing if existing is not None else rec), False


def create_prototype_set(
    jobs: JobStore,
    tenant: str,
    name: str,
    members: Mapping[str, MeshRecord],
    settings: Settings | None = None,
    *,
    builtin: bool = False,
    compute_bases: bool = True,
) -> tuple[PrototypeSetRecord, JobRecord | None]:
    """Record a named prototype set and queue the job that computes its bases once.

    Raises:
        LineupInputError: no members.
        TopologyMismatchError: members of different connectivity (both ids named).
    """
    s = settings or get_settings()
    if not members:
        raise LineupInputError("a prototype set needs at least one mesh", code="empty-set")
    topo = {m.topology_id for m in members.values()}
    if len(topo) > 1:
        first = next(iter(members.values()))
        other = next(m for m in members.values() if m.topology_id != first.topology_id)
        raise TopologyMismatchError(
            f"prototype set members must share one connectivity: {first.name!r} has "
            f"topology {first.topology_id}, {other.name!r} has {other.topology_id}",
            topology_ids=[first.topology_id, other.topology_id],
        )
    prototype_set = PrototypeSetRecord(
        name=name,
        tenant=tenant,
        members={n: m.id for n, m in members.items()},
        member_keys={n: m.key for n, m in members.items()},
        topology_id=topo.pop(),
        builtin=builtin,
    )
    job = None
    if compute_bases:
        job = JobRecord(
            tenant=tenant,
            kind="prototype-set",
            params={"set": name, "owner": tenant, "k": None},
            inputs={"members": dict(prototype_set.member_keys)},
        )
        _size(job, members, s.prototype_basis_k)
        prototype_set.basis_status = "queued"
        prototype_set.basis_job_id = job.id
    jobs.put_prototype_set(prototype_set)
    if job is not None:
        # the record is a fresh one per set; the bases underneath are cached by content,
        # so a second set with the same meshes costs no eigensolve
        job = submit(jobs, job, s, use_cache=False)
    return prototype_set, job


def _size(job: JobRecord, members: Mapping[str, MeshRecord], k: int) -> None:
    """The set's bases job's time and memory estimates, as the API gives any job (the
    worker caps the job at its memory estimate; without one the cap was the budget)."""
    from jobs.budget import memory_estimate  # lazy: numpy and lineup.spectral
    from jobs.estimates import estimate

    n = max((m.n_vertices for m in members.values()), default=0)
    params = {**job.params, "k": k}
    est = estimate("prototype-set", params, n, members=len(members))
    mem = memory_estimate("prototype-set", params, n, members=len(members))
    job.estimate_s = round(est.seconds, 3) if est is not None else None
    job.memory_estimate_bytes = mem.bytes if mem is not None else None


def ensure_builtin(settings: Settings | None = None) -> PrototypeSetRecord | None:
    """Register the built-in car family as prototype set ``builtin`` (idempotent).

    Also registers the built-in style cars as meshes of the built-in tenant (readable by
    everyone). The bases job is queued unless one is queued, running or done; a lock
    keeps two workers starting at once from doing it twice.
    """
    s = settings or get_settings()
    jobs, store = get_job_store(s), get_store(s)
    jobs.migrate_keys()  # sets stored under an older layout's names are found below
    existing = jobs.get_prototype_set(BUILTIN_SET, BUILTIN_TENANT, builtin=False)
    if existing is not None and existing.basis_job_id:
        job = jobs.get(existing.basis_job_id)
        if job is not None and job.status in (
            JobStatus.queued, JobStatus.running, JobStatus.succeeded
        ):
            return existing
    if not jobs.try_lock("builtin", ttl_seconds=120):
        # another process (a worker starting, another API) is registering it right now:
        # wait for its result, so a caller never goes on as if the set existed
        deadline = time.monotonic() + 60
        while jobs.is_locked("builtin") and time.monotonic() < deadline:
            time.sleep(0.1)
        return jobs.get_prototype_set(BUILTIN_SET, BUILTIN_TENANT, builtin=False)
    try:
        # lazy: lineup.cars pulls in scipy.interpolate (~1-2 s), only needed here
        from lineup.cars import prototype_family, style_cars

        family = prototype_family()
        members = {
            n: register_mesh(jobs, store, BUILTIN_TENANT, m.with_vertices(m.vertices, name=n), n)
            for n, m in family.items()
        }
        try:
            for n, m in style_cars().items():
                register_mesh(jobs, store, BUILTIN_TENANT, m.with_vertices(m.vertices, name=n), n)
        except Exception:  # style cars are a convenience; the set matters
            log.exception("registering the built-in style cars failed")
        prototype_set, job = create_prototype_set(
            jobs, BUILTIN_TENANT, BUILTIN_SET, members, s, builtin=True
        )
        log.info("registered built-in prototype set", extra={"basis_job": job.id if job else None})
        return prototype_set
    finally:
        jobs.unlock("builtin")
