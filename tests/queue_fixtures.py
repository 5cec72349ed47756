"""The queue fixtures (a plugin of tests/conftest.py): one Redis URL, one settings
factory, one worker pool, for the tests of jobs/, worker/ and the API alike.

* ``REDIS_URL``: the Redis every test talks to, ``LINEUP_TEST_REDIS_URL`` or
  ``redis://127.0.0.1:6379/0``; named here and nowhere else.
* :func:`make_settings`: the settings of a fresh namespace (Redis key prefix *and*
  Celery queue names, see ``worker.celery_app``), so a test never sees another run's
  jobs; whoever makes one purges it at the end.
* ``redis_up``: every fixture and test that needs Redis depends on it, and this plugin
  marks each test that (transitively) uses it ``integration``, so
  ``pytest -m "not integration"`` never needs Redis.
* :class:`WorkerPool` / ``pool``: real ``celery worker`` subprocesses, started on
  demand and always stopped (by their process group).
"""

from __future__ import annotations

import os
import subprocess
import uuid
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
from redis import Redis

from jobs.config import Settings
from jobs.runtime import get_job_store
from jobs.store import JobRecord, JobStatus, JobStore
from lineup_server.embedded import start_worker, stop_worker, wait_for_workers
from tests.waiting import wait_until

REDIS_URL = os.environ.get("LINEUP_TEST_REDIS_URL", "redis://127.0.0.1:6379/0")

# the two tenants of the API tests (``make_settings(api=True)`` knows their keys)
KEY_A = "key-tenant-a-0123456789"
KEY_B = "key-tenant-b-9876543210"

# the fixtures every Redis-using test reaches through (``redis_up`` is the root the
# others depend on): such a test is ``integration``
REDIS_FIXTURES = frozenset({"redis_up"})


@pytest.hookimpl(tryfirst=True)  # before ``-m`` deselects by marker
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """A test that reaches Redis through a fixture is ``integration``, whether or not
    its module says so: so ``pytest -m "not integration"`` runs with no Redis at all."""
    for item in items:
        if REDIS_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.integration)


def redis_reachable(url: str = REDIS_URL) -> bool:
    """Whether a Redis answers PING at ``url`` within a second."""
    try:
        return bool(Redis.from_url(url, socket_connect_timeout=1).ping())
    except Exception:
        return False


# the queue timings of each profile (None: every timing at its production default)
_TIMINGS: dict[str, dict[str, Any]] = {
    # what the queue tests run with: long enough that no test job is ever redelivered
    "tests": {"visibility_timeout": 240, "unacked_restore_interval": 5,
              "task_time_limit": 200, "task_soft_time_limit": 180},
    # the measured recovery settings of issue 3: a killed task is back in ~15 s
    "fast_recovery": {"visibility_timeout": 10, "unacked_restore_interval": 5,
                      "task_time_limit": 8, "task_soft_time_limit": 7},
    "production": {},
    # the API tests' jobs are small
    "api": {"visibility_timeout": 30, "unacked_restore_interval": 5,
            "task_time_limit": 25, "task_soft_time_limit": 20},
}

# what an API test namespace adds: two tenants, the built-in set, tight request limits
_API: dict[str, Any] = {
    "api_keys": f"{KEY_A}=tenant-a,{KEY_B}=tenant-b",
    "register_builtin": True,
    # small bases: the built-in set's job must stay cheap on a 2-core box
    "prototype_basis_k": 16,
    "max_upload_bytes": 2_000_000,
    "max_json_bytes": 64 * 1024,
    "max_vertices": 20_000,
    "log_level": "WARNING",
}


def make_settings(
    data_dir: Path, suffix: str = "", *, api: bool = False, fast_recovery: bool = False,
    production: bool = False, **over: Any,
) -> Settings:
    """Settings of a fresh namespace on ``REDIS_URL`` (``.env`` and ``LINEUP_*`` of the
    environment are not read for what is set here), data under ``data_dir``.

    The queue tests' defaults: test job kinds on, no built-in set, 3 attempts.
    ``api``: the API tests' namespace (``lineup-apitest-*``: tenants A and B, the
    built-in set with small bases, tight request limits, short time limits).
    ``fast_recovery``: the SIGKILL tests' timings; ``production``: every timing at its
    production default (lease, reaper, visibility timeout, time limits).
    ``over``: any other field.
    """
    profile = ("production" if production else "fast_recovery" if fast_recovery
               else "api" if api else "tests")
    base: dict[str, Any] = {
        "redis_url": REDIS_URL,
        "namespace": f"lineup-{'apitest' if api else 'test'}-{uuid.uuid4().hex[:10]}{suffix}",
        "cache_dir": data_dir,
        "json_logs": False,
        "log_level": "INFO",
        **({} if api else {"enable_test_tasks": True, "register_builtin": False,
                           "max_attempts": 3}),
        **(_API if api else {}),
        **_TIMINGS[profile],
    }
    base.update(over)
    return Settings(_env_file=None, **base)  # type: ignore[call-arg]


def purge(target: Settings | str) -> None:
    """Delete every key of a namespace: that of ``target``'s settings, or the namespace
    named ``target`` on ``REDIS_URL``."""
    url, ns = (REDIS_URL, target) if isinstance(target, str) else (target.redis_url,
                                                                    target.namespace)
    JobStore(Redis.from_url(url), ns).purge_namespace()


def wait_running(jobs: JobStore, job_id: str, stage: str, timeout: float) -> JobRecord:
    """Until the job runs and reports ``stage`` from inside its handler; its record."""

    def in_stage() -> JobRecord | None:
        rec = jobs.get(job_id)
        return rec if rec and rec.status is JobStatus.running and rec.stage == stage else None

    return wait_until(in_stage, timeout,
                      message=lambda: f"{job_id} to run {stage!r}: {jobs.get(job_id)}")


@pytest.fixture(scope="session")
def redis_up() -> None:
    """Skips (a failure under LINEUP_STRICT_SKIPS=1) when ``REDIS_URL`` does not answer."""
    if not redis_reachable():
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
    """Starts worker subprocesses (one task at a time each) and always stops them."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: list[subprocess.Popen[bytes]] = []  # started and not yet stopped
        self.started = 0

    def start(self, settings: Settings, **kw: object) -> subprocess.Popen[bytes]:
        """One worker on the queues of ``settings``, once it said it is ready; ``kw``
        goes to ``start_worker`` (e.g. ``pool="solo"``). Its log: ``p.log_path``."""
        log = self.log_dir / f"worker-{self.started}.log"
        self.started += 1
        p = start_worker(settings, log_path=log, **{"concurrency": 1, **kw})
        p.log_path = log  # type: ignore[attr-defined]
        self.procs.append(p)
        wait_for_workers(settings, [p], timeout=90)
        return p

    def stop(self, p: subprocess.Popen[bytes]) -> None:
        """Warm shutdown, then SIGKILL of its whole process group."""
        if p in self.procs:
            self.procs.remove(p)
        stop_worker(p, timeout=10)

    def stop_all(self) -> None:
        """Every worker at once: each warm shutdown may wait out its timeout, and
        one after another they added up to tens of seconds at the session's end."""
        procs, self.procs = list(self.procs), []
        with ThreadPoolExecutor(max_workers=max(1, len(procs))) as ex:
            list(ex.map(lambda p: stop_worker(p, timeout=10), procs))


@pytest.fixture(scope="session")
def pool(redis_up: None, tmp_path_factory: pytest.TempPathFactory) -> Iterator[WorkerPool]:
    wp = WorkerPool(tmp_path_factory.mktemp("worker-logs"))
    yield wp
    wp.stop_all()


@pytest.fixture(scope="session")
def worker(pool: WorkerPool, wsettings: Settings) -> Iterator[subprocess.Popen[bytes]]:
    """One worker serving the session namespace for all tests that just need one
    (stopped before the namespace is purged)."""
    p = pool.start(wsettings)
    yield p
    pool.stop(p)
