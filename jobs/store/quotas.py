"""What a tenant has in flight: the quotas' count and estimated seconds.

The active set (``{ns}:active:{tenant}``) is kept by the record transitions
(:meth:`~jobs.store.lifecycle.Lifecycle.create` adds, an end removes); this part
only reads it, pruning what ended by another path.
"""

from __future__ import annotations

from jobs.store.lifecycle import Lifecycle
from jobs.store.models import utcnow
from jobs.store.part import text


class Quotas(Lifecycle):
    """Per-tenant usage for the submit quotas."""

    def tenant_usage(self, tenant: str) -> tuple[int, float]:
        """``(jobs, estimated seconds)`` the tenant has queued or running right now.

        A queued job is charged its estimate; a running one its estimate or the time
        it has taken so far, whichever is more (the charge settles with the actual:
        an estimate that was low cannot be used to walk around the quota). Entries
        whose record ended or vanished by another path (a Redis restart, a record
        deleted) are dropped on the way, so a quota never counts ghosts.
        """
        active = self.keys.active(tenant)
        entries = [(text(i) or "", float(s))
                   for i, s in self.r.zrange(active, 0, -1, withscores=True)]
        # one round trip for all records (this runs on every job POST)
        recs = self.records([job_id for job_id, _ in entries])
        count, seconds, stale = 0, 0.0, []
        for (job_id, score), rec in zip(entries, recs, strict=True):
            if rec is None or rec.status.terminal:
                stale.append(job_id)
                continue
            count += 1
            if rec.started_at is not None and rec.status.value == "running":
                score = max(score, (utcnow() - rec.started_at).total_seconds())
            seconds += score
        if stale:
            self.r.zrem(active, *stale)
        return count, seconds
