"""Problem details as job records store them: one builder for the API and the workers.

A failed job's ``error`` is an RFC 9457 problem dict (``type`` = ``/problems/<code>``,
the same URI references the API's :mod:`service.core.problems` answers with) plus our
``kind``: ``input`` (the user's data or parameters: the 4xx family) or ``internal``
(anything else: time limit, lost worker, poison job). The API writes one when it
cannot queue a job, the workers when a job fails, so both sides use this module.
"""

from __future__ import annotations

from typing import Any

from lineup.errors import LineupInputError


def problem_type(code: str) -> str:
    """The ``type`` URI reference of a problem code."""
    return f"/problems/{code}"


def problem(
    code: str, title: str, status: int, detail: str, kind: str, **extra: Any
) -> dict[str, Any]:
    """An RFC 9457 problem dict (``type`` = ``/problems/<code>`` like the API's) + ``kind``."""
    return {
        "type": problem_type(code),
        "title": title,
        "status": status,
        "detail": detail,
        "code": code,
        "kind": kind,
        **extra,
    }


def input_problem(exc: LineupInputError) -> dict[str, Any]:
    """The ``input`` problem of a library error: its code, status and extra fields."""
    extra = {k: v for k, v in exc.extra.items() if k not in ("type", "title", "status")}
    return problem(
        exc.code, "Invalid input", int(getattr(exc, "status", 422)), exc.detail, "input", **extra
    )
