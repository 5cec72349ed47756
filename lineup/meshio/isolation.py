"""Parsing in a child process whose address space is capped.

A parse can peak at many times the file size, and OCCT tessellating a small STEP file
can run away or crash; a server must pay neither in its own memory. The child is a
plain ``python -c`` process rather than multiprocessing: it works from a threaded
server, from a daemonic pool process, and never re-imports the caller's ``__main__``.
Its start (~1 s of imports) is paid only by large files (and by every CAD file: OCCT
adds ~1 s more).

The protocol: the parent writes an 8-byte length, the pickled ``(ft, limits, cad,
validated, finish)`` and the file to the child's stdin; the child writes one tuple to
its stdout (``("ok", V, F, report)``, ``("finished", value)``, ``("memory",)``,
``("error", kind, code, detail, extra)``: exceptions with keyword arguments do not
pickle, or ``("failed", type name, message)``: anything else ``finish`` raised),
pickled with protocol 5 and the arrays' bytes out of band, so the parent holds each
array once.

``finish``: a caller that needs only what is *derived* from the arrays (a server
storing an upload: hashes, reports, the encoded blob) passes a picklable callable
(a module-level function, or a :func:`functools.partial` of one) that the child
calls on ``(V, F, report)``; only its small return value comes back, and the arrays
never enter the caller. It is unpickled -- its module imported -- before the
address-space cap, so its imports are not charged to the parse.

CAD is bounded three ways: the address-space cap, a CPU-time limit
(``RLIMIT_CPU`` = ``MeshLimits.cad_cpu_seconds``: OCCT past it gets SIGXCPU; a
``finish`` gets as much again after the tessellation) and at most
``MeshLimits.cad_concurrency`` CAD children per process (a semaphore).
"""

from __future__ import annotations

import contextlib
import logging
import os
import pickle
import signal
import subprocess
import sys
import tempfile
import threading
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..cad import CadParams, CadSupportMissingError
from ..errors import CadBusyError, DecoderMissingError, MeshError, MeshTooLargeError
from .limits import MeshLimits
from .parse import read_with_bodies, tessellate_cad
from .validation import validate

_log = logging.getLogger(__name__)

#: Seconds a child may take to parse one file.
ISOLATED_PARSE_TIMEOUT = 120.0

#: Where the child finds this package: the directory that holds ``lineup/``.
_ROOT = str(Path(__file__).resolve().parents[2])


class Finished(NamedTuple):
    """What the child's ``finish`` returned (:func:`parse_isolated` with ``finish``)."""

    value: Any


#: ``finish`` of :func:`parse_isolated`: ``(V, F, parse report) -> small picklable value``
Finish = Callable[[np.ndarray, np.ndarray, "dict[str, Any] | None"], Any]


def parse_isolated(data: bytes, ft: str, limits: MeshLimits, cad: CadParams | None, *,
                   validated: bool = False, finish: Finish | None = None
                   ) -> tuple[np.ndarray, np.ndarray, dict[str, Any] | None] | Finished:
    """Parse (or, with ``cad``, tessellate) in a child process whose address space may
    grow by ``limits.parse_memory_bytes``; the caller grows only by the arrays returned
    (they come back as out-of-band pickle buffers, read straight into their arrays).
    OCCT crashing or running away ends the child, never the caller.

    A mesh file must have passed :func:`lineup.meshio.parse.preflight` in the caller.
    ``validated``: the child also runs :func:`~lineup.meshio.validate` on the result
    (its copies are paid in the child). ``finish``: the child also calls it on the
    (validated) arrays and only its return value comes back, as :class:`Finished` (see
    the module docstring). CAD children run under a CPU-time limit
    (``limits.cad_cpu_seconds``) and at most ``limits.cad_concurrency`` at once in
    this process (:data:`CAD_SLOT_WAIT` for a slot, then ``cad-busy``).

    Raises
    ------
    MeshError
        ``mesh-too-complex`` past the memory budget, the CPU-time limit or
        :data:`ISOLATED_PARSE_TIMEOUT`; ``cad-busy`` (503) when every CAD slot stayed
        taken; any error the child raised comes back as itself.
    IsolatedFinishError
        ``finish`` raised something other than a :class:`MeshError` or MemoryError (a
        store that failed): not the file's fault.
    """
    hint = "use a coarser tolerance" if cad is not None else "simplify or split it"
    if cad is None:
        outcome, stderr, rc = _run_child(data, ft, limits, None, hint, validated, finish)
    else:
        with _cad_slot(limits.cad_concurrency):
            outcome, stderr, rc = _run_child(data, ft, limits, cad, hint, validated, finish)
    if outcome is None and rc == -signal.SIGXCPU:
        raise MeshError(
            f"reading this .{ft} file took more than {limits.cad_cpu_seconds:g} s of CPU "
            f"time; {hint}", code="mesh-too-complex", limit_seconds=limits.cad_cpu_seconds,
        )
    if outcome is None:
        outcome = ("memory",)
    if outcome[0] == "ok":
        return outcome[1], outcome[2], outcome[3]
    if outcome[0] == "finished":
        return Finished(outcome[1])
    if outcome[0] == "failed":
        _log.warning("the parse child's finish failed: %s: %s; %s", outcome[1], outcome[2],
                     stderr[-1500:])
        raise IsolatedFinishError(f"{outcome[1]}: {outcome[2]}")
    if outcome[0] == "memory":
        _log.info("isolated parse ended with rc=%s: %s", rc, stderr[-500:])
        raise MeshError(
            f"reading this .{ft} file needs more than "
            f"{limits.parse_memory_bytes // 2**20} MiB (or it crashed the reader); {hint}",
            code="mesh-too-complex",
        )
    _, cls, code, detail, extra = outcome
    kinds = {"too-large": MeshTooLargeError, "cad-missing": CadSupportMissingError,
             "decoder-missing": DecoderMissingError}
    raise kinds.get(cls, MeshError)(detail, code=code, **extra)


class IsolatedFinishError(RuntimeError):
    """The child parsed the file but its ``finish`` failed (not the file's fault)."""


#: Seconds a CAD parse waits for one of this process's CAD slots before ``cad-busy``.
CAD_SLOT_WAIT = 30.0
_cad_slots: dict[int, threading.BoundedSemaphore] = {}
_cad_slots_lock = threading.Lock()


@contextmanager
def _cad_slot(n: int) -> Iterator[None]:
    """One of ``n`` CAD tessellations of this process (threads of a server share them)."""
    with _cad_slots_lock:
        sem = _cad_slots.setdefault(n, threading.BoundedSemaphore(n))
    if not sem.acquire(timeout=CAD_SLOT_WAIT):
        raise CadBusyError(
            f"{n} CAD file(s) are being tessellated on this server already; try again "
            "shortly", retry_after_seconds=5,
        )
    try:
        yield
    finally:
        sem.release()


def _run_child(data: bytes, ft: str, limits: MeshLimits, cad: CadParams | None, hint: str,
               validated: bool = False, finish: Finish | None = None
               ) -> tuple[tuple[Any, ...] | None, str, int]:
    """Start the child, hand it the request and the file, read its answer:
    ``(outcome or None when it gave none, the tail of its stderr, exit status)``."""
    inner = replace(limits, isolate_above_bytes=None, isolate_estimate_above_bytes=None,
                    isolate_cad=False)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([_ROOT, os.environ.get("PYTHONPATH", "")]))
    request = pickle.dumps((ft, inner, cad, validated, finish)) + b"\n"
    with tempfile.TemporaryFile() as err:  # a file, not a pipe: never a full-pipe stall
        proc = subprocess.Popen(
            [sys.executable, "-c",
             "from lineup.meshio.isolation import child_main; child_main()"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err, env=env,
        )
        timer = threading.Timer(ISOLATED_PARSE_TIMEOUT, proc.kill)
        timer.start()
        try:
            outcome = _exchange(proc, request, data)
            proc.wait()
        finally:
            timer.cancel()
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        timed_out = not timer.is_alive() and proc.returncode == -signal.SIGKILL
        err.seek(0)
        stderr = err.read()[-2000:].decode("utf-8", "replace")
    if timed_out and outcome is None:
        raise MeshError(
            f"reading this .{ft} file took longer than {ISOLATED_PARSE_TIMEOUT:.0f} s; {hint}",
            code="mesh-too-complex",
        )
    return outcome, stderr, proc.returncode


def _exchange(proc: subprocess.Popen[bytes], request: bytes, data: bytes
              ) -> tuple[Any, ...] | None:
    """Write the request and the file, read the answer (None when the child died)."""
    assert proc.stdin is not None and proc.stdout is not None
    try:
        # header and file written separately: no concatenated copy of a 50 MB upload
        # (the child reads all of stdin before it writes anything)
        proc.stdin.write(len(request).to_bytes(8, "little") + request)
        proc.stdin.write(data)
        proc.stdin.close()
    except BrokenPipeError:  # the child died early; its exit status says why
        return None
    try:
        head = _read_exact(proc.stdout, int.from_bytes(_read_exact(proc.stdout, 8), "little"))
        buffers = []
        for _ in range(int.from_bytes(_read_exact(proc.stdout, 8), "little")):
            buf = bytearray(int.from_bytes(_read_exact(proc.stdout, 8), "little"))
            _read_into(proc.stdout, buf)
            buffers.append(buf)
        return pickle.loads(head, buffers=buffers)  # the arrays are views of the buffers
    except (EOFError, pickle.UnpicklingError):
        return None


def _read_exact(fh: Any, n: int) -> bytes:
    buf = bytearray(n)
    _read_into(fh, buf)
    return bytes(buf)


def _read_into(fh: Any, buf: bytearray) -> None:
    view, pos = memoryview(buf), 0
    while pos < len(buf):
        got = fh.readinto(view[pos:])
        if not got:
            raise EOFError("the parse child ended its answer early")
        pos += got


def child_main() -> None:
    """The child: read ``(ft, limits, cad, validated, finish)`` and the file from stdin,
    cap the address space (and, for CAD, the CPU time), parse, write the outcome
    (exceptions with keyword arguments do not pickle; arrays go out of band, see
    :func:`_write`)."""
    raw = sys.stdin.buffer.read()
    n = int.from_bytes(raw[:8], "little")
    # unpickling imports finish's module: here, before the cap
    ft, limits, cad, validated, finish = pickle.loads(raw[8 : 8 + n])
    # the result goes to the original stdout; anything a library prints (OCCT writes to
    # the C++ cout) goes to stderr instead of into the pickle
    sys.stdout.flush()
    result = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    data = raw[8 + n :]
    del raw
    if cad is not None:
        from ..cad import preload

        preload()  # the libraries' mapping is the reader's fixed cost, not the file's
        # a finish (hashes, reports, the stored blob) gets an allowance of its own after
        # the tessellation's: kept under the hard limit here
        _cap_cpu(limits.cad_cpu_seconds, then=limits.cad_cpu_seconds if finish else 0.0)
    _cap_address_space(limits.parse_memory_bytes)
    try:
        if cad is not None:
            v, f, rep = tessellate_cad(data, ft, limits, cad)
        else:
            v, f, rep = read_with_bodies(data, ft, limits)
        if validated:
            validate(v, f, limits)
        if cad is not None and finish is not None:
            _cap_cpu(limits.cad_cpu_seconds, extend=True)
        outcome: tuple[Any, ...] = (
            ("ok", np.ascontiguousarray(v), np.ascontiguousarray(f), rep) if finish is None
            else _finished(finish, v, f, rep))
    except MemoryError:
        outcome = ("memory",)
    except MeshError as exc:
        cls = "too-large" if isinstance(exc, MeshTooLargeError) else \
            "cad-missing" if exc.code == "cad-support-missing" else \
            "decoder-missing" if isinstance(exc, DecoderMissingError) else "mesh"
        outcome = ("error", cls, exc.code, exc.detail, exc.extra)
    _write(result, outcome)


def _finished(finish: Finish, v: np.ndarray, f: np.ndarray, rep: dict[str, Any] | None
              ) -> tuple[Any, ...]:
    """``finish``'s outcome: its value, or ``("failed", ...)`` when it raised anything but
    a :class:`MeshError` (the file's problem) or MemoryError (the cap) -- a store that
    failed is the server's problem, never a 413 in the user's terms."""
    try:
        return ("finished", finish(v, f, rep))
    except (MemoryError, MeshError):
        raise
    except Exception as exc:  # noqa: BLE001 - told to the parent, which raises it
        traceback.print_exc()  # to the child's stderr, which the parent logs
        return ("failed", type(exc).__name__, str(exc)[:500])


def _write(fh: Any, outcome: tuple[Any, ...]) -> None:
    """Length-prefixed pickle (protocol 5), then each out-of-band buffer length-prefixed:
    the parent reads the arrays' bytes straight into their buffers, no second copy."""
    buffers: list[pickle.PickleBuffer] = []
    head = pickle.dumps(outcome, protocol=5, buffer_callback=buffers.append)
    fh.write(len(head).to_bytes(8, "little") + head + len(buffers).to_bytes(8, "little"))
    for b in buffers:
        raw = b.raw()
        fh.write(raw.nbytes.to_bytes(8, "little"))
        fh.write(raw)
    fh.flush()


def _cap_cpu(seconds: float, *, then: float = 0.0, extend: bool = False) -> None:
    """SIGXCPU (the child ends, :func:`parse_isolated` says why) after ``seconds`` of CPU
    from now. ``then``: room kept under the hard limit for one more such allowance,
    which a later call with ``extend`` grants (an unprivileged process may lower its
    hard limit, never raise it)."""
    import resource  # lazy: POSIX only, and only the child needs it

    used = resource.getrusage(resource.RUSAGE_SELF)
    soft = int(used.ru_utime + used.ru_stime + seconds) + 1
    # not permitted here: the wall-clock timeout remains
    with contextlib.suppress(OSError, ValueError):
        if extend:
            hard = resource.getrlimit(resource.RLIMIT_CPU)[1]
            if hard != resource.RLIM_INFINITY:
                soft = min(soft, hard)
            resource.setrlimit(resource.RLIMIT_CPU, (soft, hard))
        else:
            resource.setrlimit(resource.RLIMIT_CPU, (soft, soft + int(then) + 5))


def _cap_address_space(extra_bytes: int) -> None:
    """Let this process's address space grow by ``extra_bytes`` from here on."""
    import resource  # lazy: POSIX only, and only the child needs it

    try:
        with open("/proc/self/status") as fh:
            vm = next(int(ln.split()[1]) * 1024 for ln in fh if ln.startswith("VmSize:"))
        cap = vm + extra_bytes
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    except (OSError, StopIteration, ValueError):  # not Linux: parse without the cap
        pass
