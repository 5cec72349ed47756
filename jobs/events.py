"""Live job events: every change of a job record, in a Redis stream per job.

:meth:`jobs.records.JobStore.update` (and ``create``) call :func:`record_change` inside
the transaction that writes the record, so the stream and the record never disagree:
an event is in the stream exactly when its change is in the record, and a reader that
resumes from a stream id (SSE ``Last-Event-ID``) misses nothing in between.

Redis layout::

    {ns}:job:{id}:events   stream of {"event": progress|stage|status, "data": JSON snapshot}

Event names: ``status`` when the status changes (queued -> running -> a terminal
state), else ``stage`` when the stage changes, else ``progress`` (progress, the live
``info`` or the estimate moved). The data is a :func:`snapshot` of the job, small
enough to send on every progress report. The stream is capped (approximately
:data:`STREAM_MAXLEN` entries) and expires with the record.

The same call stores the webhook notifications a change calls for
(:func:`jobs.webhooks.enqueue_notification`), in the same transaction.
"""

from __future__ import annotations

import json
from typing import Any

from jobs.estimates import remaining
from jobs.webhooks import enqueue_notification, notifications_for

STREAM_MAXLEN = 1000


def stream_key(ns: str, job_id: str) -> str:
    return f"{ns}:job:{job_id}:events"


def snapshot(rec: Any) -> dict[str, Any]:
    """What an event carries: the moving parts of a job (see ``GET /v1/jobs/{id}``)."""
    out: dict[str, Any] = {
        "id": rec.id,
        "status": rec.status.value,
        "progress": rec.progress,
        "stage": rec.stage,
        "info": rec.info,
        "updated_at": rec.updated_at.isoformat(),
    }
    eta = remaining(rec.estimate_s, rec.progress, rec.status.value)
    if eta is not None:
        out["estimated_seconds"] = eta
    if rec.error:
        out["error"] = rec.error
    return out


def event_name(old: Any, new: Any) -> str | None:
    if old is None or old.status != new.status:
        return "status"
    if old.stage != new.stage:
        return "stage"
    if (old.progress, old.info) != (new.progress, new.info):
        return "progress"
    return None


def record_change(pipe: Any, ns: str, ttl: int, old: Any, new: Any) -> None:
    """Inside the record's MULTI: append the event and store webhook notifications."""
    name = event_name(old, new)
    if name is not None:
        key = stream_key(ns, new.id)
        pipe.xadd(key, {"event": name, "data": json.dumps(snapshot(new), default=str)},
                  maxlen=STREAM_MAXLEN, approximate=True)
        pipe.expire(key, ttl)
    for event, seq in notifications_for(old, new):
        enqueue_notification(pipe, ns, new.id, event, seq)
