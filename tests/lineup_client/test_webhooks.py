"""lineup_client.verify_webhook against the Standard Webhooks reference library."""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import os
import time
from datetime import UTC, datetime

import pytest

from lineup_client import WebhookVerificationError, verify_webhook
from lineup_client.webhooks import signature

standardwebhooks = pytest.importorskip("standardwebhooks")

SECRET = "whsec_" + base64.b64encode(os.urandom(24)).decode()
BODY = json.dumps({"type": "job.succeeded", "timestamp": "2026-12-14T23:00:00Z",
                   "data": {"id": "j_1", "status": "succeeded"}}).encode()


def _reference_headers(msg_id: str = "msg_1", ts: int | None = None,
                       body: bytes = BODY) -> dict[str, str]:
    ts = int(time.time()) if ts is None else ts
    sig = standardwebhooks.Webhook(SECRET).sign(
        msg_id, datetime.fromtimestamp(ts, tz=UTC), body)
    return {"webhook-id": msg_id, "webhook-timestamp": str(ts), "webhook-signature": sig}


def test_signature_is_the_hmac_of_id_dot_timestamp_dot_body() -> None:
    # the specification's formula, written out here independently of both libraries
    key = base64.b64decode(SECRET.removeprefix("whsec_"))
    mac = hmac.new(key, b"msg_9.1700000000." + BODY, hashlib.sha256).digest()
    assert signature(SECRET, "msg_9", 1700000000, BODY) == "v1," + base64.b64encode(mac).decode()


def test_reference_signed_messages_verify() -> None:
    payload = verify_webhook(SECRET, _reference_headers(), BODY)
    assert payload["data"]["id"] == "j_1"
    # header names are case-insensitive; a str body is its UTF-8 bytes
    upper = {k.upper(): v for k, v in _reference_headers().items()}
    assert verify_webhook(SECRET, upper, BODY.decode())["type"] == "job.succeeded"


def test_our_signatures_verify_with_the_reference() -> None:
    ts = int(time.time())
    headers = {"webhook-id": "msg_2", "webhook-timestamp": str(ts),
               "webhook-signature": signature(SECRET, "msg_2", ts, BODY)}
    assert standardwebhooks.Webhook(SECRET).verify(BODY, headers)["data"]["status"] == (
        "succeeded")


def test_rotation_any_listed_signature_may_match() -> None:
    h = _reference_headers()
    other = signature("whsec_" + base64.b64encode(b"old-key").decode(), "msg_1",
                      int(h["webhook-timestamp"]), BODY)
    h["webhook-signature"] = f"{other} {h['webhook-signature']}"
    verify_webhook(SECRET, h, BODY)


@pytest.mark.parametrize("tamper", ["body", "id", "timestamp", "secret", "stale", "future",
                                    "missing", "v2"])
def test_tampered_or_stale_messages_are_refused(tamper: str) -> None:
    now = int(time.time())
    h, body, secret = _reference_headers(ts=now), BODY, SECRET
    if tamper == "body":
        body = BODY.replace(b"succeeded", b"failed")
    elif tamper == "id":
        h["webhook-id"] = "msg_other"
    elif tamper == "timestamp":
        h["webhook-timestamp"] = str(now + 1)
    elif tamper == "secret":
        secret = "whsec_" + base64.b64encode(b"another key").decode()
    elif tamper == "stale":
        h = _reference_headers(ts=now - 301)
    elif tamper == "future":
        h = _reference_headers(ts=now + 301)
    elif tamper == "missing":
        del h["webhook-signature"]
    elif tamper == "v2":
        h["webhook-signature"] = h["webhook-signature"].replace("v1,", "v2,")
    with pytest.raises(WebhookVerificationError):
        verify_webhook(secret, h, body)
