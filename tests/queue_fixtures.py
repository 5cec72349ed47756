"""Fixtures of the queue tests (jobs/, worker/; a plugin of tests/conftest.py).

The real Redis on 127.0.0.1:6379 and real workers.

Each test session gets its own namespace (Redis key prefix *and* Celery queue names,
see ``worker.celery_app``), so it never sees another run's jobs, and every key of it
is deleted at the end. Workers are real ``celery worker`` subprocesses (prefork pool),
started with the short queue timings the SIGKILL test needs.
"""

from __future__ import annotations

import subprocess
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from redis import Redis

from jobs.config import Settings
from jobs.runtime import get_job_store
from jobs.store import JobStore
from lineup_server.embedded import start_worker, stop_worker, wait_for_workers

REDIS_URL = "redis://127.0.0.1:6379/0"


def _redis_up() -> bool:
    try:
        return bool(Redis.from_url(REDIS_URL, socket_connect_timeout=1).ping())
    except Exception:
        return False


def make_settings(
    tmp: Path, suffix: str = "", *, fast_recovery: bool = False, production: bool = False
) -> Settings:
    """Settings of a fresh namespace; ``fast_recovery``: the SIGKILL test's timings;
    ``production``: every timing at its production default (lease, reaper, visibility
    timeout, time limits)."""
    timing = {} if production else (
        # the measured recovery settings of issue 3: a killed task is back in ~15 s
        {"visibility_timeout": 10, "unacked_restore_interval": 5,
         "task_time_limit": 8, "task_soft_time_limit": 7}
        if fast_recovery
        else {"visibility_timeout": 240, "unacked_restore_interval": 5,
              "task_time_limit": 200, "task_soft_time_limit": 180}
    )
    return Settings(
        redis_url=REDIS_URL,
        namespace=f"lineup-test-{uuid.uuid4().hex[:10]}{suffix}",
        cache_dir=tmp,
        enable_test_tasks=True,
        register_builtin=False,
        max_attempts=3,
        json_logs=False,
        log_level="INFO",
        **timing,
    )


@pytest.fixture(scope="session")
def redis_up() -> None:
    if not _redis_up():
        pytest.skip(f"no Redis at {REDIS_URL}")


@pytest.fixture(scope="session")
def wsettings(redis_up: None, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Settings]:
    s = make_settings(tmp_path_factory.mktemp("store"))
    yield s
    get_job_store(s).purge_namespace()


@pytest.fixture(scope="session")
def jobs(wsettings: Settings) -> JobStore:
    return get_job_store(wsettings)


class WorkerPool:
    """Starts and always stops worker subprocesses (by their process group)."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: list[subprocess.Popen[bytes]] = []

    def start(self, settings: Settings, **kw: object) -> subprocess.Popen[bytes]:
        log = self.log_dir / f"worker-{len(self.procs)}.log"
        p = start_worker(settings, log_path=log, concurrency=1, **kw)
        p.log_path = log  # type: ignore[attr-defined]
        self.procs.append(p)
        wait_for_workers(settings, [p], timeout=90)
        return p

    def stop_all(self) -> None:
        for p in self.procs:
            stop_worker(p, timeout=10)


@pytest.fixture(scope="session")
def pool(tmp_path_factory: pytest.TempPathFactory) -> Iterator[WorkerPool]:
    wp = WorkerPool(tmp_path_factory.mktemp("worker-logs"))
    yield wp
    wp.stop_all()


@pytest.fixture(scope="session")
def worker(pool: WorkerPool, wsettings: Settings) -> subprocess.Popen[bytes]:
    """One worker serving the session namespace for all tests that just need one."""
    return pool.start(wsettings)
