"""The Redis side of fair scheduling: per-tenant pending jobs and the dispatch window.

With ``Settings.scheduling = "fair"`` (the default) a submitted job is not sent to
Celery at once. Its id waits in its tenant's **pending** set
(``{ns}:pending:{lane}:{tenant}``), and a **dispatcher** -- the Lua script
:data:`_FILL`, run by whoever may have freed or filled a slot (a submit, a worker
after each job, every reaper pass) -- gives Celery only as many jobs as the live
workers have processes (the **dispatch window**, ``{ns}:slots:{lane}``, which every
worker keeps current), choosing each time the tenant with the fewest jobs **in
flight** (given to Celery and not finished), and among equals the one served longest
ago. So Celery's own queue stays about empty and FIFO there is harmless: a tenant
with a backlog of 200 jobs holds the slots it has, and another tenant's first job
takes the next slot that frees -- it waits for about one job, not for the backlog.

The script moves a job from *pending* to *in flight* atomically and the caller then
sends its task (:func:`jobs.dispatch.dispatch_ready`). Nothing is lost and nothing
runs twice across restarts of any process:

* every set is in Redis (AOF), nothing in a process's memory;
* a caller that dies between the script and the send leaves an in-flight ``queued``
  job without a message: the reaper's look for lost messages sends it
  (:meth:`jobs.reaper.Reaper.resend_lost`); a job stored but never made pending (an
  API killed inside a submit is not one: the record and the pending entry are one
  MULTI) is made pending again by the same look;
* a duplicate message is dropped by the claim (:mod:`jobs.leases`), which runs a job
  once at a time, whoever sent it;
* every change of a record leaves the sets in step in the record's own transaction
  (:func:`status_writes`): a job leaving ``queued`` leaves *pending* and
  *dispatched*, a finished job frees its slot. A job re-queued after its worker died
  keeps its slot (its task is sent again at once, ahead of the queue).
"""

from __future__ import annotations

import time

from jobs.store.fairsets import admit_writes
from jobs.store.lifecycle import Lifecycle
from jobs.store.models import JobRecord, JobStatus, lane
from jobs.store.part import text

#: the dispatcher: moves pending jobs into flight while the window has room, one at a
#: time to the tenant with the fewest in flight (ties: the one served longest ago; a
#: tenant stays in the ring, with its last turn, while it has jobs pending or in
#: flight, so a backlog that is handed out one job at a time keeps its place behind
#: a newcomer).
#: KEYS: pending-tenants, inflight, dispatched, slots, serial. ARGV: the pending
#: prefix, the per-tenant inflight prefix, now, headroom, the most to move.
_FILL = """
local now = tonumber(ARGV[3])
local window = tonumber(ARGV[4])
local slots = redis.call('HGETALL', KEYS[4])
for i = 1, #slots, 2 do
  local n, exp = string.match(slots[i + 1], '^(%d+)|([%d%.]+)$')
  if n and tonumber(exp) > now then
    window = window + tonumber(n)
  else
    redis.call('HDEL', KEYS[4], slots[i])
  end
end
local out = {}
local most = tonumber(ARGV[5])
while #out < most and redis.call('ZCARD', KEYS[2]) < window do
  local tenants = redis.call('ZRANGE', KEYS[1], 0, -1, 'WITHSCORES')
  local best, bf, bs = nil, 0, 0
  for i = 1, #tenants, 2 do
    local t, s = tenants[i], tonumber(tenants[i + 1])
    if redis.call('ZCARD', ARGV[1] .. t) == 0 then
      -- nothing to give it; it keeps its turn while it has jobs in flight
      if redis.call('ZCARD', ARGV[2] .. t) == 0 then redis.call('ZREM', KEYS[1], t) end
    else
      local f = redis.call('ZCARD', ARGV[2] .. t)
      if best == nil or f < bf or (f == bf and s < bs) then best, bf, bs = t, f, s end
    end
  end
  if best == nil then break end
  local id = redis.call('ZPOPMIN', ARGV[1] .. best)[1]
  redis.call('ZADD', KEYS[2], now, id)
  redis.call('ZADD', ARGV[2] .. best, now, id)
  redis.call('ZADD', KEYS[3], now, id)
  redis.call('ZADD', KEYS[1], redis.call('INCR', KEYS[5]), best)
  out[#out + 1] = id
end
return out
"""


class Fair(Lifecycle):
    """Pending jobs per tenant, the jobs in flight and the dispatch window."""

    def fill(self, ln: str, *, headroom: int = 0, most: int = 64) -> list[str]:
        """Move pending jobs of ``ln`` into flight while the window has room; returns
        their ids, whose tasks the caller sends (see the module doc)."""
        k = self.keys
        got = self.r.eval(
            _FILL, 5, k.pending_tenants(ln), k.inflight(ln), k.dispatched(ln), k.slots(ln),
            k.fair_serial, k.pending(ln, ""), k.inflight_of(ln, ""), repr(time.time()),
            int(headroom), int(most))
        return [i for i in (text(x) for x in got) if i]

    def publish_slots(self, ln: str, node: str, processes: int, ttl: float) -> None:
        """A live worker's processes on ``ln``, valid for ``ttl`` seconds (renewed)."""
        self.r.hset(self.keys.slots(ln), node, f"{int(processes)}|{time.time() + ttl:.3f}")

    def withdraw_slots(self, ln: str, node: str) -> None:
        self.r.hdel(self.keys.slots(ln), node)

    def is_pending(self, rec: JobRecord) -> bool:
        return self.r.zscore(self.keys.pending(lane(rec.kind), rec.tenant), rec.id) is not None

    def is_in_flight(self, rec: JobRecord) -> bool:
        return self.r.zscore(self.keys.inflight(lane(rec.kind)), rec.id) is not None

    def fair_states(self, recs: list[JobRecord]) -> list[tuple[bool, float | None]]:
        """Per record: whether it is pending, and when it was put in flight (``None``:
        not in flight) -- one round trip (the reaper's look for lost messages)."""
        pipe = self.r.pipeline()
        for rec in recs:
            pipe.zscore(self.keys.pending(lane(rec.kind), rec.tenant), rec.id)
            pipe.zscore(self.keys.inflight(lane(rec.kind)), rec.id)
        got = pipe.execute() if recs else []
        return [(got[2 * i] is not None,
                 None if got[2 * i + 1] is None else float(got[2 * i + 1]))
                for i in range(len(recs))]

    def admit(self, rec: JobRecord) -> None:
        """Make a stored ``queued`` job pending (the reaper: an orphan of a submit)."""
        pipe = self.r.pipeline()
        admit_writes(pipe, self.keys, rec)
        pipe.execute()

    def in_flight(self, ln: str) -> list[str]:
        return [i for i in (text(x) for x in self.r.zrange(self.keys.inflight(ln), 0, -1)) if i]

    def dispatch_counts(self, ln: str) -> dict[str, int]:
        """``in_flight``, ``dispatched`` (given out, not started) and ``window`` (the live
        workers' processes) of a lane, for the metrics."""
        pipe = self.r.pipeline()
        pipe.zcard(self.keys.inflight(ln))
        pipe.zcard(self.keys.dispatched(ln))
        pipe.hvals(self.keys.slots(ln))
        flying, sent, slots = pipe.execute()
        now, window = time.time(), 0
        for v in slots:
            n, _, exp = (text(v) or "").partition("|")
            if n.isdigit() and float(exp or 0) > now:
                window += int(n)
        return {"in_flight": int(flying), "dispatched": int(sent), "window": window}

    def prune_in_flight(self, ln: str) -> int:
        """Free the slots of in-flight ids whose record is finished or gone (a record
        lost by another path); returns how many. The reaper calls it each pass."""
        ids = self.in_flight(ln)
        stale = [(i, rec) for i, rec in zip(ids, self.records(ids), strict=True)
                 if rec is None or rec.status.terminal]
        if not stale:
            return 0
        pipe = self.r.pipeline()
        for job_id, rec in stale:
            pipe.zrem(self.keys.inflight(ln), job_id)
            pipe.zrem(self.keys.dispatched(ln), job_id)
            if rec is not None:
                pipe.zrem(self.keys.inflight_of(ln, rec.tenant), job_id)
        pipe.execute()
        return len(stale)

    def queue_position(self, rec: JobRecord) -> int | None:
        """How many jobs start before ``rec`` (0 = next), in the order the dispatcher
        gives them out: the jobs already given to Celery, then, per tenant, its pending
        jobs in turns (fewest in flight first). FIFO where the job is in no fair set."""
        if rec.status is not JobStatus.queued:
            return None
        ln, k = lane(rec.kind), self.keys
        pipe = self.r.pipeline()
        pipe.zrank(k.pending(ln, rec.tenant), rec.id)
        pipe.zrank(k.dispatched(ln), rec.id)
        pipe.zcard(k.dispatched(ln))
        pipe.zrange(k.pending_tenants(ln), 0, -1, withscores=True)
        mine, sent, n_sent, ring = pipe.execute()
        if sent is not None:
            return int(sent)
        if mine is None:
            return super().queue_position(rec)
        tenants = [(text(t) or "", float(s)) for t, s in ring]
        pipe = self.r.pipeline()
        for t, _ in tenants:
            pipe.zcard(k.pending(ln, t))
            pipe.zcard(k.inflight_of(ln, t))
        pipe.zcard(k.inflight_of(ln, rec.tenant))
        *counts, f_me = pipe.execute()
        served = dict(tenants).get(rec.tenant, 0.0)
        my_turn = int(f_me) + int(mine)  # the turn of rec among its tenant's jobs
        ahead = int(n_sent) + int(mine)
        for j, (t, s) in enumerate(tenants):
            if t == rec.tenant:
                continue
            pending, flying = int(counts[2 * j]), int(counts[2 * j + 1])
            # their jobs with an earlier turn (a tie goes to whoever was served first)
            ahead += min(pending, max(0, my_turn - flying + (1 if s < served else 0)))
        return ahead
