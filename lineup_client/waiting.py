"""What ``wait()`` shares between the sync and async clients: progress reports,
deadlines, and reading a job's event stream with resumption."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

import httpx

from .errors import JobFailedError
from .sse import EventStreamParser, ServerSentEvent
from .types import TERMINAL_STATUSES, Job

ProgressCallback = Callable[[Mapping[str, Any]], None]
# statuses of GET /v1/jobs/{id}/events that mean "this service has no event stream":
# wait() polls instead (404 also when the job is unknown; the poll then raises it)
NO_STREAM_STATUSES = frozenset({404, 405, 406, 501})
STREAM_RECONNECTS = 5  # consecutive failed (re)connections before falling back to polls
KEEPALIVE_READ_TIMEOUT = 45.0  # the service sends a comment line at least every 15 s


class EventStreamUnavailableError(Exception):
    """The event stream cannot be used (any more): poll instead."""


class Progress:
    """Reports job snapshots to a callback, or to a tqdm bar for ``progress=True``."""

    def __init__(self, job_id: str, progress: ProgressCallback | bool | None) -> None:
        self.callback = progress if callable(progress) else None
        self.bar: Any = None
        if progress is True:
            try:
                from tqdm import tqdm  # optional: the `progress` extra
            except ImportError:
                pass
            else:
                self.bar = tqdm(total=100, unit="%", desc=job_id)

    def update(self, job: Mapping[str, Any]) -> None:
        if self.callback is not None:
            self.callback(job)
        if self.bar is not None:
            self.bar.n = round(100 * float(job.get("progress") or 0.0))
            eta = job.get("estimated_seconds")
            stage = str(job.get("stage") or job.get("status") or "")
            self.bar.set_postfix_str(stage + (f" (~{eta:.0f} s)" if eta else ""),
                                     refresh=False)
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class Deadline:
    def __init__(self, timeout: float | None) -> None:
        self.timeout = timeout
        self.at = None if timeout is None else time.monotonic() + timeout

    def remaining(self) -> float | None:
        return None if self.at is None else self.at - time.monotonic()

    def expired(self) -> bool:
        return self.at is not None and time.monotonic() >= self.at

    def read_timeout(self) -> float:
        left = self.remaining()
        return KEEPALIVE_READ_TIMEOUT if left is None else max(0.05, min(left, 45.0))

    def error(self, job: Mapping[str, Any]) -> TimeoutError:
        return TimeoutError(f"job {job.get('id')} still {job.get('status')} after "
                            f"{self.timeout} s")


def finished(job: Mapping[str, Any], raise_on_failure: bool) -> bool:
    """True when ``job`` is terminal; raises :class:`JobFailedError` if it failed."""
    if job.get("status") not in TERMINAL_STATUSES:
        return False
    if job.get("status") == "failed" and raise_on_failure:
        raise JobFailedError(job)
    return True


class StreamState:
    """The event stream of one job across reconnections (``Last-Event-ID``)."""

    def __init__(self, job_id: str) -> None:
        self.url = f"/v1/jobs/{job_id}/events"
        self.parser = EventStreamParser()
        self.failures = 0

    def request_headers(self) -> dict[str, str]:
        headers = {"Accept": "text/event-stream", "Cache-Control": "no-cache"}
        if self.parser.last_id:
            headers["Last-Event-ID"] = self.parser.last_id
        return headers

    def check_response(self, resp: httpx.Response) -> None:
        ctype = resp.headers.get("content-type", "")
        if resp.status_code in NO_STREAM_STATUSES or (
            resp.status_code == 200 and not ctype.startswith("text/event-stream")
        ):
            raise EventStreamUnavailableError(f"{resp.status_code} {ctype}")
        if resp.status_code != 200:
            self.connection_failed()
            return
        self.failures = 0

    def connection_failed(self) -> None:
        self.failures += 1
        if self.failures > STREAM_RECONNECTS:
            raise EventStreamUnavailableError("the event stream keeps failing")

    def reconnect_delay(self) -> float:
        base = (self.parser.retry_ms or 500) / 1000.0
        return min(10.0, base * 2 ** max(0, self.failures - 1))

    def feed(self, line: str) -> Job | None:
        """A job snapshot for each complete event (keep-alives give None)."""
        ev: ServerSentEvent | None = self.parser.feed(line)
        if ev is None:
            return None
        data = ev.json()
        return data if isinstance(data, dict) else None
