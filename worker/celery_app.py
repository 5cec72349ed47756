"""The Celery application: Redis broker and result store, configured for long jobs.

``celery -A worker.celery_app worker`` (or ``lineup worker``) runs it. Every choice
below is about not losing or repeating work:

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
* redeliveries are capped by our records, not Celery (it has no cap):
  :func:`worker.handlers.run_job` counts starts and fails a job after
  ``max_attempts`` as a "poison job";
* ``result_expires`` -- Celery's own result entries (which we never read: job state is
  in :mod:`worker.records`) expire with ``result_ttl_days``; the daily clean-up is
  Redis TTLs, no beat process needed;
* JSON only, both ways: no pickle from the broker.
"""

from __future__ import annotations

from celery import Celery
from celery.signals import setup_logging, task_failure, worker_ready, worker_shutdown

from service.core.config import Settings, get_settings

#: task name per job kind (``lineup.job.<kind>``)
TASK_PREFIX = "lineup.job."


def queue_name(settings: Settings, queue: str) -> str:
    """Namespaced Celery queue name, e.g. ``lineup.spectral``."""
    return f"{settings.namespace}.{queue}"


def queue_for_kind(settings: Settings, kind: str) -> str:
    return queue_name(
        settings, settings.queue_neural if kind == "stylization" else settings.queue_spectral
    )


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
        "worker_cancel_long_running_tasks_on_connection_loss": True,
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
        "task_ignore_result": False,
        "timezone": "UTC",
    }


def make_celery(settings: Settings | None = None) -> Celery:
    s = settings or get_settings()
    celery = Celery("lineup", include=["worker.tasks"])
    celery.conf.update(celery_config(s))
    return celery


app = make_celery()


@setup_logging.connect
def _setup_logging(**_: object) -> None:
    # Celery would install its own plain handlers; ours writes JSON lines with job ids
    import logging

    from service.core.logging import JsonFormatter, configure_logging

    s = get_settings()
    configure_logging(s.log_level, s.json_logs)
    root = logging.getLogger()  # celery's own loggers (task received, worker ready, ...)
    handler = logging.StreamHandler()
    if s.json_logs:
        handler.setFormatter(JsonFormatter())
    root.handlers[:] = [handler]
    root.setLevel(s.log_level)


#: a live worker refreshes its key every WORKER_KEY_TTL / 3 seconds
WORKER_KEY_TTL = 30


def worker_key(settings: Settings, hostname: str) -> str:
    """Redis key a live worker keeps set (tests and /readyz look at it)."""
    return f"{settings.namespace}:worker:{hostname}"


def live_workers(settings: Settings) -> list[str]:
    """Node names of the workers of this namespace that refreshed their key lately."""
    from worker.runtime import get_redis

    prefix = f"{settings.namespace}:worker:"
    r = get_redis(settings)
    names = [k.decode() if isinstance(k, bytes) else k for k in r.scan_iter(match=prefix + "*")]
    return sorted(n[len(prefix):] for n in names)


def _start_heartbeat(key: str, value: str) -> None:
    """A daemon thread of the worker's main process that keeps ``key`` alive.

    (Celery's own heartbeats are broadcast events we switch off; a key with a TTL is
    all /readyz and the tests need, and it disappears by itself when the worker dies.)
    """
    import threading
    import time

    from worker.runtime import get_redis

    s = get_settings()

    def beat() -> None:
        while True:
            time.sleep(WORKER_KEY_TTL / 3)
            try:
                get_redis(s).set(key, value, ex=WORKER_KEY_TTL)
            except Exception:  # Redis away for a moment: try again next beat
                continue

    threading.Thread(target=beat, name="lineup-heartbeat", daemon=True).start()


@worker_ready.connect
def _on_worker_ready(sender: object = None, **_: object) -> None:
    import os

    from worker.runtime import get_redis

    s = get_settings()
    hostname = getattr(sender, "hostname", None) or "worker"
    key = worker_key(s, hostname)
    get_redis(s).set(key, str(os.getpid()), ex=WORKER_KEY_TTL)
    _start_heartbeat(key, str(os.getpid()))
    # the built-in car family is there from the first start (idempotent, one worker wins)
    if s.register_builtin:
        from worker.catalog import ensure_builtin

        try:
            ensure_builtin(s)
        except Exception:  # never keep a worker from serving because of this
            import logging

            logging.getLogger(__name__).exception("registering the built-in set failed")


@worker_shutdown.connect
def _on_worker_shutdown(sender: object = None, **_: object) -> None:
    import contextlib

    from worker.runtime import get_redis

    s = get_settings()
    hostname = getattr(sender, "hostname", None) or "worker"
    with contextlib.suppress(Exception):  # Redis already gone: nothing to clean
        get_redis(s).delete(worker_key(s, hostname))


@task_failure.connect
def _on_task_failure(
    sender: object = None, task_id: str | None = None, exception: BaseException | None = None,
    args: tuple[object, ...] | None = None, **_: object,
) -> None:
    """End the job record when Celery itself failed the task.

    Our tasks never raise, so this runs for what happens *around* them: the hard time
    limit (the pool process is killed; Celery then acknowledges the message, so
    without this the record would say "running" for ever) or a task that could not
    even start. Runs in the worker's main process.
    """
    from celery.exceptions import TimeLimitExceeded

    from worker.handlers import problem
    from worker.runtime import get_job_store

    job_id = str(args[0]) if args else task_id
    if not job_id:
        return
    s = get_settings()
    if isinstance(exception, TimeLimitExceeded):
        err = problem(
            "time-limit", "Job ran too long", 500,
            f"the job was killed at its hard time limit of {s.task_time_limit} s",
            "internal", hard=True,
        )
    else:
        err = problem(
            "internal-error", "Internal error", 500,
            f"the job's task failed ({type(exception).__name__}); the server log has the "
            f"details under job id {job_id}", "internal",
        )
    import contextlib

    with contextlib.suppress(Exception):  # Redis away: the record stays as it was
        get_job_store(s).mark_failed(job_id, err)
