"""What survives a Redis data loss: durable witnesses of the catalogue in the artifact store.

A Redis that comes back empty (:mod:`jobs.epoch` notices) took every record with it.
Jobs answer 410 ``job-lost`` from the time their id encodes; the other resources had
nothing to tell a lost id from one that never existed, so they vanished (404, empty
lists) while their blobs stayed in the store. Now every tenant resource leaves a
small witness in the artifact store, which outlives Redis::

    catalogue/{ns}/{tenant}/meshes/{mesh id}.json          the MeshRecord (JSON)
    catalogue/{ns}/{tenant}/prototype-sets/{name}.json     {"name", "created_at"}
    catalogue/{ns}/{tenant}/webhooks/{webhook id}.json     {"id", "created_at"} (no secret)

and after a loss:

* **meshes are re-indexed**: the record comes back from its witness when its blob is
  still in the store (:func:`restore_mesh` on a look-up, :func:`reindex_meshes` once
  per tenant and epoch before a list), charged to the tenant's storage again; a mesh
  whose blob is gone too answers 410 ``mesh-lost``;
* a **prototype set** or **webhook** that has a witness but no record answers 410
  ``prototype-set-lost`` / ``webhook-lost`` (a set names bases and a job that were
  lost with it; a webhook's signing secret is never written outside Redis): create it
  again;
* lists carry ``Lineup-Data-Lost-At`` (the API) so an empty list says why.

A deleted resource's witness is deleted with it (a later loss does not bring it back).
Tenant names that are not key-safe are hashed into the path.
"""

from __future__ import annotations

import hashlib
import json
import logging
import re
import time
from typing import Literal

from jobs.epoch import Epoch, current_epoch, read_epoch
from jobs.store import BUILTIN_TENANT, JobStore, MeshRecord
from lineup.store import ArtifactStore

log = logging.getLogger("lineup.recovery")

Kind = Literal["meshes", "prototype-sets", "webhooks"]
_SAFE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._\-]{0,63}$")


def _segment(s: str) -> str:
    return s if _SAFE.match(s) and ".." not in s else "h-" + hashlib.sha256(
        s.encode()).hexdigest()[:24]


def witness_prefix(ns: str, tenant: str, kind: Kind) -> str:
    return f"catalogue/{_segment(ns)}/{_segment(tenant)}/{kind}/"


def witness_key(ns: str, tenant: str, kind: Kind, name: str) -> str:
    return witness_prefix(ns, tenant, kind) + _segment(name) + ".json"


# ------------------------------------------------------------------ writing witnesses
def write_witness(store: ArtifactStore, ns: str, tenant: str, kind: Kind, name: str,
                  doc: str | None = None) -> None:
    """Record that ``tenant`` has ``name`` (best effort: a store hiccup only costs the
    410 of a later loss, never the request)."""
    if tenant == BUILTIN_TENANT:
        return  # the built-in catalogue is re-seeded after a loss
    body = doc if doc is not None else json.dumps({"name": name, "created_at": time.time()})
    try:
        store.put_bytes(witness_key(ns, tenant, kind, name), body.encode())
    except Exception:
        log.warning("could not write the witness of %s %s", kind, name, exc_info=True)


def delete_witness(store: ArtifactStore, ns: str, tenant: str, kind: Kind, name: str) -> None:
    try:
        store.delete(witness_key(ns, tenant, kind, name))
    except Exception:
        log.warning("could not delete the witness of %s %s", kind, name, exc_info=True)


def write_mesh_witness(store: ArtifactStore, ns: str, rec: MeshRecord) -> None:
    write_witness(store, ns, rec.tenant, "meshes", rec.id, rec.model_dump_json())


def has_witness(store: ArtifactStore, ns: str, tenant: str, kind: Kind, name: str) -> bool:
    try:
        return store.exists(witness_key(ns, tenant, kind, name))
    except Exception:
        return False


# ------------------------------------------------------------------ after a loss
def loss_epoch(jobs: JobStore, store: ArtifactStore | None) -> Epoch | None:
    """The epoch when this namespace's Redis lost its data at some point, else None."""
    epoch = read_epoch(jobs)
    if epoch is None:  # nobody looked since Redis came back: look now (creates it)
        epoch, _ = current_epoch(jobs, store)
    return epoch if epoch.after_loss else None


def restore_mesh(jobs: JobStore, store: ArtifactStore, tenant: str, mesh_id: str
                 ) -> MeshRecord | Literal["lost"] | None:
    """A mesh record brought back from its witness after a loss, ``"lost"`` when the
    witness is there but its blob is not, ``None`` when there was no such mesh."""
    try:
        raw = store.get_bytes(witness_key(jobs.ns, tenant, "meshes", mesh_id))
    except (KeyError, OSError):
        return None
    try:
        rec = MeshRecord.model_validate_json(raw)
    except ValueError:
        return "lost"
    if rec.tenant != tenant or rec.id != mesh_id:
        return None
    if not store.exists(rec.key):
        return "lost"
    jobs.add_mesh_within_quota(rec, max_bytes=None, max_meshes=None)  # charged again
    return jobs.get_mesh(mesh_id, tenant, builtin=False) or rec


def reindex_meshes(jobs: JobStore, store: ArtifactStore, tenant: str, epoch: Epoch) -> int:
    """Bring back every mesh of ``tenant`` whose witness and blob survived (once per
    tenant and epoch); returns how many came back."""
    flag = jobs.keys.reindexed(tenant, epoch.id)
    if not jobs.r.set(flag, "1", nx=True, ex=jobs.ttl):
        return 0
    n = 0
    prefix = witness_prefix(jobs.ns, tenant, "meshes")
    for key in list(store.list(prefix)):
        mesh_id = key[len(prefix):].removesuffix(".json")
        if jobs.get_mesh(mesh_id, tenant, builtin=False) is not None:
            continue
        if isinstance(restore_mesh(jobs, store, tenant, mesh_id), MeshRecord):
            n += 1
    if n:
        log.warning("re-indexed %d meshes of a tenant from the artifact store after the "
                    "Redis data loss", n, extra={"tenant": tenant})
    return n
