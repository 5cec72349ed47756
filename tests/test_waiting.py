"""``tests.waiting.wait_until``: returns the predicate's value, fails saying what it
waited for and what it saw last."""

from __future__ import annotations

import itertools
import time

import pytest

from tests.waiting import wait_until


def test_returns_the_first_truthy_value() -> None:
    calls = itertools.count()
    assert wait_until(lambda: next(calls) >= 2 and "ready", timeout=5, interval=0) == "ready"
    assert next(calls) == 3  # called until truthy, not after


def test_fails_with_the_message_and_the_last_value() -> None:
    values = iter(range(1000))
    t0 = time.monotonic()
    with pytest.raises(AssertionError) as err:
        wait_until(lambda: [] if next(values) < 999 else [1], timeout=0.2, interval=0.01,
                   message="the queue to fill")
    assert time.monotonic() - t0 >= 0.2
    assert "waiting for the queue to fill" in str(err.value)
    assert "after 0.2 s" in str(err.value) and "last value: []" in str(err.value)


def test_a_callable_message_is_read_only_on_failure() -> None:
    read = []
    assert wait_until(lambda: 1, 1, message=lambda: read.append(1) or "x") == 1
    assert not read
    with pytest.raises(AssertionError, match="waiting for log tail"):
        wait_until(lambda: 0, 0, message=lambda: "log tail")


def test_ignored_exceptions_mean_not_yet_others_end_the_wait() -> None:
    tries = itertools.count()

    def flaky() -> str:
        if next(tries) < 3:
            raise ConnectionError("refused")
        return "up"

    assert wait_until(flaky, 5, interval=0, ignore=(ConnectionError,)) == "up"
    with pytest.raises(AssertionError, match="last value: ConnectionError"):
        wait_until(lambda: (_ for _ in ()).throw(ConnectionError("x")), 0,
                   ignore=(ConnectionError,))
    with pytest.raises(ValueError):
        wait_until(lambda: int("x"), 5, ignore=(ConnectionError,))
