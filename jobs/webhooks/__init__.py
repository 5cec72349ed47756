"""Webhooks: per-tenant subscriptions, signed deliveries with retries over a day.

- :mod:`~jobs.webhooks.destinations`: which URLs and addresses are allowed (the SSRF
  check, IPv4 embedded in IPv6 included);
- :mod:`~jobs.webhooks.signing`: secrets, message ids and Standard Webhooks signatures;
- :mod:`~jobs.webhooks.store`: the records and :class:`WebhookStore`;
- :mod:`~jobs.webhooks.schedule`: notifications, the retry schedule, the per-tenant due
  sets and their leases;
- :mod:`~jobs.webhooks.dispatcher`: the :class:`Dispatcher` threads of a worker process.

The names below are re-exported for importers of ``jobs.webhooks``. Importing this
package (or the destinations, records, store or schedule) imports neither httpx nor
the signing library: :class:`Dispatcher` and :func:`sign` load on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from jobs.networks import Network, parse_networks
from jobs.webhooks.destinations import (
    MAX_URL_LENGTH,
    WebhookURLError,
    address_allowed,
    check_url,
    embedded_ipv4,
    resolve,
)
from jobs.webhooks.schedule import (
    ALL_EVENTS,
    LEASE_SECONDS,
    RETRY_SCHEDULE,
    TERMINAL_EVENTS,
    EventName,
    Schedule,
)
from jobs.webhooks.signing import message_id, new_secret
from jobs.webhooks.store import Attempt, DeliveryRecord, WebhookRecord, WebhookStore, utcnow

if TYPE_CHECKING:
    from jobs.webhooks.dispatcher import POLL_SECONDS, USER_AGENT, Dispatcher
    from jobs.webhooks.signing import sign

_LAZY = {"Dispatcher": "jobs.webhooks.dispatcher", "POLL_SECONDS": "jobs.webhooks.dispatcher",
         "USER_AGENT": "jobs.webhooks.dispatcher", "sign": "jobs.webhooks.signing"}

__all__ = [
    "ALL_EVENTS", "LEASE_SECONDS", "MAX_URL_LENGTH", "POLL_SECONDS",
    "RETRY_SCHEDULE", "TERMINAL_EVENTS", "USER_AGENT", "Attempt", "DeliveryRecord",
    "Dispatcher", "EventName", "Network", "Schedule", "WebhookRecord", "WebhookStore",
    "WebhookURLError", "address_allowed", "check_url", "embedded_ipv4",
    "message_id", "new_secret",
    "parse_networks", "resolve", "sign", "utcnow",
]


def __getattr__(name: str) -> Any:
    """The heavy names (httpx, standardwebhooks) on first use (PEP 562)."""
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
