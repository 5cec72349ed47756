"""The shared core under the API and the workers: what both sides of the queue use.

``lineup ← jobs ← {service, worker}``: the FastAPI app (:mod:`service`) and the Celery
workers (:mod:`worker`) both import this package, never each other, so neither side's
framework is loaded by the other (the API never builds a Celery worker app, a worker
never imports FastAPI). Modules (each with one job):

``config``      Settings (pydantic-settings, ``LINEUP_*`` variables)
``logging``     JSON log lines with request, tenant and job ids
``store``       JobStore in Redis, in parts: keys, models, lifecycle, catalogue, leases ...
``events``      the per-job event stream and webhook notifications, in the record's MULTI
``leases``      claim / renew / release of a running job's lease, JobWatch, LeaseKeeper
``reaper``      re-queues jobs whose lease lapsed, re-sends lost messages, sweeps artifacts
``periodic``    the daemon-thread loop of the keeper and the reaper
``networks``    the allowed webhook networks (so ``config`` needs no HTTP client)
``epoch``       noticing that Redis came back empty
``catalog``     register meshes and prototype sets; the built-in car family
``uploads``     a mesh's record and stored blob, made where it was parsed (the parse child)
``dispatch``    ``submit`` (computation cache in front of the queue), ``enqueue``, ``cache_key``
``queue``       task and queue names, the Celery configuration, worker command lines
``problems``    the problem dicts stored in failed job records
``metrics``     Prometheus metrics counted in Redis (API + all workers)
``runtime``     per-process Redis client, artifact store and JobStore from Settings
``embedded``    private redis-server + worker subprocesses for ``lineup serve``
"""
