"""Celery tasks: one per job kind, each a one-line call of :func:`worker.handlers.run_job`.

The task argument is only the job id; everything else (inputs, parameters, status)
is in the job record (:mod:`worker.records`), so a redelivered message carries no
stale state. Tasks never raise (``run_job`` ends every job in a record), so Celery
acknowledges them normally -- the only unacknowledged tasks are those whose worker
died, and those are redelivered (``acks_late``) and counted against
``max_attempts``.
"""

from __future__ import annotations

from typing import Any

from worker.celery_app import TASK_PREFIX, app
from worker.handlers import run_job


@app.task(name=f"{TASK_PREFIX}lineup")
def lineup_job(job_id: str) -> dict[str, Any]:
    return run_job(job_id)


@app.task(name=f"{TASK_PREFIX}mix")
def mix_job(job_id: str) -> dict[str, Any]:
    return run_job(job_id)


@app.task(name=f"{TASK_PREFIX}basis")
def basis_job(job_id: str) -> dict[str, Any]:
    return run_job(job_id)


@app.task(name=f"{TASK_PREFIX}prototype-set")
def prototype_set_job(job_id: str) -> dict[str, Any]:
    return run_job(job_id)


@app.task(name=f"{TASK_PREFIX}stylization")
def stylization_job(job_id: str) -> dict[str, Any]:
    return run_job(job_id)


@app.task(name=f"{TASK_PREFIX}sleep")
def sleep_job(job_id: str) -> dict[str, Any]:
    """Test-only kind (refused unless ``LINEUP_ENABLE_TEST_TASKS``)."""
    return run_job(job_id)
