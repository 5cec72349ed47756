"""What each tenant stores: meshes and bytes, counted in Redis, and the storage quotas.

Every tenant mesh record is charged when it is created and refunded when it is deleted,
in the same Lua script as the record itself, so the counts never drift from the
catalogue (and a refused upload writes no record):

    {ns}:storage:{tenant}          hash mesh id -> bytes charged for it
    {ns}:storage-total:{tenant}    the sum of that hash (bytes)

A mesh is charged :func:`mesh_charge` bytes -- its compact decoded size (float32
positions and int32 corners: 12 bytes a vertex, 12 a face), whatever its blob in the
artifact store compresses to (``lineup.store`` stores it compressed, at most about
twice that size) and whatever the file it came from weighed. The blob itself is
content-addressed and may be shared by several tenants; each tenant is charged for
its own record. Built-in meshes are charged to nobody.
"""

from __future__ import annotations

from jobs.store.models import BUILTIN_TENANT, MeshRecord
from jobs.store.part import StorePart, text

#: KEYS: record, tenant's mesh index, storage hash, storage total
#: ARGV: record JSON, mesh id, created-at score, bytes, max bytes, max meshes (0: none)
#: -> 1 created, 0 existed already, -1 over the mesh count, -2 over the bytes
_ADD = """
if redis.call('EXISTS', KEYS[1]) == 1 then return 0 end
local nbytes = tonumber(ARGV[4])
local max_bytes, max_meshes = tonumber(ARGV[5]), tonumber(ARGV[6])
if max_meshes > 0 and redis.call('HLEN', KEYS[3]) >= max_meshes then return -1 end
local used = tonumber(redis.call('GET', KEYS[4]) or '0')
if max_bytes > 0 and used + nbytes > max_bytes then return -2 end
redis.call('SET', KEYS[1], ARGV[1])
redis.call('ZADD', KEYS[2], ARGV[3], ARGV[2])
redis.call('HSET', KEYS[3], ARGV[2], nbytes)
redis.call('INCRBY', KEYS[4], nbytes)
return 1
"""

#: KEYS: record, tenant's mesh index, storage hash, storage total; ARGV: mesh id
_DELETE = """
local n = redis.call('DEL', KEYS[1])
redis.call('ZREM', KEYS[2], ARGV[1])
local b = tonumber(redis.call('HGET', KEYS[3], ARGV[1]) or '0')
if b > 0 then
  redis.call('HDEL', KEYS[3], ARGV[1])
  if tonumber(redis.call('DECRBY', KEYS[4], b)) < 0 then redis.call('SET', KEYS[4], 0) end
end
return n
"""


def mesh_charge(n_vertices: int, n_faces: int) -> int:
    """Bytes a mesh counts against its tenant's storage quota."""
    return 12 * int(n_vertices) + 12 * int(n_faces)


class StorageQuotaExceeded(Exception):  # noqa: N818 - a refusal, raised to the API
    """Storing one more mesh would pass a tenant's quota (``which``: meshes | bytes)."""

    def __init__(self, which: str, used: int, limit: int, needed: int) -> None:
        super().__init__(which)
        self.which, self.used, self.limit, self.needed = which, used, limit, needed


class Storage(StorePart):
    """Per-tenant storage usage and the quota-checked creation of mesh records."""

    def storage_usage(self, tenant: str) -> tuple[int, int]:
        """``(bytes, meshes)`` the tenant's mesh records are charged."""
        pipe = self.r.pipeline(transaction=False)
        pipe.get(self.keys.storage_total(tenant))
        pipe.hlen(self.keys.storage(tenant))
        total, count = pipe.execute()
        return int(text(total) or 0), int(count)

    def add_mesh_within_quota(
        self, rec: MeshRecord, *, max_bytes: int | None, max_meshes: int | None
    ) -> bool:
        """Create the record and charge it in one step; False if it existed already.

        Raises:
            StorageQuotaExceeded: the tenant is at ``max_meshes`` or the mesh would pass
                ``max_bytes`` (nothing is written).
        """
        charge = 0 if rec.tenant == BUILTIN_TENANT else mesh_charge(rec.n_vertices,
                                                                     rec.n_faces)
        if rec.tenant == BUILTIN_TENANT:
            max_bytes = max_meshes = None
        t = rec.tenant
        got = int(self.r.eval(
            _ADD, 4, self.keys.mesh(t, rec.id), self.keys.meshes(t), self.keys.storage(t),
            self.keys.storage_total(t), rec.model_dump_json(), rec.id,
            rec.created_at.timestamp(), charge, max_bytes or 0, max_meshes or 0))
        if got >= 0:
            return got == 1
        used_bytes, used_meshes = self.storage_usage(t)
        if got == -1:
            raise StorageQuotaExceeded("meshes", used_meshes, int(max_meshes or 0), 1)
        raise StorageQuotaExceeded("bytes", used_bytes, int(max_bytes or 0), charge)

    def delete_charged_mesh(self, mesh_id: str, tenant: str) -> bool:
        """Delete a tenant's mesh record and refund its charge."""
        return bool(self.r.eval(
            _DELETE, 4, self.keys.mesh(tenant, mesh_id), self.keys.meshes(tenant),
            self.keys.storage(tenant), self.keys.storage_total(tenant), mesh_id))

    def storage_tenants(self) -> dict[str, tuple[int, int]]:
        """Every tenant with stored meshes: ``{tenant: (bytes, meshes)}`` (metrics)."""
        prefix = self.keys.storage_total("")
        out: dict[str, tuple[int, int]] = {}
        for raw in self.r.scan_iter(match=prefix + "*", count=1000):
            tenant = (text(raw) or "")[len(prefix):]
            if tenant:
                out[tenant] = self.storage_usage(tenant)
        return out
