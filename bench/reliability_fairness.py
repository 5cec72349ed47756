"""Fairness case of bench/reliability.py: tenant b's first job while tenant a floods.

Against a private Redis (production persistence) and one real ``celery worker``
(prefork, concurrency 1, production defaults), per variant of ``Settings.scheduling``
in the same run -- ``fifo`` (the baseline: every job in Celery's queue at once, as
before) and ``fair`` (per-tenant pending sets and the dispatcher, jobs.store.fair):

1. tenant a submits ``--flood`` jobs of the ``sleep`` kind (``--flood-seconds`` each)
   at once;
2. once a's first job runs, tenant b submits one job of the same length;
3. measured: b's ``queue_position`` as its submit answers it, b's wait (its record's
   ``created_at`` -> ``started_at``), b's own run time, and how many of a's jobs
   started before b's; then a's remaining jobs are canceled (the backlog's drain is
   not the point and would take minutes).

The issue's target: b's wait about one job's duration (<= 1.5x with a flood, against
the same without); FIFO makes it the whole backlog.
"""

from __future__ import annotations

import statistics
import time
import uuid
from pathlib import Path
from typing import Any

from redis import Redis

from jobs.config import Settings
from jobs.dispatch import submit
from jobs.store import TERMINAL, JobRecord, JobStatus, JobStore
from lineup_server.embedded import EmbeddedRedis, free_port, start_worker, stop_worker
from lineup_server.embedded import wait_for_workers as _wait_workers


def _wait(jobs: JobStore, job_id: str, pred: Any, timeout: float) -> JobRecord:
    deadline = time.monotonic() + timeout
    while True:
        rec = jobs.get(job_id)
        if rec is not None and pred(rec):
            return rec
        if time.monotonic() > deadline:
            raise TimeoutError(f"{job_id}: {rec}")
        time.sleep(0.02)


def _variant(redis: EmbeddedRedis, tmp: Path, scheduling: str, n_flood: int,
             seconds: float) -> dict[str, Any]:
    s = Settings(redis_url=redis.url, namespace=f"fair-{scheduling}-{uuid.uuid4().hex[:6]}",
                 cache_dir=tmp / "store", enable_test_tasks=True, register_builtin=False,
                 json_logs=True, scheduling=scheduling)  # type: ignore[arg-type]
    jobs = JobStore(Redis.from_url(s.redis_url), s.namespace, s.result_ttl_seconds)
    worker = start_worker(s, log_path=tmp / f"worker-{scheduling}.log", concurrency=1)
    try:
        _wait_workers(s, [worker], timeout=120)
        flood = [submit(jobs, JobRecord(tenant="a", kind="sleep",
                                        params={"seconds": seconds, "n": i}), s,
                        use_cache=False) for i in range(n_flood)]
        _wait(jobs, flood[0].id, lambda r: r.status is not JobStatus.queued, 60)
        b = submit(jobs, JobRecord(tenant="b", kind="sleep", params={"seconds": seconds}), s,
                   use_cache=False)
        position = jobs.queue_position(b)
        done = _wait(jobs, b.id, lambda r: r.status in TERMINAL, 60 + 3 * n_flood * seconds)
        assert done.started_at is not None and done.finished_at is not None, done
        for f in flood:  # the rest of the backlog is not the point
            jobs.request_cancel(f.id)
        a_recs = [r for r in jobs.records([f.id for f in flood]) if r is not None]
        ran = [(r.finished_at - r.started_at).total_seconds() for r in a_recs
               if r.status is JobStatus.succeeded and r.started_at and r.finished_at]
        return {
            "scheduling": scheduling, "flood": n_flood, "job_seconds": seconds,
            "b_position": position,
            "b_wait_s": (done.started_at - done.created_at).total_seconds(),
            "b_run_s": (done.finished_at - done.started_at).total_seconds(),
            "a_started_before_b": sum(1 for r in a_recs if r.started_at is not None
                                      and r.started_at < done.started_at),
            "a_job_median_s": statistics.median(ran) if ran else None,
        }
    finally:
        stop_worker(worker, timeout=10)


def run_fairness(tmp: Path, n_flood: int = 200, seconds: float = 0.2) -> list[dict[str, Any]]:
    """Both variants on one private Redis and machine, FIFO first."""
    redis = EmbeddedRedis(tmp / "redis-data", port=free_port())
    redis.start()
    try:
        return [_variant(redis, tmp, v, n_flood, seconds) for v in ("fifo", "fair")]
    finally:
        redis.stop()


def print_fairness_table(rows: list[dict[str, Any]]) -> None:
    print("\nfairness: tenant b's first job while tenant a's backlog waits "
          f"({rows[0]['flood']} jobs of {rows[0]['job_seconds']} s, 1 worker process)")
    print(f"{'scheduling':<11}{'b position':>11}{'b wait s':>10}{'b run s':>9}"
          f"{'wait/run':>9}{'a before b':>11}")
    for r in rows:
        ratio = r["b_wait_s"] / r["b_run_s"] if r["b_run_s"] else float("nan")
        print(f"{r['scheduling']:<11}{r['b_position']!s:>11}{r['b_wait_s']:>10.2f}"
              f"{r['b_run_s']:>9.2f}{ratio:>9.2f}{r['a_started_before_b']:>11}")
