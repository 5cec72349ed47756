"""Problem details as job records store them: one builder for the API and the workers.

A failed job's ``error`` is an RFC 9457 problem dict (``type`` = ``/problems/<code>``,
the same URI references the API's problem+json answers carry) plus our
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


def time_limit_problem(seconds: float) -> dict[str, Any]:
    """A job stopped at its soft time limit (by Celery's signal or by its watch)."""
    return problem("time-limit", "Job ran too long", 500,
                   f"the job was stopped after its time limit of {seconds:g} s", "internal")


def worker_lost_problem(attempts: int, max_attempts: int) -> dict[str, Any]:
    """A job whose worker stopped renewing its lease on every one of its starts."""
    return problem(
        "worker-lost", "Job lost its worker", 500,
        f"the job's worker stopped (killed, crashed or its machine went away) on each of "
        f"its {attempts} starts; it is not retried again (max_attempts={max_attempts})",
        "internal", attempts=attempts,
    )
