"""The worker's registry and the submit path know the test-only kinds only where a
test setting registers them (no Redis, no worker)."""

from __future__ import annotations

import pytest

from jobs.config import Settings
from jobs.contract import JOB_KINDS
from jobs.dispatch import submit
from jobs.store import JobRecord
from lineup.errors import LineupInputError
from worker.runner import kinds_for


def _settings(**kw: object) -> Settings:
    return Settings(_env_file=None, **kw)  # type: ignore[call-arg]


def test_the_registry_has_every_public_kind_and_test_kinds_only_when_enabled() -> None:
    assert set(kinds_for(_settings())) == set(JOB_KINDS)
    assert set(kinds_for(_settings(enable_test_tasks=True))) == {*JOB_KINDS, "sleep"}


def test_submit_refuses_a_test_kind_that_no_setting_registered() -> None:
    # refused before the store is touched (jobs=None would fail on any use)
    with pytest.raises(LineupInputError) as exc:
        submit(None, JobRecord(tenant="t", kind="sleep"), _settings())  # type: ignore[arg-type]
    assert exc.value.code == "unknown-kind"
