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

:func:`transient_arrays_in_small_pages` is the same kind of setting for the kernel's
pages: numpy asks for transparent huge pages (``madvise``) for every array from 4 MiB,
and on a machine whose THP mode is ``madvise`` with ``defrag=madvise`` (this one) a
fault in such an array compacts memory synchronously whenever no 2 MiB block is free --
which after a line-up and a 214 MiB store write is most of the time. Measured with the
job's own loop (line-up, GLB plan, GLB write of five 1.56M-vertex members, a new style
each time, one process; medians): plan 0.80-0.81 s with numpy's huge pages, 0.56-0.59 s
without, the whole job 2.08-2.14 s against 1.81-1.92 s. The long-lived buffers that are
gathered and scattered at random (the normals' workspace) ask for huge pages
themselves (:func:`huge_page_buffer`): compacted once, then few TLB misses.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import mmap
import os
import sys
from typing import Any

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


#: numpy's own switch, read when numpy is imported (numpy/__init__.py)
NUMPY_HUGEPAGE_ENV = "NUMPY_MADVISE_HUGEPAGE"


def transient_arrays_in_small_pages() -> bool:
    """numpy's arrays without the huge-page request (module docstring); False where
    the caller chose already (``NUMPY_MADVISE_HUGEPAGE`` set) or numpy has no switch.

    Before numpy is imported only the environment variable is set (so a CLI run that
    never imports numpy does not pay for it here; child processes inherit it)."""
    if NUMPY_HUGEPAGE_ENV in os.environ:
        return False
    os.environ[NUMPY_HUGEPAGE_ENV] = "0"
    np = sys.modules.get("numpy")
    if np is None:
        return True
    setter = getattr(getattr(getattr(np, "_core", None), "multiarray", None),
                     "_set_madvise_hugepage", None)
    if setter is None:
        return False
    setter(False)
    return True


def huge_page_buffer(nbytes: int) -> Any:
    """A zero-filled anonymous mapping of ``nbytes`` that asks the kernel for huge pages
    (``MADV_HUGEPAGE``), for ``np.frombuffer``; a plain ``bytearray`` where the platform
    has no such advice. For buffers kept and reused (the compaction is paid once)."""
    if nbytes <= 0 or not hasattr(mmap, "MADV_HUGEPAGE"):
        return bytearray(max(0, nbytes))
    buf = mmap.mmap(-1, nbytes)
    with contextlib.suppress(OSError):  # a kernel without THP: small pages, as any array
        buf.madvise(mmap.MADV_HUGEPAGE)
    return buf
