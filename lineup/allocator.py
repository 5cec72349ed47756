"""glibc's malloc thresholds for a process that steps torch: freed memory kept for reuse.

A stylize step allocates and frees some 16-24 MB of tensors (2000 working faces). With
glibc's defaults, the freed top of the heap goes back to the kernel whenever it is
larger than the *dynamic* trim threshold (twice the mmap threshold, which starts at
128 kB and only grows when an mmapped chunk is freed), so in a process's first
stylize every step faulted its memory in again: ~4000 minor faults per step, 22-36 ms
a step against 16-18 ms once the heap's layout happened to keep the memory (a later
run in the same process, a warm worker's later jobs; bench/service_step.py,
docs/performance.md). :func:`keep_freed_memory` fixes both thresholds at the top of
glibc's own dynamic range (mmap 32 MB, trim 64 MB): allocations below 32 MB come from
the heap, and up to 64 MB of freed heap stays mapped for the next step -- no more
than the dynamic rule may keep, only kept from the first step on.

Set once per process, next to the thread policy (:mod:`lineup.threads`): every
``lineup`` command (so also the processes of ``lineup api`` / ``worker`` / ``serve``)
and each worker pool process. A library caller keeps its own allocator settings.
"""

from __future__ import annotations

import ctypes
import functools

#: mallopt parameters (glibc malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: the top of glibc's dynamic range on 64-bit (DEFAULT_MMAP_THRESHOLD_MAX, twice it)
MMAP_THRESHOLD_BYTES = 32 * 2**20
TRIM_THRESHOLD_BYTES = 64 * 2**20


@functools.lru_cache(maxsize=1)
def _libc() -> ctypes.CDLL | None:
    """glibc, or None where there is no ``mallopt`` (musl, macOS, Windows)."""
    try:
        # the process's own symbols (libc among them): no ctypes.util.find_library,
        # which runs ldconfig (~20 ms of every CLI run)
        libc = ctypes.CDLL(None)
        libc.mallopt  # noqa: B018 - an AttributeError off glibc
        libc.gnu_get_libc_version  # noqa: B018 - musl has mallopt as a no-op stub
    except (OSError, AttributeError):
        return None
    return libc


def keep_freed_memory() -> bool:
    """Fix glibc's mmap / trim thresholds (module docstring); False where not glibc.

    Idempotent; the settings last for the process (fork children inherit them).
    """
    libc = _libc()
    if libc is None:
        return False
    ok = libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1
    return bool(libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) == 1 and ok)
