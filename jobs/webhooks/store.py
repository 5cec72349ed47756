"""Webhooks, one-off callbacks and deliveries in Redis: the records and their store.

Redis layout (``ns`` = ``Settings.namespace``; the schedule's keys are in
:mod:`jobs.webhooks.schedule`)::

    {ns}:wh:{tenant}:{id}          JSON WebhookRecord (with its secret)
    {ns}:whs:{tenant}              set of the tenant's webhook ids
    {ns}:wh:callback:{job}         JSON {"url", "secret"} of a job's one-off callback
    {ns}:wh:delivery:{msg id}      JSON DeliveryRecord (body as first sent, attempt log)
    {ns}:wh:log:{webhook id}       sorted set of delivery ids by creation (the log)

Importing this module imports no HTTP client and no signing library.
"""

from __future__ import annotations

import json
import secrets
import time
from datetime import UTC, datetime
from typing import Any, Literal

from pydantic import BaseModel, Field
from redis import Redis

from jobs.store.keys import Keys
from jobs.webhooks.schedule import LEASE_SECONDS, EventName, Schedule
from jobs.webhooks.signing import new_secret


def _s(v: Any) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


def utcnow() -> datetime:
    return datetime.now(UTC)


class WebhookRecord(BaseModel):
    id: str = Field(default_factory=lambda: "wh_" + secrets.token_hex(12))
    tenant: str
    url: str
    events: list[EventName]
    description: str | None = None
    secret: str = Field(default_factory=new_secret)
    created_at: datetime = Field(default_factory=utcnow)


class Attempt(BaseModel):
    at: datetime
    status_code: int | None = None
    error: str | None = None
    duration_ms: float


class DeliveryRecord(BaseModel):
    id: str  # the message id: webhook-id of every attempt
    webhook_id: str | None  # None: a job's one-off callback_url
    tenant: str
    url: str
    event: EventName
    job_id: str
    body: str  # the payload exactly as signed and sent (the same bytes on every retry)
    status: Literal["pending", "delivered", "failed"] = "pending"
    attempts: int = 0
    log: list[Attempt] = Field(default_factory=list)
    created_at: datetime = Field(default_factory=utcnow)
    delivered_at: datetime | None = None
    next_attempt_at: datetime | None = None
    #: seconds from the event (the job's change) to the 2xx answer
    latency_s: float | None = None
    event_at: float | None = None


class WebhookStore:
    """Webhooks, callbacks and deliveries in Redis under ``namespace``."""

    def __init__(self, redis: Redis, namespace: str, ttl_seconds: int = 7 * 86400, *,
                 lease_seconds: float = LEASE_SECONDS) -> None:
        self.r = redis
        self.ns = namespace
        self.keys = Keys(namespace)
        self.ttl = int(ttl_seconds)
        self.lease = float(lease_seconds)
        self.schedule = Schedule(redis, namespace, lease_seconds)


    # -- webhooks
    def create(self, rec: WebhookRecord) -> WebhookRecord:
        pipe = self.r.pipeline()
        pipe.set(self.keys.webhook(rec.tenant, rec.id), rec.model_dump_json())
        pipe.sadd(self.keys.tenant_webhooks(rec.tenant), rec.id)
        pipe.execute()
        return rec

    def get(self, tenant: str, webhook_id: str) -> WebhookRecord | None:
        raw = self.r.get(self.keys.webhook(tenant, webhook_id))
        return None if raw is None else WebhookRecord.model_validate_json(raw)

    def list(self, tenant: str) -> list[WebhookRecord]:
        ids = sorted(_s(i) for i in self.r.smembers(self.keys.tenant_webhooks(tenant)))
        raws = self.r.mget([self.keys.webhook(tenant, i) for i in ids]) if ids else []
        recs = [WebhookRecord.model_validate_json(r) for r in raws if r is not None]
        return sorted(recs, key=lambda w: w.created_at)

    def delete(self, tenant: str, webhook_id: str) -> bool:
        pipe = self.r.pipeline()
        pipe.delete(self.keys.webhook(tenant, webhook_id))
        pipe.srem(self.keys.tenant_webhooks(tenant), webhook_id)
        return bool(pipe.execute()[0])

    def set_callback(self, job_id: str, url: str, secret: str) -> None:
        self.r.set(self.keys.webhook_callback(job_id), json.dumps({"url": url, "secret": secret}),
                   ex=self.ttl)

    def callback(self, job_id: str) -> dict[str, str] | None:
        raw = self.r.get(self.keys.webhook_callback(job_id))
        return None if raw is None else json.loads(raw)

    # -- deliveries
    def delivery(self, msg_id: str) -> DeliveryRecord | None:
        raw = self.r.get(self.keys.webhook_delivery(msg_id))
        return None if raw is None else DeliveryRecord.model_validate_json(raw)

    def deliveries(self, webhook_id: str, limit: int = 50) -> list[DeliveryRecord]:
        ids = [_s(i) for i in self.r.zrevrange(self.keys.webhook_log(webhook_id), 0, limit - 1)]
        raws = self.r.mget([self.keys.webhook_delivery(i) for i in ids]) if ids else []
        return [DeliveryRecord.model_validate_json(r) for r in raws if r is not None]

    def save_delivery(self, rec: DeliveryRecord, due_at: float | None) -> None:
        """Store an attempt's outcome and the delivery's next due time, together."""
        pipe = self.r.pipeline()
        self.schedule.set_due(rec.tenant, rec.id, due_at, only_if_queued=True, client=pipe)
        pipe.set(self.keys.webhook_delivery(rec.id), rec.model_dump_json(), keepttl=True)
        pipe.execute()

    def redeliver(self, msg_id: str) -> DeliveryRecord | None:
        """Send a delivery again now (same message id), whatever its state."""
        rec = self.delivery(msg_id)
        if rec is None:
            return None
        rec.status, rec.next_attempt_at = "pending", utcnow()
        pipe = self.r.pipeline()
        pipe.set(self.keys.webhook_delivery(msg_id), rec.model_dump_json(), keepttl=True)
        self.schedule.set_due(rec.tenant, msg_id, time.time(), client=pipe)
        self.schedule.wake(pipe)
        pipe.execute()
        return rec

    def pending_count(self) -> int:
        return self.schedule.pending_count()

    # -- the schedule (kept here for callers of the store)
    def claim(self, limit: int, *, now: float | None = None, **kw: Any) -> list[str]:
        return self.schedule.claim(limit, now=now, **kw)

    def wait_for_work(self, timeout: float) -> None:
        self.schedule.wait_for_work(timeout)
