"""Metrics counters kept in Redis, so the API and every worker process count into
one number (:mod:`jobs.metrics` reads them at scrape time), and the state gauges."""

from __future__ import annotations

from typing import Any

from jobs.store.models import JobStatus
from jobs.store.part import StorePart, text

#: counter hashes the record transitions bump (``{ns}:metrics:{name}``)
CREATED = "created"
FINISHED = "finished"
DURATION = "duration"


class Counters(StorePart):
    """Counters, the job-duration histogram, and how many jobs are in each state."""

    #: upper bounds (seconds) of the ``lineup_job_duration_seconds`` buckets
    DURATION_BUCKETS = (0.1, 0.5, 1, 2, 5, 10, 30, 60, 120, 300, 600, 1800, 3600)

    def _count_created(self, pipe: Any, kind: str) -> None:
        pipe.hincrby(self.keys.metrics(CREATED), kind, 1)

    def _count_finished(self, pipe: Any, kind: str, status: JobStatus) -> None:
        pipe.hincrby(self.keys.metrics(FINISHED), f"{kind}|{status.value}", 1)

    def _observe_duration(self, pipe: Any, kind: str, seconds: float) -> None:
        hk = self.keys.metrics(DURATION)
        for b in self.DURATION_BUCKETS:
            if seconds <= b:
                pipe.hincrby(hk, f"{kind}|{b}", 1)
        pipe.hincrby(hk, f"{kind}|+Inf", 1)
        pipe.hincrbyfloat(hk, f"{kind}|sum", seconds)

    def incr_counter(self, name: str, field: str = "", amount: int = 1) -> int:
        """Bump a named counter (e.g. ``cache_hits``/kind); kept in Redis so the API and
        every worker process count into one number."""
        return int(self.r.hincrby(self.keys.metrics(name), field, amount))

    def counters(self, name: str) -> dict[str, float]:
        raw = self.r.hgetall(self.keys.metrics(name))
        return {text(k) or "": float(text(v) or 0) for k, v in raw.items()}

    def count_in_state(self, status: str) -> int:
        """Jobs now ``queued`` or ``running`` (the size of that state's index)."""
        return int(self.r.scard(self.keys.state(status)))

    def state_counts(self) -> dict[str, int]:
        """Jobs now queued / running, and jobs ever finished per terminal status."""
        out = {s: self.count_in_state(s) for s in ("queued", "running")}
        for s in ("succeeded", "failed", "canceled"):
            out[s] = 0
        for field, n in self.counters(FINISHED).items():
            out[field.split("|", 1)[1]] += int(n)
        return out
