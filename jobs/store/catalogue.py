"""The mesh and prototype-set catalogue: each tenant's records, and the built-in ones.

Records only: the blobs are content-addressed in the artifact store, and registering
a mesh (storing its blob, building its record) is :mod:`jobs.catalog`'s job. Meshes
and sets of :data:`~jobs.store.models.BUILTIN_TENANT` are readable by every tenant.
"""

from __future__ import annotations

from collections.abc import Callable

from redis.client import Pipeline

from jobs.store.models import BUILTIN_TENANT, MeshRecord, PrototypeSetRecord
from jobs.store.part import StorePart, Writes, text


class Catalogue(StorePart):
    """Mesh records and prototype-set records of every tenant."""

    # ---------------------------------------------------------------- meshes
    def put_mesh(self, rec: MeshRecord) -> MeshRecord:
        """Add a mesh record; if the same mesh exists already, return the stored one."""
        return self.add_mesh(rec)[0]

    def add_mesh(self, rec: MeshRecord) -> tuple[MeshRecord, bool]:
        """:meth:`put_mesh`, and whether *this* call created the record (``SET NX``: of
        any number of concurrent identical uploads exactly one gets ``True``)."""
        # no quota here (fits, the built-in set); uploads pass theirs (jobs.store.storage)
        if self.add_mesh_within_quota(rec, max_bytes=None,  # type: ignore[attr-defined]
                                      max_meshes=None):
            return rec, True
        existing = self.get_mesh(rec.id, rec.tenant, builtin=False)
        return (existing if existing is not None else rec), False

    def get_mesh(self, mesh_id: str, tenant: str, *, builtin: bool = True) -> MeshRecord | None:
        """A tenant's mesh; built-in meshes are readable by every tenant."""
        raw = self.r.get(self.keys.mesh(tenant, mesh_id))
        if raw is None and builtin and tenant != BUILTIN_TENANT:
            raw = self.r.get(self.keys.mesh(BUILTIN_TENANT, mesh_id))
        return None if raw is None else MeshRecord.model_validate_json(raw)

    def list_meshes(
        self,
        tenant: str,
        topology_id: str | None = None,
        *,
        include_builtin: bool = False,
        limit: int = 1000,
    ) -> list[MeshRecord]:
        tenants = [tenant] + ([BUILTIN_TENANT] if include_builtin else [])
        out: list[MeshRecord] = []
        for t in tenants:
            ids = [text(i) or "" for i in self.r.zrevrange(self.keys.meshes(t), 0, -1)]
            if not ids:
                continue
            for raw in self.r.mget([self.keys.mesh(t, i) for i in ids]):
                if raw is None:
                    continue
                m = MeshRecord.model_validate_json(raw)
                if topology_id is None or m.topology_id == topology_id:
                    out.append(m)
        return out[:limit]

    def delete_mesh(self, mesh_id: str, tenant: str) -> bool:
        """Remove a tenant's mesh record (the content-addressed blob may be shared and
        stays) and refund its storage charge. Built-in meshes cannot be deleted through
        a tenant."""
        return self.delete_charged_mesh(mesh_id, tenant)  # type: ignore[attr-defined]

    # ---------------------------------------------------------------- prototype sets
    def put_prototype_set(self, rec: PrototypeSetRecord) -> PrototypeSetRecord:
        self.r.set(self.keys.prototype_set(rec.tenant, rec.name), rec.model_dump_json())
        self.r.sadd(self.keys.prototype_sets(rec.tenant), rec.name)
        return rec

    def get_prototype_set(
        self, name: str, tenant: str, *, builtin: bool = True
    ) -> PrototypeSetRecord | None:
        """A tenant's set; the built-in set(s) are visible to everyone (tenant's own first)."""
        raw = self.r.get(self.keys.prototype_set(tenant, name))
        if raw is None and builtin and tenant != BUILTIN_TENANT:
            raw = self.r.get(self.keys.prototype_set(BUILTIN_TENANT, name))
        return None if raw is None else PrototypeSetRecord.model_validate_json(raw)

    def list_prototype_sets(
        self, tenant: str, *, include_builtin: bool = True
    ) -> list[PrototypeSetRecord]:
        tenants = [tenant] + ([BUILTIN_TENANT] if include_builtin and tenant != BUILTIN_TENANT
                              else [])
        out: list[PrototypeSetRecord] = []
        seen: set[str] = set()
        for t in tenants:
            names = sorted(text(n) or "" for n in self.r.smembers(self.keys.prototype_sets(t)))
            for n in names:
                if n in seen:
                    continue
                rec = self.get_prototype_set(n, t, builtin=False)
                if rec is not None:
                    out.append(rec)
                    seen.add(n)
        return out

    def update_prototype_set(
        self, name: str, tenant: str, fn: Callable[[PrototypeSetRecord], None]
    ) -> PrototypeSetRecord | None:
        key = self.keys.prototype_set(tenant, name)

        def step(_: Pipeline, raw: bytes) -> tuple[PrototypeSetRecord, Writes]:
            rec = PrototypeSetRecord.model_validate_json(raw)
            fn(rec)
            return rec, lambda pipe: pipe.set(key, rec.model_dump_json())

        return self.watched(key, step)

    def delete_prototype_set(self, name: str, tenant: str) -> bool:
        n = self.r.delete(self.keys.prototype_set(tenant, name))
        self.r.srem(self.keys.prototype_sets(tenant), name)
        return bool(n)
