"""The built-in car family, registered once per process (the queue side does the work).

``jobs.catalog.ensure_builtin`` stores the meshes of :func:`lineup.cars.prototype_family`
under the built-in tenant, creates the prototype set ``builtin`` and queues its basis
job; it is idempotent across processes. The API calls it at start-up and, should
that have failed (Redis down at boot), again on the first request that needs it.
"""

from __future__ import annotations

import logging
import threading

from jobs.catalog import ensure_builtin
from jobs.store import BUILTIN_SET, BUILTIN_TENANT
from service.api.deps import AppContext

log = logging.getLogger("lineup.api")
_lock = threading.Lock()


def ensure_builtin_once(ctx: AppContext) -> None:
    if not ctx.settings.register_builtin or ctx.state.get("builtin_ready"):
        return
    with _lock:
        if ctx.state.get("builtin_ready"):
            return
        if ctx.jobs.get_prototype_set(BUILTIN_SET, BUILTIN_TENANT) is None:
            ensure_builtin(ctx.settings)
        # only once it is really there (else the next request tries again)
        if ctx.jobs.get_prototype_set(BUILTIN_SET, BUILTIN_TENANT) is not None:
            ctx.state["builtin_ready"] = True
