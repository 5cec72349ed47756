"""The shared counters and state counts follow the record transitions."""

from __future__ import annotations

import pytest

from jobs.store import JobStore
from tests.jobs.store.conftest import NewJob

pytestmark = pytest.mark.integration


def test_state_counts_follow_transitions(own_store: JobStore, new_job: NewJob) -> None:
    store = own_store
    a, b, c = (store.create(new_job(kind="basis")) for _ in range(3))
    store.mark_running(a.id)
    store.mark_running(b.id)
    store.mark_failed(b.id, {"code": "x"})
    assert store.state_counts() == {
        "queued": 1, "running": 1, "succeeded": 0, "failed": 1, "canceled": 0
    }
    store.request_cancel(c.id)
    store.mark_succeeded(a.id, {})
    assert store.state_counts() == {
        "queued": 0, "running": 0, "succeeded": 1, "failed": 1, "canceled": 1
    }
    assert store.counters("created") == {"basis": 3.0}
    assert store.counters("duration")["basis|+Inf"] == 2.0  # a and b ran; c never started


def test_named_counters_are_shared(own_store: JobStore) -> None:
    assert own_store.incr_counter("cache_hits", "mix") == 1
    other_process = JobStore(own_store.r, own_store.ns)
    assert other_process.incr_counter("cache_hits", "mix", 2) == 3
    assert own_store.counters("cache_hits") == {"mix": 3.0}
