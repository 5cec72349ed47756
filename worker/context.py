"""What a job kind's handler gets: :class:`JobContext`, with its :class:`Reporter`.

Apart from :mod:`worker.runner` (which builds them and runs the handlers) so that the
kinds (:mod:`worker.kinds`) import the context and the runner imports the kinds,
never the other way round.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np
from redis.exceptions import RedisError

from jobs import metrics
from jobs.config import Settings
from jobs.contract import ContractModel
from jobs.store import JobRecord, JobStore
from lineup.store import ArtifactStore

log = logging.getLogger("lineup.worker")

P = TypeVar("P", bound=ContractModel)


class JobCanceled(Exception):  # noqa: N818 - a signal, not an error
    """Raised inside a job when its cancel was requested."""


class Reporter:
    """Progress callback handed to the library: ``reporter(fraction, stage, info=None)``.

    Writes at most one progress update per ``min_interval`` seconds (stage changes
    always go through), maps ``fraction`` into ``[lo, hi]`` of the whole job for
    multi-step jobs (:meth:`part`), and raises :class:`JobCanceled` when the job's
    cancel flag is set.
    """

    def __init__(
        self, jobs: JobStore, job_id: str, lo: float = 0.0, hi: float = 1.0,
        min_interval: float = 0.2, prefix: str = "", stop: threading.Event | None = None,
    ) -> None:
        self.jobs, self.job_id = jobs, job_id
        #: set by the job's watch when its lease was lost: stop at the next report
        self.stop = stop
        self.lo, self.hi = lo, hi
        self.min_interval = min_interval
        self.prefix = prefix
        self._last_t = 0.0
        self._last_stage: str | None = None

    def part(self, lo: float, hi: float, prefix: str = "") -> Reporter:
        """A reporter for the sub-range ``[lo, hi]`` of this one (fractions of it)."""
        span = self.hi - self.lo
        return Reporter(
            self.jobs, self.job_id, self.lo + lo * span, self.lo + hi * span,
            self.min_interval, prefix or self.prefix, self.stop,
        )

    def check_cancel(self) -> None:
        lost = self.stop is not None and self.stop.is_set()
        if lost or self.jobs.is_cancel_requested(self.job_id):
            raise JobCanceled(self.job_id)

    def __call__(
        self, fraction: float, stage: str = "", info: dict[str, Any] | None = None
    ) -> None:
        now = time.monotonic()
        stage = f"{self.prefix}{stage}" if self.prefix else stage
        if stage == self._last_stage and now - self._last_t < self.min_interval:
            return
        self._last_t, self._last_stage = now, stage
        f = min(1.0, max(0.0, float(fraction)))
        try:
            self.check_cancel()
            self.jobs.set_progress(self.job_id, self.lo + f * (self.hi - self.lo), stage, info)
        except RedisError:  # progress is best effort: a Redis blip must not fail the job
            log.debug("progress not recorded: Redis unreachable")


@dataclass
class JobContext(Generic[P]):
    """What a handler gets: the record, its params as the kind's contract model
    (:mod:`jobs.contract`), the stores, the settings and the progress reporter."""

    record: JobRecord
    params: P
    jobs: JobStore
    store: ArtifactStore
    settings: Settings
    progress: Reporter

    @property
    def job_id(self) -> str:
        return self.record.id

    def result_key(self, name: str) -> str:
        return f"results/{self.job_id}/{name}"

    def put_json(self, name: str, obj: Any) -> str:
        key = self.result_key(name)
        self.store.put_bytes(key, json.dumps(obj, default=_json_default).encode())
        return key

    def count_basis_cache(self, cache: Any) -> dict[str, int]:
        hits, misses = int(getattr(cache, "hits", 0)), int(getattr(cache, "misses", 0))
        if hits:
            self.jobs.incr_counter(metrics.BASIS_CACHE, "hit", hits)
        if misses:
            self.jobs.incr_counter(metrics.BASIS_CACHE, "miss", misses)
        return {"hits": hits, "misses": misses}


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if hasattr(o, "model_dump"):
        return o.model_dump(mode="json")
    return str(o)


#: What a finished job does to other records: ``(record, jobs, status, result)`` with
#: status ``ready`` (succeeded), ``failed`` or ``canceled``.
AfterHook = Callable[[JobRecord, JobStore, str, "dict[str, Any] | None"], None]


@dataclass(frozen=True)
class JobKindSpec:
    """One kind in the worker's registry (:data:`worker.kinds.KINDS`).

    ``run`` computes the result; ``prepares_bases``: a succeeded job's input meshes
    have their bases in the cache (``POST /v1/preview`` may use them); ``after``: the
    kind's side effects on other records once the job ended, written before the job's
    own end so that whoever sees the job finished sees them.
    """

    run: Callable[[JobContext[Any]], ContractModel]
    prepares_bases: bool = False
    after: AfterHook | None = None
