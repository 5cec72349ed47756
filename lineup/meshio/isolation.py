"""Parsing in a child process whose address space is capped.

A parse can peak at many times the file size, and OCCT tessellating a small STEP file
can run away or crash; a server must pay neither in its own memory. The child is a
plain ``python -c`` process rather than multiprocessing: it works from a threaded
server, from a daemonic pool process, and never re-imports the caller's ``__main__``.
Its start (~1 s of imports) is paid only by large files (and by every CAD file: OCCT
adds ~1 s more).

The protocol: the parent writes an 8-byte length, the pickled ``(ft, limits, cad)``
and the file to the child's stdin; the child writes one pickled tuple to its stdout
(``("ok", V, F, report)``, ``("memory",)`` or ``("error", kind, code, detail,
extra)``: exceptions with keyword arguments do not pickle).
"""

from __future__ import annotations

import logging
import os
import pickle
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..cad import CadParams, CadSupportMissingError
from ..errors import DecoderMissingError, MeshError, MeshTooLargeError
from .limits import MeshLimits
from .parse import read_with_bodies, tessellate_cad

_log = logging.getLogger(__name__)

#: Seconds a child may take to parse one file.
ISOLATED_PARSE_TIMEOUT = 120.0

#: Where the child finds this package: the directory that holds ``lineup/``.
_ROOT = str(Path(__file__).resolve().parents[2])


def parse_isolated(data: bytes, ft: str, limits: MeshLimits, cad: CadParams | None
                   ) -> tuple[np.ndarray, np.ndarray, dict[str, Any] | None]:
    """Parse (or, with ``cad``, tessellate) in a child process whose address space may
    grow by ``limits.parse_memory_bytes``; the caller grows only by the arrays returned.
    OCCT crashing or running away ends the child, never the caller.

    A mesh file must have passed :func:`lineup.meshio.parse.preflight` in the caller.

    Raises
    ------
    MeshError
        ``mesh-too-complex`` past the memory budget or :data:`ISOLATED_PARSE_TIMEOUT`;
        any error the child raised comes back as itself.
    """
    hint = "use a coarser tolerance" if cad is not None else "simplify or split it"
    stdout, stderr, returncode = _run_child(data, ft, limits, cad, hint)
    try:
        outcome = pickle.loads(stdout) if returncode == 0 else ("memory",)
    except (pickle.UnpicklingError, EOFError):
        outcome = ("memory",)
    if outcome[0] == "ok":
        return outcome[1], outcome[2], outcome[3]
    if outcome[0] == "memory":
        _log.info("isolated parse ended with rc=%s: %s", returncode, stderr[-500:])
        raise MeshError(
            f"reading this .{ft} file needs more than "
            f"{limits.parse_memory_bytes // 2**20} MiB (or it crashed the reader); {hint}",
            code="mesh-too-complex",
        )
    _, cls, code, detail, extra = outcome
    kinds = {"too-large": MeshTooLargeError, "cad-missing": CadSupportMissingError,
             "decoder-missing": DecoderMissingError}
    raise kinds.get(cls, MeshError)(detail, code=code, **extra)


def _run_child(data: bytes, ft: str, limits: MeshLimits, cad: CadParams | None, hint: str
               ) -> tuple[bytes, bytes, int]:
    """Start the child, hand it the request and the file, wait for its answer."""
    inner = replace(limits, isolate_above_bytes=None, isolate_cad=False)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([_ROOT, os.environ.get("PYTHONPATH", "")]))
    request = pickle.dumps((ft, inner, cad)) + b"\n"
    proc = subprocess.Popen(
        [sys.executable, "-c", "from lineup.meshio.isolation import child_main; child_main()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
    )
    try:
        # header and file written separately: no concatenated copy of a 50 MB upload
        # (the child reads all of stdin before it writes anything)
        assert proc.stdin is not None
        try:
            proc.stdin.write(len(request).to_bytes(8, "little") + request)
            proc.stdin.write(data)  # communicate() flushes and closes stdin
        except BrokenPipeError:  # the child died early; its exit status says why
            pass
        stdout, stderr = proc.communicate(timeout=ISOLATED_PARSE_TIMEOUT)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise MeshError(
            f"reading this .{ft} file took longer than {ISOLATED_PARSE_TIMEOUT:.0f} s; {hint}",
            code="mesh-too-complex",
        ) from None
    return stdout, stderr, proc.returncode


def child_main() -> None:
    """The child: read ``(ft, limits, cad)`` and the file from stdin, cap the address space,
    parse, write a pickled tuple (exceptions with keyword arguments do not pickle)."""
    raw = sys.stdin.buffer.read()
    n = int.from_bytes(raw[:8], "little")
    ft, limits, cad = pickle.loads(raw[8 : 8 + n])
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
    _cap_address_space(limits.parse_memory_bytes)
    try:
        if cad is not None:
            v, f, rep = tessellate_cad(data, ft, limits, cad)
        else:
            v, f, rep = read_with_bodies(data, ft, limits)
        outcome: tuple[Any, ...] = ("ok", np.ascontiguousarray(v), np.ascontiguousarray(f),
                                    rep)
    except MemoryError:
        outcome = ("memory",)
    except MeshError as exc:
        cls = "too-large" if isinstance(exc, MeshTooLargeError) else \
            "cad-missing" if exc.code == "cad-support-missing" else \
            "decoder-missing" if isinstance(exc, DecoderMissingError) else "mesh"
        outcome = ("error", cls, exc.code, exc.detail, exc.extra)
    result.write(pickle.dumps(outcome))
    result.flush()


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
