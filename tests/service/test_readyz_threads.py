"""The thread policy as /readyz reports it (lineup.threads), and LINEUP_THREADS in Settings."""

from __future__ import annotations

from fastapi.testclient import TestClient

from jobs.config import Settings
from lineup.threads import plan_threads, threads_per_job


def test_settings_threads_auto_is_the_policy() -> None:
    assert Settings(threads="auto").threads is None
    assert Settings(threads="").threads is None
    assert Settings(threads=0).threads is None
    assert Settings(threads="3").threads == 3


def test_readyz_reports_the_api_and_worker_policy(client: TestClient,
                                                  api_settings: Settings) -> None:
    r = client.get("/readyz")
    assert r.status_code == 200, r.text
    t = r.json()["threads"]
    api, worker = t["api"], t["worker"]
    assert api["set"] is True  # create_app applied it
    expected = plan_threads(1, override=api_settings.threads)
    assert (api["cores"], api["threads"]) == (expected.cores, expected.threads)
    assert api["threads"] <= api["cores"]
    assert worker["jobs_at_once"] == api_settings.worker_concurrency
    if api_settings.threads is None:
        assert worker["threads"] == threads_per_job(worker["cores"],
                                                    api_settings.worker_concurrency)
    assert worker["threads"] <= worker["cores"]
