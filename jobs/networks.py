"""The networks webhook destinations may resolve to (``LINEUP_WEBHOOK_ALLOWED_NETWORKS``).

A module of its own so that :mod:`jobs.config` can check the setting at start-up
without importing the webhook sender (:mod:`jobs.webhooks`: httpx, standardwebhooks):
every process that reads its settings would otherwise load an HTTP client.
"""

from __future__ import annotations

import ipaddress

Network = ipaddress.IPv4Network | ipaddress.IPv6Network


def parse_networks(spec: str) -> list[Network]:
    """``"127.0.0.0/8, ::1/128"`` -> networks; ``""`` -> ``[]`` (= public only)."""
    return [ipaddress.ip_network(p.strip(), strict=False) for p in spec.split(",") if p.strip()]
