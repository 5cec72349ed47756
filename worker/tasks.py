"""Celery tasks: one per job kind, each a one-line call of :func:`worker.runner.run_job`.

The task argument is only the job id; everything else (inputs, parameters, status)
is in the job record (:mod:`jobs.store`), so a redelivered message carries no
stale state. Tasks never raise (``run_job`` ends every job in a record), so Celery
acknowledges them normally -- the only unacknowledged tasks are those whose worker
died, and those are redelivered (``acks_late``) and counted against
``max_attempts``.
"""

from __future__ import annotations

from typing import Any

from jobs.config import get_settings
from jobs.queue import TASK_PREFIX
from worker.celery_app import app
from worker.runner import kinds_for, run_job


def _register(kind: str) -> Any:
    """The task ``lineup.job.<kind>``: named per kind so queues, routes and monitoring
    can tell kinds apart, while all of them run the same :func:`run_job`."""

    def job(job_id: str) -> dict[str, Any]:
        return run_job(job_id, killable=True)  # a pool child: its watch may kill it

    job.__name__ = job.__qualname__ = f"{kind.replace('-', '_')}_job"
    return app.task(name=f"{TASK_PREFIX}{kind}")(job)


#: ``kind -> task`` of the kinds this worker runs (the test-only ones only where
#: ``LINEUP_ENABLE_TEST_TASKS`` registers them)
TASKS = {kind: _register(kind) for kind in kinds_for(get_settings())}
