"""Signing: the Standard Webhooks scheme (standardwebhooks.com).

``webhook-id``, ``webhook-timestamp`` and ``webhook-signature: v1,<base64
HMAC-SHA256(key, "id.timestamp.body")>``, computed by the ``standardwebhooks`` reference
library. Receivers check it with :func:`lineup_client.verify_webhook` or any Standard
Webhooks library. The library is imported when the first signature is made, so the
records (which make secrets) stay importable without it.
"""

from __future__ import annotations

import base64
import hashlib
import secrets
from datetime import UTC, datetime


def new_secret() -> str:
    """A ``whsec_<base64>`` secret: 32 random bytes (HMAC-SHA256 key size)."""
    return "whsec_" + base64.b64encode(secrets.token_bytes(32)).decode()


def sign(secret: str, msg_id: str, timestamp: int, body: bytes) -> str:
    """``v1,<base64>``: the Standard Webhooks signature, by its reference library."""
    from standardwebhooks import Webhook as StandardWebhook

    return StandardWebhook(secret).sign(msg_id, datetime.fromtimestamp(timestamp, UTC), body)


def message_id(webhook_id: str | None, job_id: str, event: str, seq: str) -> str:
    """Deterministic: a notification expanded twice yields the same message ids."""
    raw = f"{webhook_id or 'callback'}|{job_id}|{event}|{seq}".encode()
    return "msg_" + hashlib.sha256(raw).hexdigest()[:26]
