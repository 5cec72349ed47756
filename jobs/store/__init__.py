"""The store: job records, the mesh and prototype-set catalogue, and the service's
bookkeeping, kept in Redis.

This is the one record store both the API and the workers use. The records are ours,
not Celery's: an unknown job id is ``None`` (the API answers 404), never Celery's
``PENDING``, and the records live in Redis, so they survive a restart of the API or of
every worker (Redis itself runs with AOF persistence).

:class:`JobStore` is one facade composed of small parts (mixins over one client,
namespace and TTL), each a module of this package:

==================  =====================================================================
``keys``            every Redis key name (the layout table), built from the namespace
``models``          JobRecord, JobStatus, JobError, MeshRecord, PrototypeSetRecord, ids
``part``            the shared base: client, keys, TTL and the WATCH/MULTI loop
``lifecycle``       create, get, list, update (and the writes every change carries), delete
``fair``            per-tenant pending jobs, the jobs in flight, the dispatch window
``fairsets``        the writes that keep those sets in step with every record change
``transitions``     progress, running, succeeded / failed / canceled, re-queue, cancel
``idempotency``     ``Idempotency-Key`` -> job
``cache``           the computation cache's look-up; the bases each tenant prepared
``quotas``          a tenant's jobs in flight and their estimated seconds
``storage``         a tenant's stored meshes and bytes, the storage quotas
``counters``        metrics counters and state counts shared by all processes
``catalogue``       mesh and prototype-set records
``leases``          the claim transaction, lease renewal and release, the keepers' sets
``locks``           namespace-wide locks, the reaper's lock
``bookkeeping``     the data epoch, the reapers' Redis run id and re-send log
``migrations``      one-time renames of keys older layouts wrote
``purge``           deleting a namespace (tests)
==================  =====================================================================

Importing it loads Redis and pydantic only: no spectral library, no HTTP client, no
webhook signing (a test checks), so every process -- the API, a worker, a tool --
pays little for it.
"""

from __future__ import annotations

from jobs.store.bookkeeping import Bookkeeping
from jobs.store.cache import Cache
from jobs.store.catalogue import Catalogue
from jobs.store.fair import Fair
from jobs.store.idempotency import Idempotency
from jobs.store.keys import Keys
from jobs.store.leases import Claim, ClaimOutcome, Leases
from jobs.store.lifecycle import wait_for
from jobs.store.locks import Locks
from jobs.store.migrations import Migrations
from jobs.store.models import (
    BUILTIN_SET,
    BUILTIN_TENANT,
    TERMINAL,
    JobError,
    JobRecord,
    JobStatus,
    JobStatusName,
    MeshRecord,
    PrototypeSetRecord,
    body_hash,
    job_id_time,
    lane,
    mesh_id_for,
    new_job_id,
    utcnow,
)
from jobs.store.purge import Purge
from jobs.store.quotas import Quotas
from jobs.store.storage import Storage, StorageQuotaExceeded, mesh_charge
from jobs.store.transitions import Transitions


class JobStore(
    Fair, Leases, Transitions, Cache, Quotas, Storage, Idempotency, Catalogue, Locks, Bookkeeping,
    Migrations, Purge,
):
    """Job records and the catalogue in Redis under ``namespace`` (see the parts).

    Args:
        redis: a client (``decode_responses`` either way).
        namespace: key prefix (``Settings.namespace``).
        ttl_seconds: finished jobs (and their cache entries) expire after this long.
    """


__all__ = [
    "BUILTIN_SET",
    "BUILTIN_TENANT",
    "TERMINAL",
    "Claim",
    "ClaimOutcome",
    "JobError",
    "JobRecord",
    "JobStatus",
    "JobStatusName",
    "JobStore",
    "Keys",
    "MeshRecord",
    "PrototypeSetRecord",
    "StorageQuotaExceeded",
    "body_hash",
    "job_id_time",
    "lane",
    "mesh_charge",
    "mesh_id_for",
    "new_job_id",
    "utcnow",
    "wait_for",
]
