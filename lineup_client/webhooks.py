"""Check the signature of a Lineup webhook, for receivers (Standard Webhooks format).

Lineup signs every webhook request as the Standard Webhooks specification says
(standardwebhooks.com, "Signature scheme"; Lineup's sender uses the
``standardwebhooks`` reference library):

* ``webhook-id``: the message id, the same on every retry of one notification (dedupe
  on it: delivery is *at least once*);
* ``webhook-timestamp``: integer Unix seconds of this attempt;
* ``webhook-signature``: space-separated ``v1,<base64(HMAC-SHA256(key, "id.timestamp.body"))>``
  entries (several while a secret is being rotated);
* the key is the base64 part of the ``whsec_<base64>`` secret shown once when the
  webhook was created.

The check needs the body bytes *exactly* as received (not re-serialised JSON), compares
in constant time (``hmac.compare_digest``) and refuses timestamps more than
``tolerance`` seconds from now, which bounds replays of a captured request.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import hmac
import json
import time
from collections.abc import Mapping
from typing import Any

from .errors import WebhookVerificationError

SECRET_PREFIX = "whsec_"
DEFAULT_TOLERANCE = 300.0


def secret_key(secret: str | bytes) -> bytes:
    """The HMAC key of a ``whsec_<base64>`` secret (or raw key bytes)."""
    if isinstance(secret, bytes):
        key = secret
    else:
        b64 = secret[len(SECRET_PREFIX):] if secret.startswith(SECRET_PREFIX) else secret
        try:
            key = base64.b64decode(b64 + "=" * (-len(b64) % 4), validate=True)
        except (binascii.Error, ValueError) as exc:
            raise WebhookVerificationError("the secret is not whsec_<base64>") from exc
    if not key:
        raise WebhookVerificationError("empty webhook secret")
    return key


def signature(secret: str | bytes, msg_id: str, timestamp: int, body: bytes) -> str:
    """The ``v1,<base64>`` signature of one message."""
    mac = hmac.new(secret_key(secret), f"{msg_id}.{timestamp}.".encode() + body,
                   hashlib.sha256).digest()
    return "v1," + base64.b64encode(mac).decode("ascii")


def verify_webhook(
    secret: str | bytes, headers: Mapping[str, str], body: bytes | str, *,
    tolerance: float = DEFAULT_TOLERANCE, now: float | None = None,
) -> dict[str, Any]:
    """Verify a webhook request and return its JSON payload.

    Args:
        secret: the webhook's ``whsec_...`` secret.
        headers: the request headers (any mapping; names are matched case-insensitively).
        body: the raw request body.
        tolerance: seconds a timestamp may lie from ``now``.

    Returns:
        The payload ``{"type": "job.succeeded", "timestamp": ..., "data": {job}}``.

    Raises:
        WebhookVerificationError: headers missing, stale/future timestamp, or no
            matching signature.
    """
    raw = body.encode() if isinstance(body, str) else bytes(body)
    lower = {k.lower(): v for k, v in headers.items()}
    msg_id, ts, sigs = (lower.get(h) for h in
                        ("webhook-id", "webhook-timestamp", "webhook-signature"))
    if not (msg_id and ts and sigs):
        raise WebhookVerificationError("missing webhook-id, webhook-timestamp or "
                                       "webhook-signature header")
    try:
        ts_int = int(ts)
    except ValueError as exc:
        raise WebhookVerificationError(f"webhook-timestamp {ts!r} is not an integer") from exc
    if abs((time.time() if now is None else now) - ts_int) > tolerance:
        raise WebhookVerificationError(f"webhook-timestamp {ts_int} is more than "
                                       f"{tolerance:.0f} s from now")
    expected = signature(secret, msg_id, ts_int, raw).encode()
    if not any(hmac.compare_digest(expected, s.encode()) for s in sigs.split()):
        raise WebhookVerificationError("no matching signature")
    payload = json.loads(raw)
    if not isinstance(payload, dict):
        raise WebhookVerificationError("the payload is not a JSON object")
    return payload
