"""Live job events: every change of a job record, in a Redis stream per job.

:meth:`jobs.store.JobStore.update` (and ``create``, and the claim of a lease) call
:func:`record_change` inside the transaction that writes the record, so the stream and
the record never disagree: an event is in the stream exactly when its change is in the
record, and a reader that resumes from a stream id (SSE ``Last-Event-ID``) misses
nothing in between.

Redis keys (their names: :class:`jobs.store.keys.Keys`)::

    {ns}:job:{id}:events   stream of {"event": progress|stage|status, "data": JSON snapshot}
    {ns}:wh:due, :wh:wake  the webhook notifications a change calls for (jobs.webhooks)

Event names: ``status`` when the status changes (queued -> running -> a terminal
state), else ``stage`` when the stage changes, else ``progress`` (progress, the live
``info`` or the estimate moved). The data is a :func:`snapshot` of the job, small
enough to send on every progress report. The stream is capped (approximately
:data:`STREAM_MAXLEN` entries) and expires with the record.

The same call stores the webhook notifications a change calls for
(:func:`enqueue_notification`), in the same transaction; the webhook dispatcher
(:mod:`jobs.webhooks`) expands and sends them later. What a change *means* lives here
and not in :mod:`jobs.webhooks` or :mod:`jobs.estimates` so that the store, which
calls this on every write, imports neither an HTTP client nor the spectral library.
"""

from __future__ import annotations

import json
import time
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from jobs.store.keys import Keys

STREAM_MAXLEN = 1000
#: progress notifications: one per stage and per tenth of the way
PROGRESS_BUCKETS = 10
#: the wake list is a doorbell, not a queue: a few pushes are as good as many
WAKE_LIST_MAX = 64


def remaining(total: float | None, progress: float, status: str) -> float | None:
    """Seconds left of a ``total``-second job at ``progress`` (None once finished), to
    the hundredth: a mix of cached bases is a few hundredths of a second."""
    if total is None or status in ("succeeded", "failed", "canceled"):
        return None
    if status == "queued":
        return round(total, 2)
    return round(max(0.0, total * (1.0 - progress)), 2)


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


def notifications_for(old: Any, new: Any) -> list[tuple[str, str]]:
    """``(event, seq)`` pairs a job change calls for (``old`` None: a new record).

    Terminal transitions always; progress (opt-in per webhook, filtered when expanded)
    when the stage changes or the job passes a tenth of the way.
    """
    status = new.status.value
    if new.status.terminal:
        if old is None or not old.status.terminal:
            return [(f"job.{status}", "end")]
        return []
    if status != "running":
        return []
    bucket = int(new.progress * PROGRESS_BUCKETS)
    if old is None or old.stage != new.stage or int(old.progress * PROGRESS_BUCKETS) != bucket:
        return [("job.progress", f"{new.attempts}:{new.stage}:{bucket}")]
    return []


def enqueue_notification(pipe: Any, keys: Keys, job_id: str, event: str, seq: str) -> None:
    """Within a job update's transaction: store that ``event`` happened to the job."""
    # the member carries when it happened (for the delivery latency) and, last, its
    # sequence key (a stage name may hold any character)
    pipe.zadd(keys.webhook_due, {f"n|{job_id}|{event}|{time.time():.6f}|{seq}": 0})
    pipe.lpush(keys.webhook_wake, "1")
    pipe.ltrim(keys.webhook_wake, 0, WAKE_LIST_MAX - 1)


def record_change(pipe: Any, keys: Keys, ttl: int, old: Any, new: Any) -> None:
    """Inside the record's MULTI: append the event and store webhook notifications."""
    name = event_name(old, new)
    if name is not None:
        key = keys.job_events(new.id)
        pipe.xadd(key, {"event": name, "data": json.dumps(snapshot(new), default=str)},
                  maxlen=STREAM_MAXLEN, approximate=True)
        pipe.expire(key, ttl)
    for event, seq in notifications_for(old, new):
        enqueue_notification(pipe, keys, new.id, event, seq)
