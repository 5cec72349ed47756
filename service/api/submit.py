"""Submitting a job from a route: Idempotency-Key, the computation cache, the queue.

``POST`` routes that create jobs validate everything first (meshes exist for this
tenant, topologies agree, bands fit the spectrum) and only then call
:func:`submit_job`, so a bad request never leaves a record or a queued task behind.

Idempotency (``Idempotency-Key`` header, any string of 1-200 printable characters):
the first request with a key stores ``key -> (job id, hash of route + normalised
body)`` for 24 h. A repeat with the same body answers the same job (and
``Idempotent-Replayed: true``); a repeat with another body is a 422
``idempotency-key-reused``. The key is reserved with ``SET NX`` *before* a record
exists, so of any number of concurrent first requests exactly one creates a job; the
others wait for its record and replay it (no phantom records, nothing canceled). A
request that could not queue its job releases the key.

The computation cache (same request twice costs one computation) is the queue
side's :func:`jobs.dispatch.submit`: it derives the cache key from the inputs'
content and the normalised parameters and reuses a succeeded job's result.
"""

from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, Header, Request, Response

from jobs.contract import ContractModel
from jobs.dispatch import submit
from jobs.store import JobRecord, body_hash
from jobs.views import job_public
from jobs.webhooks import WebhookStore, WebhookURLError, check_url, new_secret
from service.api.deps import AppContext, Ctx, JsonBody, Tenant
from service.api.sizing import check_memory, estimates
from service.core.problems import ApiProblem, problem_responses
from service.models import JobPublic

log = logging.getLogger("lineup.api.jobs")

IDEMPOTENCY_TTL_S = 24 * 3600

IdempotencyKey = Annotated[
    str | None,
    Header(
        alias="Idempotency-Key",
        description="Same key + same body -> the same job; same key + other body -> 422.",
    ),
]

ACCEPTED = {
    "description": "The job (queued, or already finished when the result was cached). "
    "Location: /v1/jobs/{id}.",
    "headers": {"Location": {"schema": {"type": "string"}, "description": "/v1/jobs/{id}"}},
}

#: What every job-creating ``POST`` shares: 202 + the job, a JSON body, the same errors.
JOB_POST: dict = {
    "status_code": 202,
    "response_model": JobPublic,
    "dependencies": [JsonBody],
    "responses": {202: ACCEPTED,
                  **problem_responses(400, 401, 404, 413, 415, 422, 429, 503)},
}


def check_idempotency_key(key: str | None) -> str | None:
    if key is None:
        return None
    if not (1 <= len(key) <= 200) or not key.isprintable():
        raise ApiProblem(
            400,
            "invalid-idempotency-key",
            "Idempotency-Key must be 1 to 200 printable characters",
        )
    return key


def submit_job(
    ctx: AppContext,
    request: Request,
    response: Response,
    tenant: str,
    *,
    kind: str,
    inputs: dict[str, Any],
    params: ContractModel,
    body: dict[str, Any],
    idempotency_key: str | None,
) -> JobRecord:
    """Create (or reuse) the job; sets 202's ``Location`` header on ``response``.

    ``params`` is the kind's params model (:mod:`jobs.contract`): the record stores
    its JSON form, which the worker reads back with the same model."""
    key = check_idempotency_key(idempotency_key)
    bhash = body_hash({"route": request.url.path, "body": body})
    if key is not None:
        prior = ctx.jobs.get_idempotency(tenant, key)
        if prior is not None:
            rec = _replay(ctx, tenant, prior, bhash)
            if rec is not None:
                _mark(request, response, rec, replayed=True)
                return rec

    callback_url = body.get("callback_url")  # the record's, not a param: not in the cache key
    stored = params.model_dump(mode="json")
    record = JobRecord(tenant=tenant, kind=kind, inputs=inputs, params=stored,
                       callback_url=callback_url)
    est, memory = estimates(ctx, tenant, kind, stored, inputs)
    if est is not None:
        record.estimate_s, record.estimate_note = round(est.seconds, 3), est.note
    check_memory(ctx, memory)  # 413 before anything is stored: never a job that will OOM
    record.memory_estimate_bytes = memory.bytes if memory is not None else None
    check_quota(ctx, tenant, record)
    secret = None
    if callback_url is not None:
        # checked (422) before the key is reserved; stored before the job exists in the
        # queue: a cache hit ends it inside submit()
        secret = register_callback(ctx, record.id, callback_url)
    if key is not None:
        # reserve the key *before* anything exists (SET NX): of any number of concurrent
        # requests with one key exactly one creates a record, the others replay it
        won_id, won_hash = ctx.jobs.set_idempotency(
            tenant, key, record.id, bhash, ttl_seconds=IDEMPOTENCY_TTL_S
        )
        if won_id != record.id:
            rec = _await_winner(ctx, tenant, (won_id, won_hash), bhash)
            _mark(request, response, rec, replayed=True)
            return rec
    try:
        rec = submit(ctx.jobs, record, ctx.settings, store=ctx.store)
    except Exception as exc:
        log.exception("could not queue job %s", record.id)
        if key is not None:  # let a retry with this key start afresh
            with contextlib.suppress(Exception):
                ctx.jobs.clear_idempotency(tenant, key)
        raise ApiProblem(
            503, "queue-unavailable", f"the job could not be queued ({type(exc).__name__}); "
            "try again shortly", job_id=record.id, headers={"Retry-After": "2"},
        ) from exc
    _mark(request, response, rec, replayed=False)
    if secret is not None and rec.id == record.id:
        request.state.callback_secret = secret
    return rec


#: Retry-After of a quota refusal: jobs end and free the quota at their own pace
QUOTA_RETRY_AFTER_S = 10


def check_quota(ctx: AppContext, tenant: str, record: JobRecord) -> None:
    """429 ``quota-exceeded`` when this job would take the tenant past its limits.

    Two limits (``LINEUP_TENANT_MAX_ACTIVE_JOBS``, ``..._COMPUTE_SECONDS``): queued +
    running jobs, and their summed ``estimated_seconds``. Checked before anything is
    stored; concurrent requests of one tenant can pass together, so the limits are
    soft by at most the number of requests in flight at once.
    """
    s = ctx.settings
    count, seconds = ctx.jobs.tenant_usage(tenant)
    headers = {"Retry-After": str(QUOTA_RETRY_AFTER_S)}
    if count + 1 > s.tenant_max_active_jobs:
        raise ApiProblem(
            429, "quota-exceeded",
            f"tenant {tenant!r} has {count} queued or running jobs, the limit is "
            f"{s.tenant_max_active_jobs}; retry when some have finished",
            headers=headers, active_jobs=count, limit=s.tenant_max_active_jobs,
        )
    this = record.estimate_s or 0.0
    if seconds + this > s.tenant_max_active_compute_seconds:
        raise ApiProblem(
            429, "quota-exceeded",
            f"tenant {tenant!r} has about {seconds:.0f} s of estimated compute queued or "
            f"running and this job adds {this:.0f} s, the limit is "
            f"{s.tenant_max_active_compute_seconds:.0f} s; retry when some have finished",
            headers=headers, active_compute_seconds=round(seconds, 3),
            job_estimated_seconds=round(this, 3),
            limit_seconds=s.tenant_max_active_compute_seconds,
        )


def register_callback(ctx: AppContext, job_id: str, url: str) -> str:
    """Check a job's ``callback_url`` (422 when refused) and store it with a new secret."""
    try:
        check_url(url, ctx.settings.webhook_networks)
    except WebhookURLError as exc:
        raise ApiProblem(422, exc.code, f"callback_url: {exc.detail}") from None
    secret = new_secret()
    WebhookStore(ctx.redis, ctx.settings.namespace, ctx.settings.result_ttl_seconds
                 ).set_callback(job_id, url, secret)
    return secret


#: How long a request waits for the record of the concurrent request that holds its key.
WINNER_WAIT_S = 10.0


def _await_winner(
    ctx: AppContext, tenant: str, prior: tuple[str, str], bhash: str
) -> JobRecord:
    """The record of the request that reserved the key (it is being created now)."""
    deadline = time.monotonic() + WINNER_WAIT_S
    while True:
        rec = _replay(ctx, tenant, prior, bhash)
        if rec is not None:
            return rec
        if time.monotonic() > deadline:
            raise ApiProblem(
                409, "idempotency-key-in-progress",
                "another request with this Idempotency-Key is still being processed; "
                "retry shortly", headers={"Retry-After": "1"},
            )
        time.sleep(0.02)


def _replay(
    ctx: AppContext, tenant: str, prior: tuple[str, str], bhash: str
) -> JobRecord | None:
    job_id, stored_hash = prior
    if stored_hash != bhash:
        raise ApiProblem(
            422,
            "idempotency-key-reused",
            "this Idempotency-Key was already used with a different request body; use a "
            "new key for a new request",
            job_id=job_id,
        )
    return ctx.jobs.get(job_id, tenant)  # None if it expired: then submit afresh


def _mark(request: Request, response: Response, rec: JobRecord, *, replayed: bool) -> None:
    request.state.job_id = rec.id
    response.headers["Location"] = f"/v1/jobs/{rec.id}"
    if replayed:
        response.headers["Idempotent-Replayed"] = "true"
    log.info(
        "job %s %s (%s)",
        rec.id,
        "replayed" if replayed else ("reused" if rec.cache_hit else "queued"),
        rec.kind,
        extra={"job_id": rec.id, "kind": rec.kind, "cache_hit": rec.cache_hit},
    )


@dataclass
class JobSubmitter:
    """What a job-creating route needs to submit: bound to the request, called once."""

    ctx: AppContext
    request: Request
    response: Response
    tenant: str
    idempotency_key: str | None

    def __call__(
        self, *, kind: str, inputs: dict[str, Any], params: ContractModel, body: dict[str, Any]
    ) -> JobRecord:
        return submit_job(
            self.ctx, self.request, self.response, self.tenant, kind=kind, inputs=inputs,
            params=params, body=body, idempotency_key=self.idempotency_key,
        )

    def public(self, rec: JobRecord) -> JobPublic:
        """The 202 answer: the job, its queue position, and a new callback's secret."""
        return job_public(rec, queue_position=self.ctx.jobs.queue_position(rec),
                          callback_secret=getattr(self.request.state, "callback_secret", None))


async def get_submitter(
    request: Request, response: Response, tenant: Tenant, ctx: Ctx,
    idempotency_key: IdempotencyKey = None,
) -> JobSubmitter:
    return JobSubmitter(ctx, request, response, tenant, idempotency_key)


#: the submit step of a job-creating route (the Idempotency-Key header comes with it)
Submit = Annotated[JobSubmitter, Depends(get_submitter)]
