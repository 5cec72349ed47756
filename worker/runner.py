"""The worker's runtime: :func:`run_job` is the whole life of one delivery of a job;
the Celery tasks in :mod:`worker.tasks` only call it. It

1. claims the job (:func:`jobs.leases.claim`): a job that is unknown, finished,
   canceled, or running elsewhere under a live lease is not run (a duplicate
   delivery); the claim counts the start (``attempts``) and takes the lease;
2. fails the job as a *poison job* once it has been started more than
   ``max_attempts`` times -- each extra start means an earlier one killed its worker;
3. reads the record's params as its kind's :mod:`jobs.contract` model and runs the
   kind's handler (the registry, :func:`kinds_for`: :data:`worker.kinds.KINDS`, plus
   the test kinds where ``enable_test_tasks``) beside a
   :class:`~jobs.leases.JobWatch` (lease renewal, cancel and soft time limit
   enforced even inside native code) with a :class:`~worker.context.Reporter` that
   writes progress into the record and raises :class:`~worker.context.JobCanceled` at
   the next progress report after a cancel request;
4. ends the record, fenced by its attempt (a re-queued runner cannot overwrite its
   successor): succeeded with the result model's JSON; failed with an ``input``
   problem for :class:`~lineup.errors.LineupInputError` or params the contract
   refuses (the user's data: 4xx-like) or an ``internal`` one for anything else; the
   write waits out a Redis outage. It never lets an exception out, so bad data never
   kills a worker.

Results are written as ``results/<job id>/lineup.glb`` (the whole result) and
``results/<job id>/members/<name>.glb`` (each member): fixed keys per job, each file
written atomically (temporary file + rename), so a job run twice replaces its result
and never leaves a half-written or a second copy.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from typing import Any

from celery.exceptions import SoftTimeLimitExceeded
from pydantic import ValidationError
from redis.exceptions import RedisError

from jobs import metrics
from jobs.config import Settings, get_settings
from jobs.contract import parse_params
from jobs.leases import JobWatch, claim
from jobs.logging import job_id_var
from jobs.problems import input_problem, problem, time_limit_problem
from jobs.runtime import get_job_store, get_store
from jobs.store import JobRecord, JobStore
from lineup.errors import LineupInputError
from lineup.store import ArtifactStore
from worker.context import JobCanceled, JobContext, JobKindSpec, Reporter
from worker.kinds import KINDS

__all__ = ["JobCanceled", "JobContext", "Reporter", "kinds_for", "run_job"]

log = logging.getLogger("lineup.worker")


def kinds_for(settings: Settings) -> dict[str, JobKindSpec]:
    """The registry of this worker: every public kind, and the test-only ones where a
    test setting (``enable_test_tasks``) registers them."""
    if not settings.enable_test_tasks:
        return KINDS
    from worker.kinds.testing import TEST_KINDS  # lazy: never imported in production

    return {**KINDS, **TEST_KINDS}


def run_job(
    job_id: str, settings: Settings | None = None, *, killable: bool = False
) -> dict[str, Any]:
    """Run one delivery of a job to its end; never raises. Returns a small summary.

    ``killable``: the job runs in a Celery pool child, which its
    :class:`~jobs.leases.JobWatch` may SIGKILL to enforce a cancel or the soft time
    limit inside native code (a dense LAPACK solve never reaches a progress report).
    """
    s = settings or get_settings()
    jobs, store = get_job_store(s), get_store(s)
    token = job_id_var.set(job_id)
    try:
        return _run(job_id, s, jobs, store, killable)
    finally:
        job_id_var.reset(token)


def _run(
    job_id: str, s: Settings, jobs: JobStore, store: ArtifactStore, killable: bool
) -> dict[str, Any]:
    got = claim(jobs, job_id, f"{socket.gethostname()}:{os.getpid()}", s.lease_seconds)
    if got.outcome == "missing":
        log.warning("job record not found; dropping the task")
        return {"status": "missing"}
    if got.outcome == "held":
        log.info("job is running elsewhere (its lease is held); duplicate delivery dropped")
        return {"status": "duplicate"}
    if got.outcome == "canceled":
        jobs.mark_canceled(job_id)
        return {"status": "canceled"}
    rec = got.record
    assert rec is not None
    if got.outcome == "finished":
        log.info("job already %s; not running it again", rec.status.value)
        return {"status": rec.status.value}
    with JobWatch(jobs, job_id, got.attempt, got.lease, s, killable=killable) as watch:
        status, payload = _execute(rec, got.attempt, s, jobs, store, watch)
        _finish(jobs, rec, got.attempt, status, payload, kinds_for(s).get(rec.kind))
    return {"status": status}


def _poison(attempt: int, s: Settings) -> dict[str, Any]:
    # every earlier start ended with its worker dead (else it would be terminal)
    log.error("poison job failed after %d attempts", attempt - 1)
    return problem(
        "poison-job", "Job crashed its worker", 500,
        f"the job was started {attempt - 1} times and each time its worker process "
        f"died; it is not retried again (max_attempts={s.max_attempts})",
        "internal", attempts=attempt - 1,
    )


def _handle(rec: JobRecord, s: Settings, jobs: JobStore, store: ArtifactStore,
            watch: JobWatch) -> dict[str, Any]:
    """The kind's handler on the record's typed params: the result's JSON form."""
    spec = kinds_for(s).get(rec.kind)
    if spec is None:
        raise LineupInputError(f"unknown job kind {rec.kind!r}", code="unknown-kind")
    params = parse_params(rec.kind, rec.params, s.enable_test_tasks)
    ctx = JobContext(rec, params, jobs, store, s, Reporter(jobs, rec.id, stop=watch.lost))
    ctx.progress(0.0, "starting")
    result = spec.run(ctx)
    return result.model_dump(mode="json", by_alias=True, exclude_none=True)


def _execute(
    rec: JobRecord, attempt: int, s: Settings, jobs: JobStore, store: ArtifactStore,
    watch: JobWatch,
) -> tuple[str, Any]:
    """Run the handler: ``(status, result | problem | None)``; never raises."""
    if attempt > 1:
        jobs.incr_counter(metrics.REDELIVERIES, rec.kind)
        log.warning("job redelivered (attempt %d of %d)", attempt, s.max_attempts)
    if attempt > s.max_attempts:
        return "failed", _poison(attempt, s)
    t0 = time.perf_counter()
    try:
        result = _handle(rec, s, jobs, store, watch)
    except JobCanceled:
        log.info("job canceled")
        return "canceled", None
    except ValidationError as exc:  # parameters that the contract or the library refuse
        msg = "; ".join(
            f"{'.'.join(map(str, e['loc'])) or 'params'}: {e['msg']}" for e in exc.errors()
        )
        return "failed", problem(
            "invalid-parameters", "Invalid input", 422, f"invalid job parameters: {msg}", "input"
        )
    except LineupInputError as exc:
        log.info("job failed on its input: %s", exc.detail, extra={"code": exc.code})
        return "failed", input_problem(exc)
    except RedisError:
        # the job's own reads of records (catalogue names, prototype sets) failed: not
        # the job's fault. Nothing is written; the lease lapses and the reaper re-queues
        # it (one attempt counted) once Redis is back.
        log.warning("job interrupted: Redis unreachable; it will be re-queued")
        return "retry", None
    except Exception as exc:  # noqa: BLE001 - any fault ends the job, never the worker
        if isinstance(exc, SoftTimeLimitExceeded):
            return "failed", time_limit_problem(s.task_soft_time_limit)
        log.exception("job failed with an internal error")
        return "failed", problem(
            "internal-error", "Internal error", 500,
            f"the job failed because of an internal error ({type(exc).__name__}); "
            f"the server log has the details under job id {rec.id}",
            "internal", exception=type(exc).__name__,
        )
    log.info("job succeeded in %.2f s", time.perf_counter() - t0)
    return "succeeded", result


#: How long a finished job's last write waits for Redis to come back.
FINISH_RETRY_SECONDS = 120.0


def _finish(jobs: JobStore, rec: JobRecord, attempt: int, status: str, payload: Any,
            spec: JobKindSpec | None) -> None:
    """Write the outcome, fenced by ``attempt``, retrying through a Redis outage: the
    result files are in the store already, and losing this write would run the job
    again."""
    if status == "retry":
        return
    deadline = time.monotonic() + FINISH_RETRY_SECONDS
    while True:
        try:
            # the kind's side effects first: whoever sees the job finished sees them
            if spec is not None:
                _after(spec, rec, jobs, "ready" if status == "succeeded" else status,
                       payload if status == "succeeded" else None)
            if status == "succeeded":
                jobs.mark_succeeded(rec.id, payload, attempt=attempt)
            elif status == "failed":
                jobs.mark_failed(rec.id, payload, attempt=attempt)
            else:
                jobs.mark_canceled(rec.id, attempt=attempt)
            return
        except RedisError:
            if time.monotonic() > deadline:
                log.error("could not record the job's end: Redis unreachable")
                return
            time.sleep(0.5)


def _mesh_keys(inputs: dict[str, Any]) -> list[str]:
    """The artifact-store keys of a job's input meshes (values or {name: key} maps)."""
    out: list[str] = []
    for v in inputs.values():
        if isinstance(v, str):
            out.append(v)
        elif isinstance(v, dict):
            out += [x for x in v.values() if isinstance(x, str)]
    return out


def _after(spec: JobKindSpec, rec: JobRecord, jobs: JobStore, status: str,
           result: dict[str, Any] | None) -> None:
    """A finished job's effects on other records: the tenant's prepared bases (for
    /v1/preview) and the kind's own hook (a prototype set's basis status)."""
    if status == "ready" and spec.prepares_bases:
        jobs.mark_prepared(rec.tenant, _mesh_keys(rec.inputs))
    if spec.after is not None:
        spec.after(rec, jobs, status, result)
