"""Every Redis key of the service, named in one place.

The store's parts (:mod:`jobs.store`), the live events (:mod:`jobs.events`), leases
and the reaper (through the store) all take their key names from a :class:`Keys` built
from ``Settings.namespace``, so the layout below is the whole truth: no other module
spells a ``{ns}:...`` key (the webhook records and schedule included). Celery's own
broker keys under ``{ns}:celery:`` are named by Celery; :mod:`jobs.queue` only reads
them.

Redis layout (``ns`` = ``Settings.namespace``)::

    {ns}:job:{id}                  JSON JobRecord
    {ns}:job:{id}:cancel           "1" once a cancel was requested
    {ns}:job:{id}:events           stream of the job's changes (jobs.events)
    {ns}:lease:{id}                "<attempt>|<host>:<pid>" while a worker runs the job
                                   (short TTL, renewed; jobs.leases)
    {ns}:keeper:{host}:{pid}       set of the jobs the pool children of that worker run
                                   (its main process renews their leases: LeaseKeeper)
    {ns}:reaper:lock               the one active reaper (owner, PX)
    {ns}:reaper:redis-run-id       the Redis run_id the reapers saw last (restarts)
    {ns}:reaper:lost-resent        hash job id -> when its lost message was re-sent
    {ns}:epoch                     JSON data epoch (jobs.epoch)
    {ns}:lock:{name}               a namespace-wide lock (e.g. registering the built-in set)
    {ns}:prepared:{tenant}         set of mesh keys whose bases this tenant prepared
    {ns}:jobs:{tenant}             sorted set of job ids by created_at (listing)
    {ns}:active:{tenant}           sorted set of queued/running job ids by estimate (quotas)
    {ns}:state:{queued|running}    set of job ids in that state (the metrics gauge)
    {ns}:queued:{lane}             sorted set of queued job ids by queue time (positions)
    {ns}:pending:{lane}:{tenant}   sorted set of the tenant's jobs not yet given to Celery,
                                   by submit time (fair scheduling; jobs.store.fair)
    {ns}:pending-tenants:{lane}    sorted set: tenant with pending jobs -> when it was
                                   last served (the dispatcher's ring)
    {ns}:inflight:{lane}           sorted set of the jobs given to Celery and not finished
    {ns}:inflight:{lane}:{tenant}  the same, one tenant's (its share of the slots)
    {ns}:dispatched:{lane}         sorted set of the in-flight jobs no worker started yet
    {ns}:slots:{lane}              hash worker node -> "<processes>|<expires at>" (the
                                   dispatch window: the live workers' processes)
    {ns}:fair-serial               counter ordering the tenants' turns
    {ns}:cache:{tenant}:{key}      id of the tenant's succeeded job with that computation key
    {ns}:metrics:{name}            hashes of counters shared by the API and all workers
    {ns}:idem:{tenant}:{sha(key)}  JSON {"job_id", "body_hash"} (Idempotency-Key)
    {ns}:mesh:{tenant}:{mesh_id}   JSON MeshRecord
    {ns}:meshes:{tenant}           sorted set of mesh ids by created_at
    {ns}:storage:{tenant}          hash mesh id -> bytes charged (storage quota; .storage)
    {ns}:storage-total:{tenant}    the tenant's charged bytes in all
    {ns}:reindexed:{tenant}:{epoch} set once the tenant's meshes were re-indexed after a
                                   Redis data loss (jobs.recovery)
    {ns}:prototype-set:{tenant}:{name}   JSON PrototypeSetRecord
    {ns}:prototype-sets:{tenant}   set of prototype-set names
    {ns}:worker:{node name}        set while that worker lives (short TTL; jobs.queue)
    {ns}:key-layout                version of this layout (jobs.store.migrations)
    {ns}:wh:due, {ns}:wh:wake      notifications to expand, and the dispatchers' doorbell
    {ns}:whdue                     sorted set: tenant -> its earliest due delivery
    {ns}:whdue:{tenant}            sorted set of that tenant's deliveries by due time
    {ns}:wh:{tenant}:{id}          JSON WebhookRecord; {ns}:whs:{tenant} set of its ids
    {ns}:wh:callback:{job id}      a job's one-off callback (url, secret)
    {ns}:wh:delivery:{msg id}      JSON DeliveryRecord; {ns}:wh:log:{webhook id} its log
    {ns}:events-wake:{hub}         an API process's doorbell of its event-stream reader
    {ns}:test:completions          list of test-job runs (test kinds only)

Layout 2 renamed ``{ns}:pset:…`` / ``{ns}:psets:…`` to the glossary's
``prototype-set`` / ``prototype-sets`` (:data:`LEGACY_SEGMENTS`; moved once by
:meth:`jobs.store.JobStore.migrate_keys`).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

#: the layout version this code writes (see :mod:`jobs.store.migrations`)
LAYOUT_VERSION = 2
#: key segments renamed by layout 2: old -> new (``{ns}:<old>:…`` -> ``{ns}:<new>:…``)
LEGACY_SEGMENTS: dict[str, str] = {"pset": "prototype-set", "psets": "prototype-sets"}


@dataclass(frozen=True)
class Keys:
    """The key names of one namespace (``Keys("lineup").job("j_1")`` = ``lineup:job:j_1``)."""

    ns: str

    def _k(self, *parts: str) -> str:
        return ":".join((self.ns, *parts))

    # ---------------------------------------------------------------- one job
    def job(self, job_id: str) -> str:
        return self._k("job", job_id)

    def cancel(self, job_id: str) -> str:
        return self._k("job", job_id, "cancel")

    def job_events(self, job_id: str) -> str:
        return self._k("job", job_id, "events")

    def events_wake(self, hub_id: str) -> str:
        """The wake stream of one API process's event reader (service event hub)."""
        return self._k("events-wake", hub_id)

    def lease(self, job_id: str) -> str:
        return self._k("lease", job_id)

    # ---------------------------------------------------------------- job indexes
    def tenant_jobs(self, tenant: str) -> str:
        return self._k("jobs", tenant)

    def active(self, tenant: str) -> str:
        return self._k("active", tenant)

    def state(self, status: str) -> str:
        return self._k("state", status)

    def queued(self, lane: str) -> str:
        return self._k("queued", lane)

    # ---------------------------------------------------------------- fair scheduling
    def pending(self, lane: str, tenant: str) -> str:
        """A tenant's pending jobs (``pending(lane, "")``: the prefix the script extends)."""
        return self._k("pending", lane, tenant)

    def pending_tenants(self, lane: str) -> str:
        return self._k("pending-tenants", lane)

    def inflight(self, lane: str) -> str:
        return self._k("inflight", lane)

    def inflight_of(self, lane: str, tenant: str) -> str:
        """A tenant's in-flight jobs (``inflight_of(lane, "")``: the script's prefix)."""
        return self._k("inflight", lane, tenant)

    def dispatched(self, lane: str) -> str:
        return self._k("dispatched", lane)

    def slots(self, lane: str) -> str:
        return self._k("slots", lane)

    @property
    def fair_serial(self) -> str:
        return self._k("fair-serial")

    def cache(self, tenant: str, cache_key: str) -> str:
        return self._k("cache", tenant, cache_key)

    def prepared(self, tenant: str) -> str:
        return self._k("prepared", tenant)

    def idempotency(self, tenant: str, key: str) -> str:
        """The client's key is hashed: any length or character, one fixed-size name."""
        return self._k("idem", tenant, hashlib.sha256(key.encode()).hexdigest()[:32])

    def metrics(self, name: str) -> str:
        return self._k("metrics", name)

    # ---------------------------------------------------------------- catalogue
    def mesh(self, tenant: str, mesh_id: str) -> str:
        return self._k("mesh", tenant, mesh_id)

    def meshes(self, tenant: str) -> str:
        return self._k("meshes", tenant)

    def storage(self, tenant: str) -> str:
        return self._k("storage", tenant)

    def storage_total(self, tenant: str) -> str:
        return self._k("storage-total", tenant)

    def reindexed(self, tenant: str, epoch_id: str) -> str:
        return self._k("reindexed", tenant, epoch_id)

    def prototype_set(self, tenant: str, name: str) -> str:
        return self._k("prototype-set", tenant, name)

    def prototype_sets(self, tenant: str) -> str:
        return self._k("prototype-sets", tenant)

    # ---------------------------------------------------------------- bookkeeping
    def lock(self, name: str) -> str:
        return self._k("lock", name)

    def worker(self, node_name: str) -> str:
        """A live worker's key (``worker("")``: the prefix of them all)."""
        return self._k("worker", node_name)

    def keeper(self, host: str, main_pid: int) -> str:
        return self._k("keeper", host, str(main_pid))

    @property
    def reaper_lock(self) -> str:
        return self._k("reaper", "lock")

    @property
    def reaper_run_id(self) -> str:
        return self._k("reaper", "redis-run-id")

    @property
    def lost_resent(self) -> str:
        return self._k("reaper", "lost-resent")

    @property
    def epoch(self) -> str:
        return self._k("epoch")

    @property
    def layout(self) -> str:
        return self._k("key-layout")

    @property
    def webhook_due(self) -> str:
        return self._k("wh", "due")

    @property
    def webhook_wake(self) -> str:
        return self._k("wh", "wake")

    @property
    def webhook_tenants_due(self) -> str:
        return self._k("whdue")

    @property
    def webhook_tenant_due_prefix(self) -> str:
        """What :meth:`webhook_tenant_due` puts before the tenant (the claim script
        builds the per-tenant keys itself)."""
        return self._k("whdue", "")

    def webhook_tenant_due(self, tenant: str) -> str:
        return self._k("whdue", tenant)

    # ---------------------------------------------------------------- webhook records
    def webhook(self, tenant: str, webhook_id: str) -> str:
        return self._k("wh", tenant, webhook_id)

    def tenant_webhooks(self, tenant: str) -> str:
        return self._k("whs", tenant)

    def webhook_callback(self, job_id: str) -> str:
        return self._k("wh", "callback", job_id)

    def webhook_delivery(self, msg_id: str) -> str:
        return self._k("wh", "delivery", msg_id)

    def webhook_log(self, webhook_id: str) -> str:
        return self._k("wh", "log", webhook_id)

    def system(self, name: str) -> str:
        """``{ns}:<name>`` for namespace-wide bookkeeping of test kinds and tools."""
        return self._k(name)

    # ---------------------------------------------------------------- the whole namespace
    @property
    def everything(self) -> str:
        """A SCAN pattern matching every key of the namespace."""
        return self._k("*")

    def legacy_patterns(self) -> list[str]:
        """SCAN patterns of the keys older layouts wrote (:data:`LEGACY_SEGMENTS`)."""
        return [self._k(old, "*") for old in LEGACY_SEGMENTS]

    def renamed(self, legacy_key: str) -> str | None:
        """The current name of a key an older layout wrote, ``None`` if it is not one."""
        for old, new in LEGACY_SEGMENTS.items():
            prefix = self._k(old, "")
            if legacy_key.startswith(prefix):
                return self._k(new, legacy_key[len(prefix):])
        return None
