"""Helpers of the lease and reaper tests (records of the test-only ``sleep`` kind)."""

from __future__ import annotations

from datetime import timedelta

from jobs.store import JobRecord, JobStore, utcnow


def sleep_job(jobs: JobStore, **params: object) -> JobRecord:
    """A stored ``queued`` record of the test kind ``sleep``."""
    return jobs.create(JobRecord(tenant="tenant-l", kind="sleep", params=params))


def backdate(jobs: JobStore, rec: JobRecord, seconds: float) -> None:
    """The record as if it had last changed ``seconds`` ago (its submit, for a queued
    job), written as it is stored."""
    got = jobs.get(rec.id)
    assert got is not None
    got.updated_at = utcnow() - timedelta(seconds=seconds)
    jobs.r.set(jobs.keys.job(rec.id), got.model_dump_json())
