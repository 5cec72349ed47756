"""A job's memory cap in its pool process, and the peak it reached.

:class:`JobMemory` lowers the process's soft ``RLIMIT_DATA`` to its data size now plus
the job's cap (:func:`jobs.budget.job_cap`: a little above the job's estimate) for the
length of the job, and raises it back afterwards (a soft limit may go up to the hard
one again without privileges). ``RLIMIT_DATA`` rather than ``RLIMIT_AS``: since Linux
4.7 it counts the private writable mappings a job allocates (heap, numpy's and
torch's arrays, thread stacks) but not the address space that shared libraries and
glibc's per-thread arena *reservations* take, which would make an address-space cap
trip on imports, not on data. An allocation past the cap fails: numpy raises
``MemoryError``, torch a ``RuntimeError`` (``DefaultCPUAllocator: can't allocate
memory``); :func:`is_memory_error` tells them, and the runner ends the job
``job-exceeded-memory`` -- the pool process, its neighbours and the machine live, and
the next job runs in the same process.

A sampler thread reads ``VmData`` every :data:`SAMPLE_SECONDS` for the job's peak
(what ``bench/estimates.py`` compares with the estimate).
"""

from __future__ import annotations

import logging
import threading
from types import TracebackType

log = logging.getLogger("lineup.worker")

SAMPLE_SECONDS = 0.02


def vm_data() -> int | None:
    """This process's ``VmData`` in bytes (None off Linux)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmData:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    return None


def is_memory_error(exc: BaseException) -> bool:
    """An allocation that failed: numpy's ``MemoryError``, torch's allocator error."""
    if isinstance(exc, MemoryError):
        return True
    msg = str(exc)
    return isinstance(exc, RuntimeError) and ("can't allocate memory" in msg
                                              or "not enough memory" in msg)


class JobMemory:
    """``with JobMemory(cap_bytes) as mem:`` the job's data may grow by ``cap_bytes``;
    ``mem.peak_bytes`` is how much it did (sampled), ``mem.cap_bytes`` the cap."""

    def __init__(self, cap_bytes: int | None) -> None:
        self.cap_bytes = cap_bytes
        self.peak_bytes = 0
        self._base: int | None = None
        self._old: tuple[int, int] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> JobMemory:
        if vm_data() is None:
            return self
        self._thread = threading.Thread(target=self._sample, name="lineup-memory",
                                        daemon=True)
        self._base = vm_data()
        self._thread.start()
        self._base = vm_data()  # the sampler's own stack is the worker's, not the job's
        if self.cap_bytes is not None and self._base is not None:
            self._set_cap(self._base + self.cap_bytes)
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self._observe()
        if self._old is not None:
            import resource

            resource.setrlimit(resource.RLIMIT_DATA, self._old)

    def _set_cap(self, limit: int) -> None:
        import resource  # lazy: POSIX only

        try:
            old = resource.getrlimit(resource.RLIMIT_DATA)
            hard = old[1]
            soft = limit if hard == resource.RLIM_INFINITY else min(limit, hard)
            resource.setrlimit(resource.RLIMIT_DATA, (soft, hard))
            self._old = old
        except (OSError, ValueError) as exc:  # not permitted here: run without the cap
            log.warning("could not cap the job's memory: %s", exc)

    def _observe(self) -> None:
        if self._base is None:
            return
        now = vm_data()
        if now is not None and self._base is not None:
            self.peak_bytes = max(self.peak_bytes, now - self._base)

    def _sample(self) -> None:
        while not self._stop.wait(SAMPLE_SECONDS):
            self._observe()
