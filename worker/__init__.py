"""The queue side of Lineup: Celery workers over Redis, and the job records both sides use.

Modules (each with one job):

``records``     JobRecord / JobStore (and the mesh and prototype-set catalogue) in Redis
``dispatch``    ``submit`` (computation cache in front of the queue), ``enqueue``, ``cache_key``
``catalog``     register meshes and prototype sets; the built-in car family
``celery_app``  the Celery app and its queue settings (acks late, visibility timeout ...)
``tasks``       one thin task per job kind
``handlers``    what each kind does; progress, cancel, problem details, redelivery cap
``metrics``     Prometheus metrics counted in Redis (shared by API and workers)
``runtime``     per-process Redis client, artifact store and JobStore from Settings
``embedded``    private redis-server + worker subprocesses for ``lineup serve``
``cli``         ``lineup worker``

``from worker import submit, enqueue`` works without importing Celery until used.
"""

from __future__ import annotations

from typing import Any

__all__ = ["cache_key", "enqueue", "submit"]


def __getattr__(name: str) -> Any:
    # lazy: `import worker.records` (the API's import) must not pull in Celery
    if name in __all__:
        from worker import dispatch

        return getattr(dispatch, name)
    raise AttributeError(name)
