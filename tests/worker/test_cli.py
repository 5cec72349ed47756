"""``lineup worker`` (worker.cli): the production entry point serves jobs."""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from jobs.config import env_for_subprocess
from jobs.dispatch import submit
from jobs.runtime import get_job_store
from jobs.store import JobRecord, JobStatus, wait_for
from lineup_server.embedded import stop_worker, wait_for_workers
from tests.queue_fixtures import make_settings
from worker.cli import worker_argv

pytestmark = pytest.mark.integration


def test_worker_argv_uses_namespaced_queues(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LINEUP_NAMESPACE", "ns-x")
    from jobs.config import get_settings

    get_settings.cache_clear()
    try:
        argv = worker_argv(argparse.Namespace(concurrency=3, queues="neural", loglevel="info"))
    finally:
        get_settings.cache_clear()
    assert argv[argv.index("-Q") + 1] == "ns-x.neural"
    assert argv[argv.index("-c") + 1] == "3" and argv[argv.index("-l") + 1] == "INFO"
    assert "--without-gossip" in argv


def test_lineup_worker_serves_a_job(redis_up: None, tmp_path: Path) -> None:
    s = make_settings(tmp_path, "-cli")
    name = f"cli-test@{socket.gethostname()}"
    log = open(tmp_path / "worker.log", "wb")  # noqa: SIM115
    # `lineup worker` through the composition root (`python -m lineup_server` is the
    # console script without depending on how this checkout was installed)
    cmd = [sys.executable, "-m", "lineup_server", "worker"]
    proc = subprocess.Popen(
        [*cmd, "--concurrency", "1", "--name", name],
        env=env_for_subprocess(s), stdout=log, stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    proc.lineup_name = name  # type: ignore[attr-defined]
    jobs = get_job_store(s)
    key = f"{s.namespace}:worker:{name}"
    try:
        wait_for_workers(s, [proc], timeout=90)
        rec = submit(jobs, JobRecord(tenant="t", kind="sleep", params={"seconds": 0.1}), s)
        assert wait_for(jobs, rec.id, timeout=30).status is JobStatus.succeeded
        assert jobs.r.exists(key)
        stop_worker(proc)
        # warm shutdown (SIGTERM): the worker removed its liveness key on the way out
        assert proc.returncode is not None and not jobs.r.exists(key)
    finally:
        stop_worker(proc)
        log.close()
        jobs.purge_namespace()
