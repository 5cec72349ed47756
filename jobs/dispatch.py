"""Sending jobs to the queue, and the computation cache in front of it.

The API builds a :class:`~jobs.store.JobRecord` and calls :func:`submit`:

* :func:`cache_key` hashes what determines the result -- the kind, the normalized
  parameters, the *geometry* of every input (mesh keys are content addresses:
  ``meshes/<geometry hash>.npz``) and the code version;
* if the tenant already has a succeeded job with that key whose artifacts are still
  in the store, the new job is recorded as succeeded at once with the same result
  (``cache_hit=True``, ``reused_from``) and ``lineup_cache_hits_total`` goes up: the
  second identical request costs no computation;
* otherwise the record is stored and :func:`enqueue` sends its task.

Eigenbases are cached one level lower, by content, in ``lineup.spectral.cache``.
"""

from __future__ import annotations

import hashlib
import json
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
from jobs.store import JobRecord, JobStatus, JobStore
from lineup.store import ArtifactStore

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
    jobs.create(record)
    try:
        enqueue(record, s)
    except Exception as exc:
        jobs.mark_failed(
            record.id,
            problem("queue-unavailable", "Queue unavailable", 503,
                    f"the job could not be queued ({type(exc).__name__})", "internal"),
        )
        raise
    return jobs.get(record.id) or record
