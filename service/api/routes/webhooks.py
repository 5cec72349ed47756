"""``/v1/webhooks``: a tenant's webhook subscriptions, their delivery log, redelivery.

Deliveries are made by the workers (:mod:`jobs.webhooks` explains the schedule, the
signatures and the destination checks); these routes only manage subscriptions and
show what happened.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from fastapi import APIRouter, Query, Response
from pydantic import BaseModel, ConfigDict, Field

from jobs.recovery import delete_witness, write_witness
from jobs.webhooks import (
    ALL_EVENTS,
    TERMINAL_EVENTS,
    DeliveryRecord,
    EventName,
    WebhookRecord,
    WebhookStore,
    WebhookURLError,
    check_url,
)
from service.api.common import DataLossHeader, lost_resource
from service.api.deps import AppContext, Ctx, JsonBody, Tenant
from service.core.problems import ApiProblem, problem_responses

router = APIRouter(prefix="/v1/webhooks", tags=["webhooks"])

MAX_WEBHOOKS = 20  # per tenant


class WebhookCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    url: str = Field(description="http(s) URL the events are POSTed to (no redirects are "
                     "followed; it must resolve to an allowed network).",
                     examples=["https://plm.example.com/hooks/lineup"])
    events: list[EventName] = Field(
        default_factory=lambda: list(TERMINAL_EVENTS), min_length=1,
        description=f"Any of {', '.join(ALL_EVENTS)}; job.progress (a stage change or a "
        "tenth of the way) only when asked for. Default: the three terminal events.")
    description: str | None = Field(None, max_length=500)


class WebhookPublic(BaseModel):
    id: str
    url: str
    events: list[EventName]
    description: str | None
    created_at: datetime
    secret: str | None = Field(
        None, description="whsec_<base64>: the key of the signatures. Shown once, in the "
        "answer of the POST that created the webhook.")
    links: dict[str, str]


class WebhookList(BaseModel):
    items: list[WebhookPublic]


class AttemptPublic(BaseModel):
    at: datetime
    status_code: int | None
    error: str | None
    duration_ms: float


class DeliveryPublic(BaseModel):
    id: str = Field(description="The message id (webhook-id header), the same on every "
                    "attempt and redelivery: receivers dedupe on it.")
    event: EventName
    job_id: str
    status: Literal["pending", "delivered", "failed"]
    attempts: int
    created_at: datetime
    delivered_at: datetime | None
    next_attempt_at: datetime | None
    latency_s: float | None = Field(
        None, description="Seconds from the job's change to the receiver's 2xx answer.")
    log: list[AttemptPublic] = Field(description="The last attempts, oldest first.")


class DeliveryList(BaseModel):
    items: list[DeliveryPublic]


def _store(ctx: AppContext) -> WebhookStore:
    return WebhookStore(ctx.redis, ctx.settings.namespace, ctx.settings.result_ttl_seconds)


def _public(rec: WebhookRecord, *, with_secret: bool = False) -> WebhookPublic:
    return WebhookPublic(
        id=rec.id, url=rec.url, events=rec.events, description=rec.description,
        created_at=rec.created_at, secret=rec.secret if with_secret else None,
        links={"self": f"/v1/webhooks/{rec.id}",
               "deliveries": f"/v1/webhooks/{rec.id}/deliveries"},
    )


def _delivery(rec: DeliveryRecord) -> DeliveryPublic:
    return DeliveryPublic.model_validate(rec.model_dump(exclude={"body"}))


def _resolve(ctx: AppContext, tenant: str, webhook_id: str) -> WebhookRecord:
    rec = _store(ctx).get(tenant, webhook_id) if len(webhook_id) <= 64 else None
    if rec is None:
        lost = lost_resource(ctx.jobs, tenant, "webhooks", webhook_id, "webhook-lost",
                             f"webhook {webhook_id}") if len(webhook_id) <= 64 else None
        raise lost or ApiProblem(404, "webhook-not-found", f"no webhook with id {webhook_id!r}")
    return rec


@router.post("", status_code=201, response_model=WebhookPublic, dependencies=[JsonBody],
             summary="Subscribe a URL to job events (the answer shows its secret once)",
             responses=problem_responses(400, 401, 409, 413, 415, 422))
def create_webhook(body: WebhookCreate, tenant: Tenant, ctx: Ctx) -> WebhookPublic:
    try:
        check_url(body.url, ctx.settings.webhook_networks)
    except WebhookURLError as exc:
        raise ApiProblem(422, exc.code, f"url: {exc.detail}") from None
    store = _store(ctx)
    if len(store.list(tenant)) >= MAX_WEBHOOKS:
        raise ApiProblem(409, "too-many-webhooks",
                         f"a tenant may have at most {MAX_WEBHOOKS} webhooks; delete one first")
    rec = store.create(WebhookRecord(tenant=tenant, url=body.url,
                                     events=sorted(set(body.events)),
                                     description=body.description))
    write_witness(ctx.store, ctx.jobs.ns, tenant, "webhooks", rec.id)  # (no secret in it)
    return _public(rec, with_secret=True)


@router.get("", response_model=WebhookList, summary="This tenant's webhooks",
            responses=problem_responses(401), dependencies=[DataLossHeader])
def list_webhooks(tenant: Tenant, ctx: Ctx) -> WebhookList:
    return WebhookList(items=[_public(w) for w in _store(ctx).list(tenant)])


@router.get("/{webhook_id}", response_model=WebhookPublic, summary="One webhook",
            responses=problem_responses(401, 404, 410))
def get_webhook(webhook_id: str, tenant: Tenant, ctx: Ctx) -> WebhookPublic:
    return _public(_resolve(ctx, tenant, webhook_id))


@router.delete("/{webhook_id}", status_code=204, response_class=Response,
               summary="Unsubscribe (pending deliveries of it are dropped)",
               responses=problem_responses(401, 404, 410))
def delete_webhook(webhook_id: str, tenant: Tenant, ctx: Ctx) -> Response:
    _resolve(ctx, tenant, webhook_id)
    _store(ctx).delete(tenant, webhook_id)
    delete_witness(ctx.store, ctx.jobs.ns, tenant, "webhooks", webhook_id)
    return Response(status_code=204)


@router.get("/{webhook_id}/deliveries", response_model=DeliveryList,
            summary="The delivery log, newest first (attempts, answers, latency)",
            responses=problem_responses(401, 404, 410, 422))
def list_deliveries(
    webhook_id: str, tenant: Tenant, ctx: Ctx,
    limit: Annotated[int, Query(ge=1, le=1000)] = 50,
) -> DeliveryList:
    _resolve(ctx, tenant, webhook_id)
    return DeliveryList(items=[_delivery(d) for d in _store(ctx).deliveries(webhook_id, limit)])


@router.post("/{webhook_id}/deliveries/{delivery_id}/redeliver", status_code=202,
             response_model=DeliveryPublic,
             summary="Send a delivery again now (same message id, fresh signature)",
             responses=problem_responses(401, 404, 410))
def redeliver(webhook_id: str, delivery_id: str, tenant: Tenant, ctx: Ctx) -> DeliveryPublic:
    _resolve(ctx, tenant, webhook_id)
    store = _store(ctx)
    rec = store.delivery(delivery_id) if len(delivery_id) <= 64 else None
    if rec is None or rec.webhook_id != webhook_id or rec.tenant != tenant:
        raise ApiProblem(404, "delivery-not-found", f"no delivery {delivery_id!r} of this "
                         "webhook (deliveries are kept as long as job records)")
    again = store.redeliver(delivery_id)
    assert again is not None
    return _delivery(again)
