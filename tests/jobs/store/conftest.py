"""Fixtures of the store's tests: records to store, and a namespace of one's own."""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from jobs.store import JobRecord, JobStore

NewJob = Callable[..., JobRecord]


@pytest.fixture()
def new_job() -> NewJob:
    """``new_job(tenant="tenant-a", kind="mix", **fields)``: an unsaved record."""

    def make(tenant: str = "tenant-a", kind: str = "mix", **kw: Any) -> JobRecord:
        return JobRecord(tenant=tenant, kind=kind, **kw)  # type: ignore[arg-type]

    return make


@pytest.fixture()
def own_store(jobs: JobStore) -> Iterator[JobStore]:
    """A store on a namespace of this test alone (counts and scans see nothing else)."""
    store = JobStore(jobs.r, f"{jobs.ns}-{uuid.uuid4().hex[:6]}")
    yield store
    store.purge_namespace()
