"""Exceptions of the client: the service's RFC 9457 problems, failed jobs, bad webhooks."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import httpx


class LineupAPIError(Exception):
    """An error answer of the service, with its RFC 9457 problem details.

    Attributes:
        status: HTTP status.
        problem: the problem object (``type``, ``title``, ``status``, ``detail``,
            ``code`` and any extension members).
    """

    def __init__(self, status: int, problem: Mapping[str, Any]) -> None:
        self.status = int(status)
        self.problem = dict(problem)
        super().__init__(f"{self.status} {self.code}: {self.detail}")

    @property
    def code(self) -> str:
        return str(self.problem.get("code") or "error")

    @property
    def detail(self) -> str:
        return str(self.problem.get("detail") or self.problem.get("title") or "")

    @property
    def type(self) -> str:
        return str(self.problem.get("type") or "about:blank")


class JobFailedError(LineupAPIError):
    """A job ended ``failed``; ``problem`` is its error, ``job`` the whole job."""

    def __init__(self, job: Mapping[str, Any]) -> None:
        self.job = dict(job)
        err = job.get("error") or {}
        super().__init__(int(err.get("status") or 500), err)

    @property
    def kind(self) -> str:
        """``input`` (the request's data is at fault) or ``internal``."""
        return str(self.problem.get("kind") or "internal")


class WebhookVerificationError(Exception):
    """A webhook request whose signature, timestamp or headers do not check out."""


def error_from_response(resp: httpx.Response) -> LineupAPIError:
    """The :class:`LineupAPIError` of a 4xx/5xx answer (a read response)."""
    try:
        problem = resp.json()
        if not isinstance(problem, dict):
            raise ValueError
    except ValueError:
        problem = {"status": resp.status_code, "code": "http-error",
                   "title": resp.reason_phrase, "detail": resp.text[:500]}
    return LineupAPIError(resp.status_code, problem)
