"""A job runs under a memory cap a little above its estimate (worker.memory); a wrong
estimate fails that job ``job-exceeded-memory`` -- not retried -- and the same worker
process runs the next job (issue 20). Real Redis, a real ``celery worker``."""

from __future__ import annotations

from pathlib import Path

import pytest

from jobs.budget import CAP_FACTOR, CAP_SLACK_BYTES, job_cap
from jobs.dispatch import submit
from jobs.runtime import get_job_store
from jobs.store import JobRecord, JobStatus, wait_for
from lineup.allocator import TRIM_THRESHOLD_BYTES
from tests.queue_fixtures import WorkerPool, make_settings, purge
from worker.memory import JobMemory, is_memory_error

pytestmark = pytest.mark.integration

MIB = 2**20
#: what else the process may free while a job's peak is sampled
SLACK = MIB


def test_an_allocation_past_the_cap_is_a_memory_error_and_the_cap_goes_away() -> None:
    # above glibc's largest mmap threshold (32 MiB) *and* the free heap top that
    # lineup.allocator lets a process keep (64 MiB; an in-process CLI test of the same
    # xdist worker may have set it): a request the heap's top chunk could serve maps
    # nothing new, and the data size would not see it (a 48 MiB one did not, once)
    size = TRIM_THRESHOLD_BYTES + 32 * MIB
    with JobMemory(size + 64 * MIB) as mem:
        with pytest.raises(MemoryError) as ei:
            bytearray(512 * MIB)
        assert is_memory_error(ei.value)
        ok = bytearray(size)
    # (less up to a page or so that the process let go meanwhile: the peak is the data
    # size's growth, and a 48 MiB allocation was once seen as 12 KiB short of it)
    assert mem.peak_bytes >= size - SLACK
    del ok
    after = bytearray(512 * MIB)  # the soft limit is back where it was
    assert len(after) == 512 * MIB
    assert is_memory_error(RuntimeError("DefaultCPUAllocator: can't allocate memory: ..."))
    assert not is_memory_error(RuntimeError("something else"))


def test_a_job_over_its_cap_fails_cleanly_and_the_worker_runs_the_next(
    pool: WorkerPool, tmp_path: Path
) -> None:
    """Estimated at 1 MiB, the cap is 1.5 x 1 MiB + 256 MiB = 257.5 MiB; the job holds
    1024 MiB -> job-exceeded-memory after one attempt; a 96 MiB job then succeeds in
    the same pool process (same pid), and a job without an estimate runs under the
    worker's budget."""
    s = make_settings(tmp_path, worker_memory_bytes=4096 * MIB)
    jobs = get_job_store(s)
    p = pool.start(s)
    try:
        big = JobRecord(tenant="t-mem", kind="sleep", memory_estimate_bytes=MIB,
                        params={"seconds": 0.2, "allocate_mb": 1024})
        rec = wait_for(jobs, submit(jobs, big, s).id, timeout=60)
        assert rec.status is JobStatus.failed, rec
        err = rec.error
        assert err["code"] == "job-exceeded-memory" and err["kind"] == "input"
        assert err["cap_bytes"] == job_cap(MIB, 4096 * MIB) == int(CAP_FACTOR * MIB) + \
            CAP_SLACK_BYTES
        assert err["estimated_bytes"] == MIB and rec.attempts == 1
        # 96 MiB: more than the free heap a pool process may keep (lineup.allocator's
        # 64 MiB), so the job's own mapping shows in its sampled peak
        small = JobRecord(tenant="t-mem", kind="sleep", memory_estimate_bytes=128 * MIB,
                          params={"seconds": 0.2, "allocate_mb": 96})
        ok = wait_for(jobs, submit(jobs, small, s).id, timeout=60)
        assert ok.status is JobStatus.succeeded, ok.error
        assert ok.memory_peak_bytes is not None and ok.memory_peak_bytes >= 96 * MIB - SLACK
        free = JobRecord(tenant="t-mem", kind="sleep", params={"seconds": 0.1, "n": 1})
        done = wait_for(jobs, submit(jobs, free, s).id, timeout=60)
        assert done.status is JobStatus.succeeded
        # the pool process that met the cap ran both later jobs: it lived on
        assert rec.worker == ok.worker == done.worker is not None
        assert done.result["pid"] == ok.result["pid"]
    finally:
        pool.stop(p)  # only this test's worker: the session's own serves later tests
        purge(s)
