"""A mesh's catalogue record and stored blob, made where the mesh is.

:func:`prepare_mesh` turns a parsed mesh into what the catalogue keeps of it: the
record (tenant-scoped id, geometry hash, topology id, counts, bounds and topology
report, the repair report, a CAD file's tessellation report) and the blob in the
artifact store (:func:`lineup.store.put_mesh`), written only when the tenant's
storage budget, read before the parse, has room for it.

It is the ``finish`` of :func:`lineup.meshio.ingest_mesh`: a file that the API parses
in the memory-capped child (large, or whose counts estimate a large parse: 300 nodes
instancing one 6082-vertex car are 1.82 M vertices in 234 KB) is hashed, reported,
repaired on paper, encoded and stored *in that child*, and the API process receives
only the :class:`PreparedMesh` (about a kilobyte): it never holds the arrays (issue
20: that upload took the API to +696 MB RSS, against a bound of 4 x the upload + 200
MB). The child opens the store from :attr:`lineup.store.ArtifactStore.location`;
:func:`jobs.catalog.add_prepared` then registers the record (``SET NX``, the quota
checked again atomically) without touching an array.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from typing import Any

from jobs.config import Settings
from jobs.store import (
    BUILTIN_TENANT,
    JobStore,
    MeshRecord,
    StorageQuotaExceeded,
    mesh_charge,
    mesh_id_for,
)
from lineup.mesh import Mesh
from lineup.meshio import repair_mesh, report
from lineup.store import ArtifactStore, mesh_key, open_store, put_mesh

log = logging.getLogger("lineup.jobs.uploads")

#: What the repair report's working arrays cost, per face (measured: 1.7 GB of peak RSS
#: for the 3.65 M faces of the 300-instance GLB, ~0.48 KB a face).
REPAIR_REPORT_BYTES_PER_FACE = 512


def repair_report_max_faces(memory_bytes: int) -> int:
    """The most faces whose repair report fits in half of ``memory_bytes`` (the other
    half: the mesh itself, the file and what the parse left behind)."""
    return memory_bytes // (2 * REPAIR_REPORT_BYTES_PER_FACE)


@dataclass(frozen=True)
class StorageBudget:
    """A tenant's storage use and quotas, read before an upload is parsed: whoever
    prepares the mesh (the parse child, which has no Redis) writes the blob only if it
    fits; the record's creation checks the quotas again, atomically."""

    used_bytes: int
    used_meshes: int
    max_bytes: int
    max_meshes: int

    def refusal(self, n_vertices: int, n_faces: int) -> StorageQuotaExceeded | None:
        """Why a mesh of this size would pass the quotas, or None when it fits."""
        if self.used_meshes >= self.max_meshes:
            return StorageQuotaExceeded("meshes", self.used_meshes, self.max_meshes, 1)
        need = mesh_charge(n_vertices, n_faces)
        if self.used_bytes + need > self.max_bytes:
            return StorageQuotaExceeded("bytes", self.used_bytes, self.max_bytes, need)
        return None


def storage_budget(jobs: JobStore, tenant: str, quota: Settings) -> StorageBudget | None:
    """The tenant's :class:`StorageBudget` under ``quota``'s limits (None: the built-in
    tenant, which has no quota)."""
    if tenant == BUILTIN_TENANT:
        return None
    used_bytes, used_meshes = jobs.storage_usage(tenant)
    return StorageBudget(used_bytes, used_meshes, quota.tenant_max_stored_bytes,
                         quota.tenant_max_meshes)


@dataclass(frozen=True)
class PreparedMesh:
    """A mesh's record, and whether its blob is in the store (False: it would pass the
    tenant's :class:`StorageBudget`, so nothing was written)."""

    record: MeshRecord
    stored: bool


def prepare_mesh(
    mesh: Mesh, *, tenant: str, store: ArtifactStore | str, name: str | None = None,
    budget: StorageBudget | None = None, repair_max_faces: int | None = None,
    repair: dict[str, Any] | None = None, fitted_from: str | None = None,
    fit_report: dict[str, Any] | None = None,
) -> PreparedMesh:
    """The record of ``mesh`` and its blob stored (when ``budget`` allows).

    Parameters
    ----------
    store
        The artifact store, or its :attr:`~lineup.store.ArtifactStore.location` (in
        the parse child, which opens it).
    repair_max_faces
        Make the repair report (:func:`lineup.meshio.repair_mesh`, ``keep_order``: the
        stored mesh is the mesh as uploaded) for a mesh of up to this many faces; a
        larger one, or one whose report runs out of memory, is stored with none (the
        fit or stylization that repairs it reports it). None: ``repair`` as given.

    Raises
    ------
    MeshError
        ``degenerate-faces``: no surface is left once repaired (nothing is stored).
    """
    if repair_max_faces is not None and mesh.n_faces <= repair_max_faces:
        repair = _repair_report(mesh)
    rec = MeshRecord(
        id=mesh_id_for(tenant, mesh.geometry_hash), tenant=tenant,
        name=name or mesh.name or "mesh", key=mesh_key(mesh.geometry_hash),
        geometry_hash=mesh.geometry_hash, topology_id=mesh.topology_id,
        n_vertices=mesh.n_vertices, n_faces=mesh.n_faces,
        report=_report(mesh), fitted_from=fitted_from,
        fit_report=fit_report, cad_report=mesh.metadata.get("cad"), repair=repair,
    )
    fits = budget is None or budget.refusal(mesh.n_vertices, mesh.n_faces) is None
    if fits:
        put_mesh(store if isinstance(store, ArtifactStore) else open_store(store), mesh)
    return PreparedMesh(rec, fits)


def _report(mesh: Mesh) -> dict[str, Any]:
    """The record's ``report``: :func:`lineup.meshio.report`'s fields, and the vertex
    counts of the subdivision levels the face layout shows (``subdivision_vertices``:
    read by the estimates, jobs.estimates' level build, before any job has run)."""
    from lineup.spectral.multilevel import MULTILEVEL_MIN_N, subdivision_layout  # lazy

    out = dataclasses.asdict(report(mesh))
    if mesh.n_vertices > MULTILEVEL_MIN_N:
        out["subdivision_vertices"] = subdivision_layout(mesh.faces)
    return out


def _repair_report(mesh: Mesh) -> dict[str, Any] | None:
    try:
        _, rep = repair_mesh(mesh, keep_order=True)
    except MemoryError:  # the parse child's cap: stored with no report, as above the limit
        log.warning("the repair report of a mesh of %d faces ran out of memory", mesh.n_faces)
        return None
    return rep.model_dump()
