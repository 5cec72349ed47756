"""Queue naming and the Celery configuration: pure functions of :class:`~jobs.config.Settings`.

Both sides read them: the API's producer (:mod:`jobs.dispatch`) sends tasks with the
same names, queues and broker options that the workers' Celery app consumes, and
building either needs no Celery app and connects no worker signal. Every choice below
is about not losing or repeating work:

* ``task_acks_late`` -- a task is acknowledged when it *ends*, so a worker that dies
  mid-job leaves the message unacknowledged and it is delivered again;
* ``task_reject_on_worker_lost`` -- when a pool child is killed (OOM, SIGKILL) the
  parent re-queues its task at once instead of acknowledging it as failed;
* ``worker_prefetch_multiplier = 1`` -- a worker holds one task per process, so a long
  job never hides a queued one from an idle worker;
* ``broker_transport_options``: ``visibility_timeout`` (> ``task_time_limit``, checked
  in Settings) is how long an unacknowledged task waits before another worker takes
  it back; ``unacked_restore_interval`` is how often live workers look for such tasks,
  and ``unacked_restore_throttle = 1`` makes that interval the real period (kombu
  otherwise scans on every 10th tick only). Without a live worker's sweep, a task of
  a SIGKILLed worker would wait for ever; with ``visibility_timeout=10,
  unacked_restore_interval=5`` it comes back in about 15 s (tests/worker);
* ``global_keyprefix`` -- all broker and result keys live under
  ``{namespace}:celery:``, so deployments (and test sessions) sharing one Redis never
  restore each other's unacknowledged tasks with the wrong timeouts;
* ``task_soft_time_limit`` / ``task_time_limit`` -- a runaway job is stopped;
* redeliveries are capped by our records, not Celery (it has no cap): the worker's
  job runner counts starts and fails a job after ``max_attempts`` as a "poison job";
* ``result_expires`` -- Celery's own result entries (which we never read: job state is
  in :mod:`jobs.store`) expire with ``result_ttl_days``; the daily clean-up is
  Redis TTLs, no beat process needed;
* JSON only, both ways: no pickle from the broker.
"""

from __future__ import annotations

import contextlib
import json
import socket
import uuid
from collections.abc import Sequence
from typing import Any

from jobs.config import Settings
from jobs.runtime import get_redis
from jobs.store import Keys, lane

#: task name per job kind (``lineup.job.<kind>``)
TASK_PREFIX = "lineup.job."
#: message priorities (kombu's Redis transport: 0 is read first; steps 0, 3, 6, 9)
JOB_PRIORITY = 3
REQUEUE_PRIORITY = 0


def queue_name(settings: Settings, queue: str) -> str:
    """Namespaced Celery queue name, e.g. ``lineup.spectral``."""
    return f"{settings.namespace}.{queue}"


def queue_for_kind(settings: Settings, kind: str) -> str:
    return queue_name(
        settings, settings.queue_neural if lane(kind) == "neural" else settings.queue_spectral
    )


def queue_redis_keys(settings: Settings, queue: str) -> list[str]:
    """The Redis lists holding one queue's messages, read-first first: kombu keeps one
    list per priority step (``<queue>`` for 0, ``<queue>\x06\x16<p>`` for the others)."""
    base = f"{settings.namespace}:celery:{queue_name(settings, queue)}"
    return [base] + [f"{base}\x06\x16{p}" for p in (3, 6, 9)]


def unacked_redis_keys(settings: Settings) -> tuple[str, str]:
    """``(hash, index)``: kombu's Redis transport keeps every message a worker took and
    has not acknowledged in a hash (delivery tag -> ``[message, exchange, routing key]``)
    and the time it was taken in a sorted set beside it."""
    prefix = f"{settings.namespace}:celery:"
    return f"{prefix}unacked", f"{prefix}unacked_index"


def _task_id(raw: bytes | str) -> str | None:
    with contextlib.suppress(ValueError, TypeError, AttributeError):
        payload = json.loads(raw)
        if isinstance(payload, list):  # an unacked entry: [message, exchange, routing key]
            payload = payload[0]
        return str(payload["headers"]["id"])
    return None


def broker_task_ids(settings: Settings, r: Any) -> tuple[set[str], dict[str, float]]:
    """What the broker holds of our tasks: the ids waiting in any queue (every
    priority list), and, for the ones a worker took but has not acknowledged, the time
    (unix seconds) it took them. Reads the lists and the hash in one pass each: the
    reaper calls it only when some queued job has waited suspiciously long."""
    waiting: set[str] = set()
    for queue in {settings.queue_spectral, settings.queue_neural}:
        for key in queue_redis_keys(settings, queue):
            for raw in r.lrange(key, 0, -1):
                if (tid := _task_id(raw)) is not None:
                    waiting.add(tid)
    taken: dict[str, float] = {}
    hkey, zkey = unacked_redis_keys(settings)
    when = {(k.decode() if isinstance(k, bytes) else k): score
            for k, score in r.zrange(zkey, 0, -1, withscores=True)}
    for tag, raw in r.hgetall(hkey).items():
        tid = _task_id(raw)
        if tid is not None:
            tag = tag.decode() if isinstance(tag, bytes) else tag
            taken[tid] = max(taken.get(tid, 0.0), when.get(tag, 0.0))
    return waiting, taken


def celery_config(settings: Settings) -> dict[str, object]:
    """The Celery configuration derived from ``settings`` (pure; easy to test)."""
    prefix = f"{settings.namespace}:celery:"
    return {
        "broker_url": settings.redis_url,
        "result_backend": settings.redis_url,
        "broker_transport_options": {
            "visibility_timeout": settings.visibility_timeout,
            "unacked_restore_interval": settings.unacked_restore_interval,
            "unacked_restore_throttle": 1,
            "global_keyprefix": prefix,
        },
        "result_backend_transport_options": {"global_keyprefix": prefix},
        "broker_connection_retry_on_startup": True,
        "task_acks_late": True,
        "task_reject_on_worker_lost": True,
        "task_acks_on_failure_or_timeout": True,
        "worker_prefetch_multiplier": 1,
        # a Redis blip must not kill running jobs: their lease survives a short outage,
        # and the duplicate delivery Celery makes after reconnecting is dropped by claim
        # (True re-ran every job in flight, and a job killed twice before then ran out
        # of attempts: measured worker-lost in bench/reliability.py)
        "worker_cancel_long_running_tasks_on_connection_loss": False,
        # new jobs at JOB_PRIORITY, re-queued ones at REQUEUE_PRIORITY: kombu's Redis
        # transport reads priority 0 first, so a job that lost its worker runs next
        "task_default_priority": JOB_PRIORITY,
        "task_soft_time_limit": settings.task_soft_time_limit,
        "task_time_limit": settings.task_time_limit,
        "result_expires": settings.result_ttl_seconds,
        "task_serializer": "json",
        "result_serializer": "json",
        "accept_content": ["json"],
        "task_default_queue": queue_name(settings, settings.queue_spectral),
        "task_routes": {
            f"{TASK_PREFIX}stylization": {"queue": queue_name(settings, settings.queue_neural)}
        },
        "worker_hijack_root_logger": False,
        "worker_send_task_events": False,
        # job state is in our records; Celery's result entries were never read, and
        # writing them is one more Redis call that can fail around a finished job
        "task_ignore_result": True,
        "timezone": "UTC",
    }


#: a live worker refreshes its key every WORKER_KEY_TTL / 3 seconds
WORKER_KEY_TTL = 30


def worker_key(settings: Settings, hostname: str) -> str:
    """Redis key a live worker keeps set (tests and /readyz look at it)."""
    return Keys(settings.namespace).worker(hostname)


def live_workers(settings: Settings) -> list[str]:
    """Node names of the workers of this namespace that refreshed their key lately."""
    prefix = Keys(settings.namespace).worker("")
    r = get_redis(settings)
    names = [k.decode() if isinstance(k, bytes) else k for k in r.scan_iter(match=prefix + "*")]
    return sorted(n[len(prefix):] for n in names)


def celery_worker_args(
    settings: Settings, *, queues: Sequence[str] | None = None, concurrency: int | None = None,
    name: str | None = None, loglevel: str | None = None, pool: str = "prefork",
) -> list[str]:
    """``celery worker`` arguments (what follows ``celery -A <the workers' app>``).

    Pure: the composition root puts the app module in front of them (``lineup
    serve``'s worker subprocesses), ``lineup worker`` hands them to the app itself.
    """
    qs = list(queues or []) or [settings.queue_spectral, settings.queue_neural]
    return [
        "worker",
        "-Q", ",".join(queue_name(settings, q) for q in qs),
        "-c", str(concurrency or settings.worker_concurrency),
        "-P", pool,
        "-n", name or f"lineup-{uuid.uuid4().hex[:8]}@{socket.gethostname()}",
        "-l", (loglevel or settings.log_level).upper(),
        # gossip/mingle/heartbeat are broadcast chatter we do not use
        "--without-gossip", "--without-mingle", "--without-heartbeat",
    ]
