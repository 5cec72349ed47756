"""The Celery application of the workers, and the worker signals.

``celery -A worker.celery_app worker`` (or ``lineup worker``) runs it. Its whole
configuration -- late acks, visibility timeout, queue names, time limits, and why each
is set -- is :func:`jobs.queue.celery_config`, shared with the API's producer; this
module adds only what belongs to a worker process: the app object (importing
:mod:`worker.tasks`), JSON logging, the liveness key, the built-in set at start-up and
the record of a task that Celery itself failed.
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
import warnings
from collections.abc import Callable

from celery import Celery
from celery.exceptions import SecurityWarning, TimeLimitExceeded
from celery.signals import (
    setup_logging,
    task_failure,
    task_postrun,
    task_prerun,
    worker_init,
    worker_process_init,
    worker_ready,
    worker_shutdown,
)
from kombu.exceptions import OperationalError
from redis.exceptions import RedisError

from jobs.catalog import ensure_builtin
from jobs.config import Settings, get_settings
from jobs.dispatch import dispatch_ready
from jobs.leases import start_lease_keeper
from jobs.logging import JsonFormatter, TextFormatter, configure_logging
from jobs.problems import problem
from jobs.queue import WORKER_KEY_TTL, celery_config, queue_name, worker_key
from jobs.reaper import start_reaper
from jobs.runtime import get_job_store, get_redis
from jobs.views import job_public
from jobs.webhooks import Dispatcher, WebhookStore
from lineup.allocator import keep_freed_memory, transient_arrays_in_small_pages
from lineup.threads import apply_thread_policy


def make_celery(settings: Settings | None = None) -> Celery:
    s = settings or get_settings()
    celery = Celery("lineup", include=["worker.tasks"])
    celery.conf.update(celery_config(s))
    return celery


app = make_celery()


# Celery warns (SecurityWarning) when a worker runs as root. What makes root dangerous
# there is a pickle-accepting worker (it would run any pickled message); ours accept
# JSON only (jobs.queue.celery_config), so the warning names a risk that is not there
# and that a user of `lineup serve` in a container can do nothing about. With pickle
# accepted it stays (Celery then refuses to start as root anyway).
if not {"pickle", "application/x-python-serialize"} & set(app.conf.accept_content or ()):
    warnings.filterwarnings("ignore", category=SecurityWarning, module="celery.platforms")

#: celery's per-task chatter, which our own lines (job started / succeeded in s) replace
#: in the text format; ``celery.apps.worker`` (ready, warm shutdown) stays
CHATTY_LOGGERS = ("celery.worker.strategy", "celery.app.trace", "celery.worker.consumer",
                  "celery.worker.control", "kombu")


@setup_logging.connect
def _setup_logging(**_: object) -> None:
    # Celery would install its own plain handlers; ours writes JSON lines with job ids,
    # or one short line per event on a terminal (LINEUP_LOG_FORMAT)
    s = get_settings()
    json_lines = s.json_log_lines
    configure_logging(s.log_level, json_lines)
    root = logging.getLogger()  # celery's own loggers (task received, worker ready, ...)
    handler = logging.StreamHandler()
    handler.setFormatter(JsonFormatter() if json_lines else TextFormatter())
    root.handlers[:] = [handler]
    root.setLevel(s.log_level)
    for name in CHATTY_LOGGERS:
        logging.getLogger(name).setLevel(s.log_level if json_lines else "WARNING")


@task_prerun.connect
def _on_task_prerun(task_id: str | None = None, task: object = None, **_: object) -> None:
    kind = str(getattr(task, "name", "") or "").rsplit(".", 1)[-1]
    logging.getLogger("lineup.worker").info("job %s (%s) started", task_id, kind)


#: Pool processes of this worker (its concurrency: the jobs that run at once), set in
#: the main process at worker_init and inherited by the forked pool processes.
_jobs_at_once = 1


@worker_init.connect
def _on_worker_init(sender: object = None, **_: object) -> None:
    # the thread policy (lineup.threads): the usable cores divided among the pool's
    # processes; set here too so that env vars reach the pool and a solo pool has it
    global _jobs_at_once
    _jobs_at_once = max(1, int(getattr(sender, "concurrency", None) or 1))
    apply_thread_policy(_jobs_at_once, override=get_settings().threads)


@worker_process_init.connect
def _on_worker_process_init(**_: object) -> None:
    policy = apply_thread_policy(_jobs_at_once, override=get_settings().threads)
    # a stylize step's freed memory kept for the next step from the first job on
    # (lineup.allocator: glibc's thresholds at the top of their dynamic range), and no
    # memory compaction for a job's passing arrays (numpy's huge-page requests off)
    keep_freed_memory()
    transient_arrays_in_small_pages()
    logging.getLogger("lineup.worker").info("thread policy: %s", policy.summary())


def _start_heartbeat(key: str, value: str, also: Callable[[], None]) -> None:
    """A daemon thread of the worker's main process that keeps ``key`` alive, and
    calls ``also`` (the worker's slots of the dispatch window) on every beat.

    (Celery's own heartbeats are broadcast events we switch off; a key with a TTL is
    all /readyz and the tests need, and it disappears by itself when the worker dies.)
    """
    s = get_settings()

    def beat() -> None:
        while True:
            time.sleep(WORKER_KEY_TTL / 3)
            try:
                get_redis(s).set(key, value, ex=WORKER_KEY_TTL)
                also()
            except Exception:  # Redis away for a moment: try again next beat
                continue

    threading.Thread(target=beat, name="lineup-heartbeat", daemon=True).start()


@worker_ready.connect
def _on_worker_ready(sender: object = None, **_: object) -> None:
    s = get_settings()
    hostname = getattr(sender, "hostname", None) or "worker"
    key = worker_key(s, hostname)
    get_redis(s).set(key, str(os.getpid()), ex=WORKER_KEY_TTL)
    processes, lanes = _slots_of(sender, s)
    jobs = get_job_store(s)

    def publish() -> None:  # this worker's processes in the fair dispatch window
        for ln in lanes:
            jobs.publish_slots(ln, hostname, processes, WORKER_KEY_TTL)

    publish()
    _lanes[hostname] = lanes
    _start_heartbeat(key, str(os.getpid()), publish)
    with contextlib.suppress(Exception):  # the window grew: hand out what waits
        dispatch_ready(jobs, s)
    # the leases of this worker's pool children are kept from here (a child in a long
    # native call cannot renew its own); every worker also runs a reaper (one acts)
    start_lease_keeper(s, get_job_store(s))
    start_reaper(s, get_job_store(s), "worker")
    global _dispatcher
    _dispatcher = start_webhook_dispatcher(s)
    # the built-in car family is there from the first start (idempotent, one worker wins)
    if s.register_builtin:
        try:
            ensure_builtin(s)
        except Exception:  # never keep a worker from serving because of this

            logging.getLogger(__name__).exception("registering the built-in set failed")


_dispatcher: Dispatcher | None = None
#: the lanes whose dispatch window each worker node of this process joined
_lanes: dict[str, list[str]] = {}


def _slots_of(sender: object, s: Settings) -> tuple[int, list[str]]:
    """``(processes, lanes)`` of this worker: its pool's size (1 for the solo pool) and
    the lanes whose queues it consumes (both when Celery does not say)."""
    controller = getattr(sender, "controller", None)
    solo = "solo" in str(getattr(controller, "pool_cls", "")).lower()
    processes = 1 if solo else int(getattr(controller, "concurrency", 0) or
                                   s.worker_concurrency)
    names: set[str] = set()
    with contextlib.suppress(Exception):
        names = {q.name for q in sender.task_consumer.queues}  # type: ignore[attr-defined]
    lanes = [ln for ln, q in (("spectral", s.queue_spectral), ("neural", s.queue_neural))
             if not names or queue_name(s, q) in names]
    return processes, lanes or ["spectral", "neural"]


@task_postrun.connect
def _after_task(**_: object) -> None:
    """A job ended in this pool process: its slot is free, give out the next job
    (fair scheduling; the reaper's pass is the backstop)."""
    s = get_settings()
    with contextlib.suppress(Exception):
        dispatch_ready(get_job_store(s), s)


def start_webhook_dispatcher(settings: Settings) -> Dispatcher:
    """The webhook deliveries of this worker: threads of its main process.

    Not pool tasks: a delivery never waits behind a long job, never holds a pool slot,
    and its retries live in Redis (jobs.webhooks explains why not Celery countdowns).
    """
    jobs = get_job_store(settings)

    def load_job(job_id: str) -> tuple[str, dict] | None:
        rec = jobs.get(job_id)
        return None if rec is None else (rec.tenant, job_public(rec).model_dump(mode="json"))

    store = WebhookStore(get_redis(settings), settings.namespace, settings.result_ttl_seconds)
    return Dispatcher(store, load_job, networks=settings.webhook_networks,
                      timeout=settings.webhook_timeout, threads=settings.webhook_threads,
                      per_tenant=settings.webhook_threads_per_tenant,
                      schedule=settings.webhook_schedule).start()


@worker_shutdown.connect
def _on_worker_shutdown(sender: object = None, **_: object) -> None:
    if _dispatcher is not None:
        _dispatcher.stop()
    s = get_settings()
    hostname = getattr(sender, "hostname", None) or "worker"
    with contextlib.suppress(Exception):  # Redis already gone: nothing to clean
        get_redis(s).delete(worker_key(s, hostname))
        for ln in _lanes.pop(hostname, []):
            get_job_store(s).withdraw_slots(ln, hostname)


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
    elif isinstance(exception, RedisError | OperationalError):
        # Celery's own bookkeeping around the task met a Redis outage: not the job's
        # fault, and its record is ours -- finished already, or re-queued by the reaper
        return
    else:
        err = problem(
            "internal-error", "Internal error", 500,
            f"the job's task failed ({type(exception).__name__}); the server log has the "
            f"details under job id {job_id}", "internal",
        )

    with contextlib.suppress(Exception):  # Redis away: the record stays as it was
        get_job_store(s).mark_failed(job_id, err)
