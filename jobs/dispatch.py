"""Sending jobs to the queue, and the computation cache in front of it.

The API builds a :class:`~jobs.store.JobRecord` and calls :func:`submit`:

* :func:`cache_key` hashes what determines the result -- the kind, the normalized
  parameters, the *geometry* of every input (mesh keys are content addresses:
  ``meshes/<geometry hash>.npz``) and the code version;
* if the tenant already has a succeeded job with that key whose artifacts are still
  in the store, the new job is recorded as succeeded at once with the same result
  (``cache_hit=True``, ``reused_from``) and ``lineup_cache_hits_total`` goes up: the
  second identical request costs no computation;
* otherwise the record is stored and its task sent: at once (``scheduling = "fifo"``),
  or, by default, through the fair dispatcher (:func:`dispatch_ready`,
  :mod:`jobs.store.fair`): the job waits in its tenant's pending set until a worker
  process is free for it, the tenant with the fewest jobs in flight first.

Eigenbases are cached one level lower, by content, in ``lineup.spectral.cache``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import warnings
from functools import lru_cache
from typing import Any

from celery import Celery
from pydantic import ValidationError

import lineup
from jobs import metrics
from jobs.config import Settings, get_settings
from jobs.contract import check_kind, job_kinds
from jobs.problems import problem
from jobs.queue import (
    JOB_PRIORITY,
    REQUEUE_PRIORITY,
    TASK_PREFIX,
    celery_config,
    queue_for_kind,
)
from jobs.store import JobRecord, JobStatus, JobStore, lane
from lineup.store import ArtifactStore

_log = logging.getLogger("lineup.dispatch")
#: the lanes of the fair dispatcher (:func:`jobs.store.lane`)
LANES = ("spectral", "neural")

#: bump when a handler changes what it writes for the same inputs
JOBS_VERSION = "1"


def code_version() -> str:
    return f"{lineup.__version__}+jobs{JOBS_VERSION}"


def _normalize(value: Any) -> Any:
    """Canonical JSON form: dicts sorted, tuples -> lists, floats as repr-stable floats."""
    if isinstance(value, dict):
        return {str(k): _normalize(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, list | tuple):
        return [_normalize(v) for v in value]
    if hasattr(value, "model_dump"):
        return _normalize(value.model_dump(mode="json"))
    if isinstance(value, float) and value.is_integer():
        return int(value)  # 1.0 and 1 mean the same weight
    return value


def normalize_params(kind: str, params: dict[str, Any]) -> dict[str, Any]:
    """The params as their kind's model (:mod:`jobs.contract`) writes them: defaults
    filled and renamed keys under their new names, so that equal requests hash alike
    (``{}`` and the paper's default bands written out; ``solver`` and ``route``).

    Params that the model refuses (and a kind it does not know) hash as given: the
    job fails on them with an input problem.
    """
    model = job_kinds(test_tasks=True).get(kind)
    if model is None:
        return dict(params)
    try:
        with warnings.catch_warnings():  # the caller's spelling is warned about elsewhere
            warnings.simplefilter("ignore", DeprecationWarning)
            return model.model_validate(params).model_dump(mode="json")
    except ValidationError:
        return dict(params)


def cache_key(kind: str, params: dict[str, Any], inputs: dict[str, Any]) -> str:
    """``sha256(kind, normalized params, input geometry keys, code version)``.

    Inputs keep their order where order matters (a line-up's prototypes are laid out
    in the given order): dicts of inputs are hashed as ordered ``[name, key]`` pairs.
    """

    def ordered(v: Any) -> Any:
        if isinstance(v, dict):
            return [[str(k), ordered(x)] for k, x in v.items()]
        if isinstance(v, list | tuple):
            return [ordered(x) for x in v]
        return v

    doc = {
        "kind": kind,
        "params": _normalize(normalize_params(kind, params)),
        "inputs": ordered(inputs),
        "version": code_version(),
    }
    blob = json.dumps(doc, sort_keys=False, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:40]


@lru_cache(maxsize=8)
def _producer(config_json: str) -> Celery:
    app = Celery("lineup-producer")
    app.conf.update(json.loads(config_json))
    return app


def celery_for(settings: Settings) -> Celery:
    """A Celery app (producer side) for ``settings``; the worker's when they are equal."""
    return _producer(json.dumps(celery_config(settings), sort_keys=True))


def enqueue(
    record: JobRecord, settings: Settings | None = None, *, priority: int = JOB_PRIORITY
) -> str:
    """Send the task of a stored record; returns the Celery task id (= the job id)."""
    s = settings or get_settings()
    celery_for(s).send_task(
        f"{TASK_PREFIX}{record.kind}",
        args=[record.id],
        task_id=record.id,
        queue=queue_for_kind(s, record.kind),
        priority=priority,
    )
    return record.id


def requeue(record: JobRecord, settings: Settings | None = None) -> str:
    """Send a re-queued job's task ahead of the queue: it had started already (the
    reaper and ``lineup serve``'s shutdown use this)."""
    return enqueue(record, settings, priority=REQUEUE_PRIORITY)


def _artifacts_present(store: ArtifactStore | None, result: dict[str, Any]) -> bool:
    if store is None:
        return True
    keys = [result["glb"]] if isinstance(result.get("glb"), str) else []
    keys += [k for k in (result.get("members") or {}).values() if isinstance(k, str)]
    return all(store.exists(k) for k in keys)


def find_reusable(
    jobs: JobStore, record: JobRecord, store: ArtifactStore | None = None
) -> JobRecord | None:
    """An earlier succeeded job of the tenant with the record's cache key, artifacts intact."""
    if not record.cache_key:
        return None
    prior = jobs.find_cached(record.cache_key, record.tenant)
    if prior is None or not _artifacts_present(store, prior.result):
        return None
    return prior


def submit(
    jobs: JobStore,
    record: JobRecord,
    settings: Settings | None = None,
    *,
    store: ArtifactStore | None = None,
    use_cache: bool = True,
) -> JobRecord:
    """Create the record and queue it -- or answer it from an identical earlier job.

    Sets ``record.cache_key`` when it is empty. A kind this deployment does not run
    is a :class:`~lineup.errors.LineupInputError` (``unknown-kind``) before anything is
    stored. If sending the task fails (Redis down), the record is failed with an
    internal problem and the error re-raised.
    """
    s = settings or get_settings()
    # test-only kinds exist where a test setting registers them (jobs.contract)
    check_kind(record.kind, s.enable_test_tasks)
    if record.cache_key is None:
        record.cache_key = cache_key(record.kind, record.params, record.inputs)
    prior = find_reusable(jobs, record, store) if use_cache else None
    if prior is not None:
        jobs.create(record)
        jobs.incr_counter(metrics.CACHE_HITS, record.kind)
        done = jobs.mark_succeeded(record.id, dict(prior.result), reused_from=prior.id)
        return done if done is not None else record
    record.status = JobStatus.queued
    fair = s.scheduling == "fair"
    jobs.create(record, pending=fair)
    try:
        if fair:  # the dispatcher sends it when its turn comes (maybe now)
            dispatch_ready(jobs, s, lane(record.kind))
        else:
            enqueue(record, s)
    except Exception as exc:
        if fair:  # pending in Redis: a later dispatch (a worker, the reaper) sends it
            _log.warning("dispatching after a submit failed (%s); the job stays pending",
                         type(exc).__name__, extra={"job_id": record.id})
            return jobs.get(record.id) or record
        jobs.mark_failed(
            record.id,
            problem("queue-unavailable", "Queue unavailable", 503,
                    f"the job could not be queued ({type(exc).__name__})", "internal"),
        )
        raise
    return jobs.get(record.id) or record


def dispatch_ready(jobs: JobStore, settings: Settings, *lanes: str) -> int:
    """Give Celery the pending jobs the dispatch window has room for (fair scheduling;
    all lanes when none is named) and send their tasks; returns how many were sent.

    Any process may call it at any time: the choice of jobs is one atomic script
    (:meth:`~jobs.store.JobStore.fill`), so concurrent callers never hand out a job
    twice; a caller that dies before sending leaves the job in flight without a
    message, which the reaper sends (:meth:`jobs.reaper.Reaper.resend_lost`).
    """
    if settings.scheduling != "fair":
        return 0
    sent = 0
    for ln in lanes or LANES:
        ids = jobs.fill(ln, headroom=settings.dispatch_headroom)
        for rec in jobs.records(ids):
            if rec is not None and rec.status is JobStatus.queued:
                enqueue(rec, settings)
                sent += 1
    return sent


def restore_queued(jobs: JobStore, settings: Settings, rec: JobRecord, send: Any) -> str:
    """A ``queued`` job whose task may be lost (the reaper's look, a Redis restart):
    ``"pending"`` -- it waits its turn and has no task yet, nothing to do; ``"sent"``
    -- in flight (fair) or FIFO: ``send(rec, settings)`` sends its task again;
    ``"admitted"`` -- fair, and in no set (stored, then its submit died, or an AOF
    tail lost the entry): made pending again, its task comes with its turn."""
    if settings.scheduling == "fair":
        if jobs.is_pending(rec):
            return "pending"
        if not jobs.is_in_flight(rec):
            jobs.admit(rec)
            return "admitted"
    send(rec, settings)
    return "sent"
