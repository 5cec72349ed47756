"""When to retry a request, and how long to wait first.

A request is retried when the service did not (or may not have) acted on it:

* connection failures (``httpx.ConnectError``, ``ConnectTimeout``): nothing was sent,
  so every request is safe to send again;
* failures after sending (read/write errors, protocol errors, read timeouts): only for
  requests that are idempotent (``GET``, ``DELETE``, content-addressed uploads, and job
  ``POST`` s, which the client always sends with an ``Idempotency-Key``);
* ``429 Too Many Requests`` and ``503 Service Unavailable``: the service refused the
  request before doing anything; its ``Retry-After`` (seconds or an HTTP date,
  RFC 9110 §10.2.3) is honoured, capped at ``max_retry_after``.

Waits otherwise grow exponentially with "full jitter" (a uniform draw in
``[0, min(cap, base * 2**attempt)]``), which spreads the retries of many clients that
failed at the same instant (the AWS architecture blog's "Exponential Backoff And
Jitter" measured it against the plain and "equal jitter" variants).
"""

from __future__ import annotations

import email.utils
import random
import time
from dataclasses import dataclass, field

import httpx

from .errors import error_from_response

RETRY_STATUSES = frozenset({429, 503})
# raised before the request left this machine: always safe to send again
NOT_SENT = (httpx.ConnectError, httpx.ConnectTimeout, httpx.PoolTimeout)
# raised after (part of) it was sent: safe only for idempotent requests
MAYBE_SENT = (httpx.ReadError, httpx.WriteError, httpx.RemoteProtocolError,
              httpx.ReadTimeout, httpx.WriteTimeout)


def parse_retry_after(value: str | None, *, now: float | None = None) -> float | None:
    """Seconds to wait from a ``Retry-After`` header value, or None when absent/invalid."""
    if not value:
        return None
    value = value.strip()
    if value.isdigit():
        return float(value)
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    if when is None:
        return None
    return max(0.0, when.timestamp() - (time.time() if now is None else now))


@dataclass(frozen=True)
class RetryPolicy:
    """Retry settings of a client.

    Args:
        max_retries: retries after the first try (0 disables retrying).
        backoff_base: seconds; the n-th retry waits up to ``backoff_base * 2**n``.
        backoff_cap: the longest jittered wait, seconds.
        max_retry_after: the longest ``Retry-After`` honoured, seconds (a longer one
            raises at once instead of blocking the caller for minutes).
    """

    max_retries: int = 5
    backoff_base: float = 0.5
    backoff_cap: float = 30.0
    max_retry_after: float = 120.0
    rng: random.Random = field(default_factory=random.Random, compare=False, repr=False)

    def backoff(self, attempt: int) -> float:
        """Full-jitter wait before retry number ``attempt`` (0-based)."""
        return self.rng.uniform(0.0, min(self.backoff_cap, self.backoff_base * 2.0**attempt))

    def delay_after_response(self, attempt: int, resp: httpx.Response) -> float | None:
        """Seconds to wait before retrying after ``resp``, or None: do not retry."""
        if resp.status_code not in RETRY_STATUSES or attempt >= self.max_retries:
            return None
        after = parse_retry_after(resp.headers.get("Retry-After"))
        if after is None:
            return self.backoff(attempt)
        return after if after <= self.max_retry_after else None

    def delay_after_error(
        self, attempt: int, exc: Exception, *, idempotent: bool
    ) -> float | None:
        """Seconds to wait before retrying after a transport error, or None."""
        if attempt >= self.max_retries:
            return None
        if isinstance(exc, NOT_SENT) or (idempotent and isinstance(exc, MAYBE_SENT)):
            return self.backoff(attempt)
        return None

    def after_attempt(
        self, attempt: int, *, idempotent: bool,
        response: httpx.Response | None = None, error: Exception | None = None,
    ) -> float | None:
        """What follows attempt number ``attempt`` (0-based) of one request.

        The sync and async clients share this decision and differ only in how they
        send and sleep (a "sans-I/O" step). Returns None when ``response`` is the
        answer to hand back, or the seconds to wait before the next attempt; raises
        when the attempt was the last: ``error`` itself, or the problem of a 4xx/5xx
        ``response`` (:func:`~lineup_client.errors.error_from_response`).
        """
        if error is not None:
            delay = self.delay_after_error(attempt, error, idempotent=idempotent)
            if delay is None:
                raise error
            return delay
        assert response is not None
        delay = self.delay_after_response(attempt, response)
        if delay is None and response.status_code >= 400:
            raise error_from_response(response)
        return delay


NO_RETRIES = RetryPolicy(max_retries=0)
