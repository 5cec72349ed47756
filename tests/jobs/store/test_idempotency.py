"""Idempotency keys: the first writer wins, per tenant."""

from __future__ import annotations

import pytest

from jobs.store import JobStore, body_hash

pytestmark = pytest.mark.integration


def test_idempotency_first_writer_wins(jobs: JobStore) -> None:
    h1, h2 = body_hash({"a": 1, "b": [1, 2]}), body_hash({"b": [1, 2], "a": 1})
    assert h1 == h2  # key order does not matter
    assert body_hash({"a": 2}) != h1
    assert jobs.get_idempotency("t1", "key-1") is None
    assert jobs.set_idempotency("t1", "key-1", "j_first", h1) == ("j_first", h1)
    # a second request with the same key gets the first job, whatever it sends
    assert jobs.set_idempotency("t1", "key-1", "j_second", "other") == ("j_first", h1)
    assert jobs.get_idempotency("t1", "key-1") == ("j_first", h1)
    # keys are per tenant
    assert jobs.get_idempotency("t2", "key-1") is None
    jobs.clear_idempotency("t1", "key-1")
    assert jobs.get_idempotency("t1", "key-1") is None
