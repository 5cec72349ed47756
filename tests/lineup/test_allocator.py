"""glibc's malloc thresholds (lineup.allocator): freed memory kept for the next step.

The mechanism, counted in minor page faults (numbers, not timings): a step-like
pattern -- eight 4 MB blocks allocated, written and freed, five times -- faults its
pages in again every round with glibc's dynamic thresholds (the freed heap top is
trimmed back to the kernel) and not at all after :func:`keep_freed_memory`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from lineup import allocator

ROOT = Path(__file__).resolve().parents[2]

PATTERN = """
import ctypes, json, resource, sys
sys.path.insert(0, {root!r})
if {keep}:
    from lineup.allocator import keep_freed_memory
    assert keep_freed_memory()
libc = ctypes.CDLL("libc.so.6")
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
size, blocks, faults = 4 * 2**20, 8, []
for _ in range(5):
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    ptrs = [libc.malloc(size) for _ in range(blocks)]
    for p in ptrs:
        ctypes.memset(p, 1, size)
    for p in ptrs:
        libc.free(p)
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
print(json.dumps(faults))
"""

PAGES_PER_ROUND = 8 * 4 * 2**20 // 4096


def _faults(keep: bool) -> list[int]:
    out = subprocess.run([sys.executable, "-c", PATTERN.format(root=str(ROOT), keep=keep)],
                         capture_output=True, text=True, check=True, timeout=60)
    return json.loads(out.stdout)


@pytest.mark.skipif(allocator._libc() is None, reason="not glibc")
def test_kept_memory_is_not_faulted_in_again() -> None:
    default, kept = _faults(False), _faults(True)
    # the default trims the freed 32 MB each round: the later rounds fault it all in
    assert min(default[1:]) > PAGES_PER_ROUND // 2
    # kept: only the first round touches new pages
    assert max(kept[1:]) < PAGES_PER_ROUND // 20
    assert kept[0] > PAGES_PER_ROUND // 2


def test_off_glibc_it_says_so(monkeypatch) -> None:
    monkeypatch.setattr(allocator, "_libc", lambda: None)
    assert allocator.keep_freed_memory() is False


def test_every_cli_run_keeps_freed_memory(monkeypatch, capsys) -> None:
    from lineup import threads as th
    from lineup.cli import main

    calls: list[int] = []
    monkeypatch.setattr(allocator, "keep_freed_memory", lambda: calls.append(1) or True)
    before = th.current_policy()
    try:
        assert main(["doctor", "--json"]) == 0
    finally:  # main applied the thread policy in this process: undo it
        if th._LIMITER is not None:
            th._LIMITER.restore_original_limits()
        th._CURRENT = before
    assert calls == [1]


HUGEPAGE_CHILD = """
import json, os, sys
sys.path.insert(0, {root!r})
{before}
from lineup.allocator import transient_arrays_in_small_pages
set_now = transient_arrays_in_small_pages()
import numpy as np
from numpy._core import multiarray
# the switch's current value: setting it returns the previous one
was = multiarray._set_madvise_hugepage(True)
print(json.dumps({{"set": set_now, "env": os.environ.get("NUMPY_MADVISE_HUGEPAGE"),
                   "numpy_hugepage": bool(was)}}))
"""


@pytest.mark.parametrize(("before", "expected"), [
    ("", {"set": True, "env": "0", "numpy_hugepage": False}),  # before numpy: the env
    ("import numpy", {"set": True, "env": "0", "numpy_hugepage": False}),  # after: the switch
    # the caller's own choice wins
    ("os.environ['NUMPY_MADVISE_HUGEPAGE'] = '1'",
     {"set": False, "env": "1", "numpy_hugepage": True}),
])
def test_numpy_arrays_stop_asking_for_huge_pages_unless_the_caller_chose(
        before: str, expected: dict) -> None:
    env = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
    out = subprocess.run([sys.executable, "-c", HUGEPAGE_CHILD.format(root=str(ROOT),
                                                                     before=before)],
                         capture_output=True, text=True, check=True, env=env)
    got = json.loads(out.stdout)
    if sys.platform != "linux":  # numpy asks for huge pages on Linux only
        got["numpy_hugepage"] = expected["numpy_hugepage"]
    assert got == expected


def test_a_huge_page_buffer_is_zeroed_writable_memory_of_the_size() -> None:
    import numpy as np

    buf = allocator.huge_page_buffer(3 << 20)
    a = np.frombuffer(buf, np.float32)
    assert a.size == (3 << 20) // 4 and a.flags.writeable and not a.any()
    a[:] = 1.5
    assert float(a.sum()) == 1.5 * a.size
    assert len(allocator.huge_page_buffer(0)) == 0
