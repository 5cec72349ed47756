"""The computation cache's records, and the bases each tenant prepared.

:func:`jobs.dispatch.submit` looks a new job's computation key up here: a tenant's
succeeded job with the same key answers it at once. The entry is written in the
transaction that ends the job succeeded
(:meth:`~jobs.store.transitions.Transitions.mark_succeeded`) and expires with it.
"""

from __future__ import annotations

from collections.abc import Iterable

from jobs.store.lifecycle import Lifecycle
from jobs.store.models import JobRecord, JobStatus
from jobs.store.part import text


class Cache(Lifecycle):
    """Result-cache look-ups and the per-tenant record of prepared bases."""

    def find_cached(self, cache_key: str, tenant: str) -> JobRecord | None:
        """The tenant's succeeded job with this computation key, if it still exists.

        Scoped by tenant so a reused record never names another tenant's job (the
        eigenbases underneath are shared across tenants by content in BasisCache).
        """
        job_id = text(self.r.get(self.keys.cache(tenant, cache_key)))
        if job_id is None:
            return None
        rec = self.get(job_id, tenant)
        if rec is None or rec.status is not JobStatus.succeeded:
            return None
        return rec

    def mark_prepared(self, tenant: str, mesh_keys: Iterable[str]) -> None:
        """Record that ``tenant`` had bases computed (or found) for these meshes, so
        ``/v1/preview`` readiness reflects only what this tenant prepared -- the basis
        cache underneath is shared by content, which must not become an oracle."""
        keys = [k for k in mesh_keys if isinstance(k, str)]
        if keys:
            self.r.sadd(self.keys.prepared(tenant), *keys)

    def is_prepared(self, tenant: str, mesh_key: str) -> bool:
        return bool(self.r.sismember(self.keys.prepared(tenant), mesh_key))
