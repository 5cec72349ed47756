"""Helpers shared by the routes: tenant-scoped look-ups and record -> public models.

Every look-up takes the tenant: a mesh, set or job of another tenant is answered
exactly like one that does not exist (404 with the same detail), so ids cannot be
probed across tenants.
"""

from __future__ import annotations

from datetime import UTC, datetime
from weakref import WeakKeyDictionary

from fastapi import Depends, Request, Response
from fastapi.concurrency import run_in_threadpool

from jobs.epoch import read_epoch
from jobs.recovery import Kind, has_witness, loss_epoch, reindex_meshes, restore_mesh
from jobs.store import BUILTIN_TENANT, JobRecord, JobStore, MeshRecord, PrototypeSetRecord
from jobs.views import job_public
from lineup.mesh import Mesh
from lineup.naming import unique_names, url_safe_name
from lineup.store import ArtifactStore, get_mesh
from service.api.deps import AppContext, Tenant
from service.core.problems import ApiProblem
from service.models import MeshPublic, PrototypeMember, PrototypeSetPublic

__all__ = ["job_public"]  # the routes' one import of everything job-shaped


def mesh_not_found(mesh_id: str) -> ApiProblem:
    return ApiProblem(404, "mesh-not-found", f"no mesh with id {mesh_id!r}")


#: the artifact store of each app's JobStore (create_app registers it): the look-ups
#: below take only the JobStore, and after a Redis data loss they need the witnesses
_ARTIFACTS: WeakKeyDictionary[JobStore, ArtifactStore] = WeakKeyDictionary()


def register_artifacts(jobs: JobStore, store: ArtifactStore) -> None:
    _ARTIFACTS[jobs] = store


def _lost(jobs: JobStore, code: str, what: str) -> ApiProblem:
    """410 ``code`` for ``what`` lost with Redis' data (the caller found its witness)."""
    epoch = loss_epoch(jobs, _ARTIFACTS.get(jobs))
    lost_at = _iso(epoch.lost_at) if epoch is not None else None
    return ApiProblem(
        410, code, f"{what} was created before the service's Redis lost its data (noticed "
        f"at {lost_at}); its record is gone: create it again", data_lost_at=lost_at)


def resolve_mesh(jobs: JobStore, tenant: str, mesh_id: str) -> MeshRecord:
    """The tenant's (or a built-in) mesh record; 404 problem otherwise.

    After a Redis data loss a mesh whose witness and blob are in the artifact store is
    re-indexed on the way (:mod:`jobs.recovery`); one whose blob is gone is 410
    ``mesh-lost``.
    """
    rec = jobs.get_mesh(mesh_id, tenant) if _plausible_id(mesh_id) else None
    if rec is None and _plausible_id(mesh_id):
        store = _ARTIFACTS.get(jobs)
        if store is not None and loss_epoch(jobs, store) is not None:
            back = restore_mesh(jobs, store, tenant, mesh_id)
            if back == "lost":
                raise _lost(jobs, "mesh-lost", f"mesh {mesh_id}")
            if isinstance(back, MeshRecord):
                return back
    if rec is None:
        raise mesh_not_found(mesh_id)
    return rec


def _plausible_id(s: str) -> bool:
    return 0 < len(s) <= 64 and all(c.isalnum() or c in "_-" for c in s)


def load_record_mesh(store: ArtifactStore, rec: MeshRecord) -> Mesh:
    """The parsed mesh of a record (float64 exactly as uploaded), wearing what it was
    uploaded with (UVs, materials, textures: a GLB download keeps them) and its bodies."""
    try:
        mesh = get_mesh(store, rec.key)
    except KeyError:
        raise ApiProblem(
            410, "mesh-data-missing", f"the data of mesh {rec.id!r} is no longer in the store"
        ) from None
    return mesh.with_vertices(mesh.vertices, name=rec.name)  # the record's name


def mesh_public(rec: MeshRecord) -> MeshPublic:
    r = rec.report
    return MeshPublic(
        id=rec.id,
        name=rec.name,
        n_vertices=rec.n_vertices,
        n_faces=rec.n_faces,
        topology_id=rec.topology_id,
        bounds=r.get("bounds", [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
        watertight=bool(r.get("watertight", False)),
        components=int(r.get("components", 1)),
        boundary_edges=int(r.get("boundary_edges", 0)),
        non_manifold_edges=int(r.get("non_manifold_edges", 0)),
        unreferenced_vertices=int(r.get("unreferenced_vertices", 0)),
        builtin=rec.tenant == BUILTIN_TENANT,
        created_at=rec.created_at,
        fitted_from=rec.fitted_from,
        fit_report=rec.fit_report,
        cad_report=rec.cad_report,
        repair=rec.repair,
        links={
            "self": f"/v1/meshes/{rec.id}",
            "download": f"/v1/meshes/{rec.id}/download?format=glb",
        },
    )


def resolve_set(jobs: JobStore, tenant: str, name: str) -> PrototypeSetRecord:
    rec = jobs.get_prototype_set(name, tenant) if _plausible_id(name) else None
    if rec is None and _plausible_id(name) and _witnessed(jobs, tenant, "prototype-sets", name):
        raise _lost(jobs, "prototype-set-lost", f"prototype set {name!r}")
    if rec is None:
        raise ApiProblem(404, "prototype-set-not-found", f"no prototype set named {name!r}")
    return rec


def set_public(rec: PrototypeSetRecord) -> PrototypeSetPublic:
    return PrototypeSetPublic(
        name=rec.name,
        builtin=rec.builtin or rec.tenant == BUILTIN_TENANT,
        topology_id=rec.topology_id,
        members=[PrototypeMember(name=n, mesh_id=m) for n, m in rec.members.items()],
        basis_status=rec.basis_status,
        basis_job_id=rec.basis_job_id,
        basis_k=rec.basis_k,
        created_at=rec.created_at,
        links={"self": f"/v1/prototype-sets/{rec.name}"},
    )


def resolve_job(jobs: JobStore, tenant: str, job_id: str) -> JobRecord:
    rec = jobs.get(job_id, tenant) if _plausible_id(job_id) else None
    if rec is None:
        epoch = read_epoch(jobs) if _plausible_id(job_id) else None
        if epoch is not None and epoch.lost_job(job_id):
            lost_at = _iso(epoch.lost_at)
            raise ApiProblem(
                410, "job-lost",
                f"job {job_id} was created before the service's Redis lost its data "
                f"(noticed at {lost_at}); its record is gone: submit it again",
                data_lost_at=lost_at,
            )
        raise ApiProblem(404, "job-not-found", f"no job with id {job_id!r}")
    return rec


def _witnessed(jobs: JobStore, tenant: str, kind: Kind, name: str) -> bool:
    """A resource of ``kind`` that was lost with Redis' data (its witness remains)."""
    store = _ARTIFACTS.get(jobs)
    return (store is not None and loss_epoch(jobs, store) is not None
            and has_witness(store, jobs.ns, tenant, kind, name))


def lost_resource(jobs: JobStore, tenant: str, kind: Kind, name: str, code: str,
                  what: str) -> ApiProblem | None:
    """The 410 of a resource lost with Redis' data, ``None`` if it never existed."""
    return _lost(jobs, code, what) if _witnessed(jobs, tenant, kind, name) else None


async def data_loss_header(request: Request, response: Response, tenant: Tenant) -> None:
    """On lists: ``Lineup-Data-Lost-At`` once this namespace's Redis lost its data, so a
    short or empty list says why (meshes are re-indexed from the store first)."""
    ctx: AppContext = request.app.state.ctx
    store = _ARTIFACTS.get(ctx.jobs)
    epoch = await run_in_threadpool(loss_epoch, ctx.jobs, store)
    if epoch is None:
        return
    response.headers["Lineup-Data-Lost-At"] = _iso(epoch.lost_at) or ""
    if store is not None and request.url.path.rstrip("/").endswith("/v1/meshes"):
        await run_in_threadpool(reindex_meshes, ctx.jobs, store, tenant, epoch)


DataLossHeader = Depends(data_loss_header)


def _iso(t: float | None) -> str | None:
    return None if t is None else datetime.fromtimestamp(t, UTC).isoformat()


def member_names(recs: list[MeshRecord]) -> dict[str, MeshRecord]:
    """Member names from mesh names, made unique and URL-safe (``sedan``, ``sedan-2``)."""
    names = unique_names([r.name for r in recs], url_safe_name)
    return dict(zip(names, recs, strict=True))
