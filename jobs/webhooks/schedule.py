"""The schedule: notifications a job change stores, and when each delivery is due.

Redis layout (the key names come from :class:`jobs.store.keys.Keys`)::

    {ns}:wh:due            sorted set: notification "n|<job>|<event>|<at>|<seq>" -> 0
                           (and, from before per-tenant schedules, "d|<msg id>" -> due)
    {ns}:whdue:{tenant}    sorted set: the tenant's delivery msg ids -> when due
    {ns}:whdue             sorted set: tenant -> its earliest due delivery
    {ns}:wh:wake           list: a push wakes one idle dispatcher at once

**Why not Celery countdown retries.** With the Redis broker a task held for a
countdown longer than the visibility timeout is redelivered while it waits (Celery's
documented caveat for ETA/countdown tasks), so a 10-hour retry would be sent many
times. The schedule is a set of sorted sets instead; claiming a member moves its score
a *lease* ahead (:data:`LEASE_SECONDS`), so the member of a worker that is SIGKILLed
mid-POST is due again when the lease ends and another worker delivers it: **at least
once**, never lost, possibly twice (receivers dedupe on ``webhook-id``, the same for
every attempt of one message).

**Fair across tenants.** Deliveries wait in one sorted set per tenant, and a claim
takes them round-robin over the tenants with something due (oldest first), skipping a
tenant that already holds its cap of this dispatcher's threads. So however many
deliveries of one tenant are due or hanging, another tenant's next delivery is the
next one claimed where a thread is free.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any, Literal

from redis import Redis

from jobs.store.keys import Keys

EventName = Literal["job.succeeded", "job.failed", "job.canceled", "job.progress"]
TERMINAL_EVENTS: tuple[EventName, ...] = ("job.succeeded", "job.failed", "job.canceled")
ALL_EVENTS: tuple[EventName, ...] = (*TERMINAL_EVENTS, "job.progress")
#: waits before retry 1, 2, ... (seconds): the issue's "5 s, 5 min, 30 min, 2 h, 5 h,
#: 10 h", about 17.6 h in all; after the last one the delivery is ``failed``
RETRY_SCHEDULE: tuple[float, ...] = (5, 300, 1800, 7200, 18000, 36000)
#: a claimed member is due again after this long unless its attempt reschedules it
#: (the attempt's timeout plus margin): the redelivery delay after a worker dies
LEASE_SECONDS = 20.0
#: notifications one claim takes (each is expanded by the dispatcher's own thread)
NOTIFICATIONS_PER_CLAIM = 64

# Lua: claim due notifications, then up to ARGV[3] deliveries round-robin over the
# tenants with something due, none beyond a tenant's cap; every claimed member's score
# moves to now + lease.
#   KEYS: shared due, tenants; ARGV: now, lease end, limit, cap, notifications, tenant
#   key prefix, then pairs (tenant, deliveries of it this dispatcher has in flight)
_CLAIM = """
local now, lease_end = tonumber(ARGV[1]), ARGV[2]
local limit, cap, nlimit = tonumber(ARGV[3]), tonumber(ARGV[4]), tonumber(ARGV[5])
local prefix = ARGV[6]
local busy = {}
for i = 7, #ARGV, 2 do busy[ARGV[i]] = tonumber(ARGV[i + 1]) end
local out, taken, notes = {}, 0, 0
for _, m in ipairs(redis.call('ZRANGEBYSCORE', KEYS[1], '-inf', now, 'LIMIT', 0,
                              nlimit + limit)) do
  local delivery = string.sub(m, 1, 2) == 'd|'
  if (delivery and taken < limit) or (not delivery and notes < nlimit) then
    redis.call('ZADD', KEYS[1], 'XX', lease_end, m)
    out[#out + 1] = m
    if delivery then taken = taken + 1 else notes = notes + 1 end
  end
end
local tenants = redis.call('ZRANGEBYSCORE', KEYS[2], '-inf', now)
local more = true
while more and taken < limit do
  more = false
  for _, t in ipairs(tenants) do
    if taken >= limit then break end
    if (busy[t] or 0) < cap then
      local m = redis.call('ZRANGEBYSCORE', prefix .. t, '-inf', now, 'LIMIT', 0, 1)[1]
      if m then
        redis.call('ZADD', prefix .. t, 'XX', lease_end, m)
        busy[t] = (busy[t] or 0) + 1
        taken = taken + 1
        out[#out + 1] = 'd|' .. m .. '|' .. t
        more = true
      end
    end
  end
end
for _, t in ipairs(tenants) do
  local first = redis.call('ZRANGE', prefix .. t, 0, 0, 'WITHSCORES')
  if first[1] then redis.call('ZADD', KEYS[2], first[2], t)
  else redis.call('ZREM', KEYS[2], t) end
end
return out
"""
# Lua: when the next claimable member is due (nil: nothing pending); tenants at their
# cap (ARGV) are skipped, their deliveries wait for a thread of theirs to end
#   KEYS: shared due, tenants; ARGV: capped tenants
_NEXT_DUE = """
local best = redis.call('ZRANGE', KEYS[1], 0, 0, 'WITHSCORES')[2]
local capped = {}
for i = 1, #ARGV do capped[ARGV[i]] = true end
local ts = redis.call('ZRANGE', KEYS[2], 0, #ARGV, 'WITHSCORES')
for i = 1, #ts, 2 do
  if not capped[ts[i]] then
    if not best or tonumber(ts[i + 1]) < tonumber(best) then best = ts[i + 1] end
    break
  end
end
return best
"""
# Lua: set (ARGV[2] a score) or end (ARGV[2] == '') one delivery's place in its
# tenant's schedule; ARGV[4] == 'xx' only moves a member still there (an attempt that
# ends after another worker already delivered the message must not bring it back)
#   KEYS: tenant's due, tenants, shared due; ARGV: msg id, score | '', tenant, 'xx' | ''
_SET_DUE = """
local legacy = redis.call('ZREM', KEYS[3], 'd|' .. ARGV[1]) == 1
if ARGV[2] == '' then redis.call('ZREM', KEYS[1], ARGV[1])
elseif ARGV[4] == 'xx' and not legacy then redis.call('ZADD', KEYS[1], 'XX', ARGV[2], ARGV[1])
else redis.call('ZADD', KEYS[1], ARGV[2], ARGV[1]) end
local first = redis.call('ZRANGE', KEYS[1], 0, 0, 'WITHSCORES')
if first[1] then redis.call('ZADD', KEYS[2], first[2], ARGV[3])
else redis.call('ZREM', KEYS[2], ARGV[3]) end
return 1
"""
# Lua: expand one notification, exactly once (its member must still be in `due`)
#   KEYS: shared due, tenants; ARGV: member, now, ns, ttl, tenant, then triples
#   (msg id, delivery JSON, webhook id)
_EXPAND = """
if not redis.call('ZSCORE', KEYS[1], ARGV[1]) then return 0 end
redis.call('ZREM', KEYS[1], ARGV[1])
local ttl, tenant = tonumber(ARGV[4]), ARGV[5]
local queued = false
for i = 6, #ARGV, 3 do
  local key = ARGV[3] .. ':wh:delivery:' .. ARGV[i]
  if redis.call('SET', key, ARGV[i + 1], 'NX', 'EX', ttl) then
    redis.call('ZADD', ARGV[3] .. ':whdue:' .. tenant, ARGV[2], ARGV[i])
    queued = true
    if ARGV[i + 2] ~= '' then
      local idx = ARGV[3] .. ':wh:log:' .. ARGV[i + 2]
      redis.call('ZADD', idx, ARGV[2], ARGV[i])
      redis.call('ZREMRANGEBYRANK', idx, 0, -1001)
      redis.call('EXPIRE', idx, ttl)
    end
  end
end
if queued then redis.call('ZADD', KEYS[2], 'LT', ARGV[2], tenant) end
return 1
"""


def _s(v: Any) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


class Schedule:
    """The due sets of one namespace (see the module's layout)."""

    def __init__(self, redis: Redis, namespace: str, lease_seconds: float = LEASE_SECONDS
                 ) -> None:
        self.r = redis
        self.ns = namespace
        self.lease = float(lease_seconds)
        self.keys = Keys(namespace)
        self.shared = self.keys.webhook_due
        self.tenants = self.keys.webhook_tenants_due
        self.wake_key = self.keys.webhook_wake
        self._claim = redis.register_script(_CLAIM)
        self._next_due = redis.register_script(_NEXT_DUE)
        self._set_due = redis.register_script(_SET_DUE)
        self._expand = redis.register_script(_EXPAND)

    def tenant_key(self, tenant: str) -> str:
        return self.keys.webhook_tenant_due(tenant)

    def claim(self, limit: int, *, busy: dict[str, int] | None = None, cap: int | None = None,
              notifications: int = NOTIFICATIONS_PER_CLAIM, now: float | None = None
              ) -> list[str]:
        """Claim what is due: ``"n|..."`` notifications and ``"d|<msg id>|<tenant>"``
        deliveries (at most ``limit``; ``cap`` per tenant counting ``busy``)."""
        now = time.time() if now is None else now
        cap = limit if cap is None else cap
        pairs = [x for t, n in (busy or {}).items() if n for x in (t, n)]
        out = self._claim(keys=[self.shared, self.tenants],
                          args=[now, now + self.lease, max(0, limit), cap, notifications,
                                self.keys.webhook_tenant_due_prefix, *pairs])
        return [_s(m) for m in out]

    def next_due(self, capped: Iterable[str] = ()) -> float | None:
        """When the next member a claim could take is due (None: nothing pending)."""
        raw = self._next_due(keys=[self.shared, self.tenants], args=list(capped))
        return None if raw is None else float(_s(raw))

    def set_due(self, tenant: str, msg_id: str, at: float | None, *, only_if_queued: bool = False,
                client: Any = None) -> None:
        """Due at ``at`` (None: out of the schedule: delivered, failed or gone)."""
        self._set_due(keys=[self.tenant_key(tenant), self.tenants, self.shared],
                      args=[msg_id, "" if at is None else repr(float(at)), tenant,
                            "xx" if only_if_queued else ""], client=client)

    def expand(self, member: str, tenant: str, ttl: int, triples: list[str]) -> None:
        """Replace notification ``member`` by its deliveries, due now (exactly once)."""
        self._expand(keys=[self.shared, self.tenants],
                     args=[member, time.time(), self.ns, ttl, tenant, *triples])

    def wake(self, pipe: Any) -> None:
        pipe.lpush(self.wake_key, "1")
        pipe.ltrim(self.wake_key, 0, 63)

    def wait_for_work(self, timeout: float) -> None:
        """Block until a push to the wake list or ``timeout`` seconds."""
        self.r.blpop([self.wake_key], timeout=max(0.01, timeout))

    def pending_count(self) -> int:
        tenants = [_s(t) for t in self.r.zrange(self.tenants, 0, -1)]
        pipe = self.r.pipeline(transaction=False)
        pipe.zcard(self.shared)
        for t in tenants:
            pipe.zcard(self.tenant_key(t))
        return int(sum(pipe.execute()))
