"""The worker's pool processes apply the thread policy with the worker's concurrency."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from lineup import threads as th


@pytest.fixture
def restore_policy():  # noqa: ANN201
    before = th.current_policy()
    yield
    if th._LIMITER is not None:
        th._LIMITER.restore_original_limits()
    th._CURRENT = before


def test_pool_process_divides_the_cores_by_the_concurrency(restore_policy, monkeypatch) -> None:
    monkeypatch.delenv("LINEUP_THREADS", raising=False)
    from worker import celery_app

    monkeypatch.setattr(celery_app, "_jobs_at_once", 1)
    celery_app._on_worker_init(sender=SimpleNamespace(concurrency=2))
    celery_app._on_worker_process_init()
    p = th.current_policy()
    assert p is not None and p.jobs_at_once == 2
    if celery_app.get_settings().threads is None:
        assert p.source == "policy" and p.threads == th.threads_per_job(p.cores, 2)
    assert p.threads <= p.cores


def test_pool_process_keeps_freed_memory(restore_policy, monkeypatch) -> None:
    """Each pool process fixes glibc's malloc thresholds (lineup.allocator), so a
    fresh worker's first stylize steps do not fault their memory in every step."""
    from worker import celery_app

    calls: list[int] = []
    monkeypatch.setattr(celery_app, "keep_freed_memory", lambda: calls.append(1) or True)
    celery_app._on_worker_process_init()
    assert calls == [1]
