"""The one way tests wait for something: :func:`wait_until`.

Every test that waits for a process, a job, a delivery or a server polls through it,
so a timeout always says what was awaited, for how long, and what was seen last.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def wait_until(
    predicate: Callable[[], T],
    timeout: float,
    interval: float = 0.05,
    message: str | Callable[[], str] = "",
    ignore: tuple[type[BaseException], ...] = (),
) -> T:
    """Call ``predicate`` every ``interval`` seconds until it returns a truthy value,
    and return that value; after ``timeout`` seconds raise ``AssertionError``.

    ``message`` says what is awaited (a callable is evaluated only on failure, e.g. to
    read a log tail). Exceptions of the ``ignore`` types count as "not yet" (e.g. a
    connection refused while a server starts); any other exception ends the wait at
    once, so a predicate can abort early (a process that exited, a wrong status).
    The predicate is always called at least once, and once more at the deadline.
    """
    deadline = time.monotonic() + timeout
    last: object = None
    while True:
        try:
            value = predicate()
        except ignore as exc:
            last = exc
        else:
            if value:
                return value
            last = value
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            what = message() if callable(message) else message
            what = what or getattr(predicate, "__name__", repr(predicate))
            raise AssertionError(
                f"timed out after {timeout:g} s waiting for {what}; last value: {last!r}"
            )
        time.sleep(min(interval, remaining))
