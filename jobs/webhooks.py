"""Webhooks: per-tenant subscriptions, signed deliveries with retries over a day.

What happens when a job ends (or, opted in, moves)::

    JobStore.update ──MULTI──> record + {ns}:wh:due  "n|<job>|<event>|<seq>"  (+ wake)
                                              │  (jobs.events.enqueue_notification, in the
                                              │   same transaction: a job never ends
                                              │   without its notification being stored)
    Dispatcher (a thread in every worker process)
        claim due members with a lease ──> expand "n|..." into one delivery per
        subscribed webhook (+ the job's callback_url) ──> "d|<msg id>" due now
        claim "d|..." ──> POST, signed ──> 2xx: delivered | else: due again later

Redis layout (``ns`` = ``Settings.namespace``)::

    {ns}:wh:{tenant}:{id}          JSON WebhookRecord (with its secret)
    {ns}:whs:{tenant}              set of the tenant's webhook ids
    {ns}:wh:callback:{job}         JSON {"url", "secret"} of a job's one-off callback
    {ns}:wh:delivery:{msg id}      JSON DeliveryRecord (body as first sent, attempt log)
    {ns}:wh:log:{webhook id}       sorted set of delivery ids by creation (the log)
    {ns}:wh:due                    sorted set: member -> when it is due (Unix seconds)
    {ns}:wh:wake                   list: a push wakes one idle dispatcher at once

**Why not Celery countdown retries.** With the Redis broker a task held for a
countdown longer than the visibility timeout is redelivered while it waits (Celery's
documented caveat for ETA/countdown tasks), so a 10-hour retry would be sent many
times. The schedule is a sorted set instead; claiming a member moves its score a
*lease* ahead (:data:`LEASE_SECONDS`), so the member of a worker that is SIGKILLed
mid-POST is due again when the lease ends and another worker delivers it: **at least
once**, never lost, possibly twice (receivers dedupe on ``webhook-id``, the same for
every attempt of one message).

**Signing** is the Standard Webhooks scheme (standardwebhooks.com), done by the
``standardwebhooks`` reference library: ``webhook-id``, ``webhook-timestamp`` and
``webhook-signature: v1,<base64 HMAC-SHA256(key, "id.timestamp.body")>``. Receivers
check it with :func:`lineup_client.verify_webhook` or any Standard Webhooks library.

**Destinations** must resolve only to addresses in ``LINEUP_WEBHOOK_ALLOWED_NETWORKS``
(comma-separated CIDRs; empty = public addresses only, so loopback, private, link-local
and metadata ranges are refused). The check runs when a webhook is registered (422)
and again before every attempt, and the request goes to the checked address (the
``Host`` header and TLS SNI keep the name), so DNS re-binding cannot redirect it.
Redirects are never followed; each attempt has a short timeout.
"""

from __future__ import annotations

import base64
import hashlib
import ipaddress
import json
import logging
import secrets
import socket
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime
from typing import Any, Literal
from urllib.parse import urlsplit, urlunsplit

import httpx
from pydantic import BaseModel, Field
from redis import Redis
from standardwebhooks import Webhook as StandardWebhook

from jobs.networks import Network

log = logging.getLogger("lineup.webhooks")

EventName = Literal["job.succeeded", "job.failed", "job.canceled", "job.progress"]
TERMINAL_EVENTS: tuple[EventName, ...] = ("job.succeeded", "job.failed", "job.canceled")
ALL_EVENTS: tuple[EventName, ...] = (*TERMINAL_EVENTS, "job.progress")
#: waits before retry 1, 2, ... (seconds): the issue's "5 s, 5 min, 30 min, 2 h, 5 h,
#: 10 h", about 17.6 h in all; after the last one the delivery is ``failed``
RETRY_SCHEDULE: tuple[float, ...] = (5, 300, 1800, 7200, 18000, 36000)
MAX_URL_LENGTH = 2048
#: a claimed member is due again after this long unless its attempt reschedules it
#: (the attempt's timeout plus margin): the redelivery delay after a worker dies
LEASE_SECONDS = 20.0
USER_AGENT = "Lineup-Webhooks/1"


class WebhookURLError(ValueError):
    """A webhook destination that is refused; ``code`` is the problem code."""

    def __init__(self, code: str, detail: str) -> None:
        super().__init__(detail)
        self.code = code
        self.detail = detail


# ---------------------------------------------------------------------- destinations
def address_allowed(addr: str, networks: list[Network]) -> bool:
    ip = ipaddress.ip_address(addr.split("%", 1)[0])
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped  # ::ffff:10.0.0.1 is 10.0.0.1
    if networks:
        return any(ip in net for net in networks)
    return ip.is_global and not ip.is_multicast


def resolve(host: str, port: int) -> list[str]:
    """Every address ``host`` resolves to (an IP literal resolves to itself)."""
    infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    return sorted({str(info[4][0]) for info in infos})


def check_url(url: str, networks: list[Network]) -> tuple[str, int, list[str]]:
    """Check a destination; returns ``(host, port, addresses)``.

    Raises:
        WebhookURLError: too long, not http(s), credentials in it, no host, does not
            resolve, or an address outside ``networks`` (public-only when empty).
    """
    if len(url) > MAX_URL_LENGTH:
        raise WebhookURLError("webhook-url-too-long",
                              f"the URL has {len(url)} characters; at most {MAX_URL_LENGTH}")
    try:
        parts = urlsplit(url)
        port = parts.port or (443 if parts.scheme == "https" else 80)
    except ValueError as exc:
        raise WebhookURLError("invalid-webhook-url", f"not a URL: {exc}") from None
    if parts.scheme not in ("http", "https"):
        raise WebhookURLError("webhook-url-scheme",
                              f"scheme {parts.scheme!r} is not http or https")
    if parts.username or parts.password:
        raise WebhookURLError("invalid-webhook-url", "credentials in a webhook URL are refused; "
                              "authenticate the request by its signature")
    host = parts.hostname
    if not host:
        raise WebhookURLError("invalid-webhook-url", "the URL has no host")
    try:
        addrs = resolve(host, port)
    except (OSError, UnicodeError) as exc:
        raise WebhookURLError("webhook-host-unresolvable",
                              f"{host!r} does not resolve: {exc}") from None
    refused = [a for a in addrs if not address_allowed(a, networks)]
    if refused or not addrs:
        where = ("public addresses only" if not networks
                 else "LINEUP_WEBHOOK_ALLOWED_NETWORKS=" + ",".join(map(str, networks)))
        raise WebhookURLError(
            "webhook-destination-refused",
            f"{host!r} resolves to {', '.join(refused) or 'nothing'}, outside the allowed "
            f"networks ({where})")
    return host, port, addrs


def new_secret() -> str:
    """A ``whsec_<base64>`` secret: 32 random bytes (HMAC-SHA256 key size)."""
    return "whsec_" + base64.b64encode(secrets.token_bytes(32)).decode()


def sign(secret: str, msg_id: str, timestamp: int, body: bytes) -> str:
    """``v1,<base64>``: the Standard Webhooks signature, by its reference library."""
    return StandardWebhook(secret).sign(msg_id, datetime.fromtimestamp(timestamp, UTC), body)


def utcnow() -> datetime:
    return datetime.now(UTC)


# ---------------------------------------------------------------------- records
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


def message_id(webhook_id: str | None, job_id: str, event: str, seq: str) -> str:
    """Deterministic: a notification expanded twice yields the same message ids."""
    raw = f"{webhook_id or 'callback'}|{job_id}|{event}|{seq}".encode()
    return "msg_" + hashlib.sha256(raw).hexdigest()[:26]


# Lua: claim up to ARGV[3] due members, pushing their score to now + lease
_CLAIM = """
local due = redis.call('ZRANGEBYSCORE', KEYS[1], '-inf', ARGV[1], 'LIMIT', 0, ARGV[3])
for _, m in ipairs(due) do redis.call('ZADD', KEYS[1], 'XX', ARGV[2], m) end
return due
"""
# Lua: expand one notification, exactly once (its member must still be in `due`)
#   KEYS: due; ARGV: member, now, ns, then triples (msg id, delivery JSON, webhook id)
_EXPAND = """
if not redis.call('ZSCORE', KEYS[1], ARGV[1]) then return 0 end
redis.call('ZREM', KEYS[1], ARGV[1])
local ttl = tonumber(ARGV[4])
for i = 5, #ARGV, 3 do
  local key = ARGV[3] .. ':wh:delivery:' .. ARGV[i]
  if redis.call('SET', key, ARGV[i + 1], 'NX', 'EX', ttl) then
    redis.call('ZADD', KEYS[1], ARGV[2], 'd|' .. ARGV[i])
    if ARGV[i + 2] ~= '' then
      local idx = ARGV[3] .. ':wh:log:' .. ARGV[i + 2]
      redis.call('ZADD', idx, ARGV[2], ARGV[i])
      redis.call('ZREMRANGEBYRANK', idx, 0, -1001)
      redis.call('EXPIRE', idx, ttl)
    end
  end
end
return 1
"""


class WebhookStore:
    """Webhooks, callbacks and deliveries in Redis under ``namespace``."""

    def __init__(self, redis: Redis, namespace: str, ttl_seconds: int = 7 * 86400, *,
                 lease_seconds: float = LEASE_SECONDS) -> None:
        self.r = redis
        self.ns = namespace
        self.ttl = int(ttl_seconds)
        self.lease = float(lease_seconds)
        self._claim = redis.register_script(_CLAIM)
        self._expand = redis.register_script(_EXPAND)

    def k(self, *parts: str) -> str:
        return ":".join((self.ns, *parts))

    # -- webhooks
    def create(self, rec: WebhookRecord) -> WebhookRecord:
        pipe = self.r.pipeline()
        pipe.set(self.k("wh", rec.tenant, rec.id), rec.model_dump_json())
        pipe.sadd(self.k("whs", rec.tenant), rec.id)
        pipe.execute()
        return rec

    def get(self, tenant: str, webhook_id: str) -> WebhookRecord | None:
        raw = self.r.get(self.k("wh", tenant, webhook_id))
        return None if raw is None else WebhookRecord.model_validate_json(raw)

    def list(self, tenant: str) -> list[WebhookRecord]:
        ids = sorted(_s(i) for i in self.r.smembers(self.k("whs", tenant)))
        raws = self.r.mget([self.k("wh", tenant, i) for i in ids]) if ids else []
        recs = [WebhookRecord.model_validate_json(r) for r in raws if r is not None]
        return sorted(recs, key=lambda w: w.created_at)

    def delete(self, tenant: str, webhook_id: str) -> bool:
        pipe = self.r.pipeline()
        pipe.delete(self.k("wh", tenant, webhook_id))
        pipe.srem(self.k("whs", tenant), webhook_id)
        return bool(pipe.execute()[0])

    def set_callback(self, job_id: str, url: str, secret: str) -> None:
        self.r.set(self.k("wh", "callback", job_id), json.dumps({"url": url, "secret": secret}),
                   ex=self.ttl)

    def callback(self, job_id: str) -> dict[str, str] | None:
        raw = self.r.get(self.k("wh", "callback", job_id))
        return None if raw is None else json.loads(raw)

    # -- deliveries
    def delivery(self, msg_id: str) -> DeliveryRecord | None:
        raw = self.r.get(self.k("wh", "delivery", msg_id))
        return None if raw is None else DeliveryRecord.model_validate_json(raw)

    def deliveries(self, webhook_id: str, limit: int = 50) -> list[DeliveryRecord]:
        ids = [_s(i) for i in self.r.zrevrange(self.k("wh", "log", webhook_id), 0, limit - 1)]
        raws = self.r.mget([self.k("wh", "delivery", i) for i in ids]) if ids else []
        return [DeliveryRecord.model_validate_json(r) for r in raws if r is not None]

    def redeliver(self, msg_id: str) -> DeliveryRecord | None:
        """Send a delivery again now (same message id), whatever its state."""
        rec = self.delivery(msg_id)
        if rec is None:
            return None
        rec.status, rec.next_attempt_at = "pending", utcnow()
        pipe = self.r.pipeline()
        pipe.set(self.k("wh", "delivery", msg_id), rec.model_dump_json(), keepttl=True)
        pipe.zadd(self.k("wh", "due"), {f"d|{msg_id}": time.time()})
        pipe.lpush(self.k("wh", "wake"), "1")
        pipe.ltrim(self.k("wh", "wake"), 0, 63)
        pipe.execute()
        return rec

    def pending_count(self) -> int:
        return int(self.r.zcard(self.k("wh", "due")))

    # -- the schedule
    def claim(self, limit: int, *, now: float | None = None) -> list[str]:
        now = time.time() if now is None else now
        return [_s(m) for m in self._claim(keys=[self.k("wh", "due")],
                                           args=[now, now + self.lease, limit])]

    def wait_for_work(self, timeout: float) -> None:
        self.r.blpop([self.k("wh", "wake")], timeout=max(0.01, timeout))


def _s(v: Any) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


# ---------------------------------------------------------------------- delivery
class Dispatcher:
    """Expands notifications and sends deliveries; one per worker process.

    Args:
        store: the namespace's :class:`WebhookStore`.
        load_job: job id -> ``(tenant, public job dict)`` or None (expired/unknown).
        networks: allowed destination networks (``[]``: public only).
        timeout: seconds per attempt (connect + read).
        threads: attempts in flight at once (a slow receiver holds one thread).
        schedule: waits before each retry.
    """

    def __init__(
        self, store: WebhookStore, load_job: Callable[[str], tuple[str, dict] | None], *,
        networks: list[Network], timeout: float = 5.0, threads: int = 4,
        schedule: Iterable[float] = RETRY_SCHEDULE,
    ) -> None:
        self.store = store
        self.load_job = load_job
        self.networks = networks
        self.timeout = timeout
        self.threads = threads
        self.schedule = tuple(schedule)
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix="webhook")
        self._free = threading.Semaphore(threads)
        self._freed = threading.Event()  # set whenever an attempt ends and frees a thread
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._http = httpx.Client(timeout=timeout, follow_redirects=False,
                                  headers={"User-Agent": USER_AGENT})

    # -- loop
    def start(self) -> Dispatcher:
        self._thread = threading.Thread(target=self._run, name="webhook-dispatcher",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self._pool.shutdown(wait=False, cancel_futures=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.run_once(block=1.0)
            except Exception:  # Redis away, ...: keep the loop alive, try again soon
                log.exception("webhook dispatcher iteration failed")
                self._stop.wait(1.0)

    def run_once(self, block: float = 0.0) -> int:
        """Claim and start what is due (as many as there are free threads)."""
        free = 0
        while self._free.acquire(blocking=False):
            free += 1
        try:
            members = self.store.claim(free) if free else []
        except Exception:
            for _ in range(free):
                self._free.release()
            raise
        for _ in range(free - len(members)):
            self._free.release()
        for m in members:
            self._pool.submit(self._handle, m)
        if not members and block > 0:
            if free:  # idle: sleep until something is enqueued (a push to the wake list)
                self.store.wait_for_work(block)
            else:  # all threads busy: wait for one to finish, not for the wake list
                self._freed.wait(block)
                self._freed.clear()
        return len(members)

    def _handle(self, member: str) -> None:
        try:
            if member.startswith("n|"):
                self.expand(member)
            elif member.startswith("d|"):
                self.attempt(member[2:])
        except Exception:  # the lease brings it back
            log.exception("webhook work item %s failed", member)
        finally:
            self._free.release()
            self._freed.set()

    # -- notifications -> deliveries
    def expand(self, member: str) -> int:
        _, job_id, event, at, seq = member.split("|", 4)
        loaded = self.load_job(job_id)
        triples: list[str] = []
        if loaded is not None:
            tenant, job = loaded
            body = json.dumps({"type": event, "timestamp": utcnow().isoformat(), "data": job},
                              separators=(",", ":"), default=str)
            targets: list[tuple[str | None, str]] = [
                (w.id, w.url) for w in self.store.list(tenant) if event in w.events]
            cb = self.store.callback(job_id) if event in TERMINAL_EVENTS else None
            if cb is not None:
                targets.append((None, cb["url"]))
            for webhook_id, url in targets:
                mid = message_id(webhook_id, job_id, event, seq)
                rec = DeliveryRecord(id=mid, webhook_id=webhook_id, tenant=tenant, url=url,
                                     event=event, job_id=job_id, body=body,  # type: ignore[arg-type]
                                     next_attempt_at=utcnow(), event_at=float(at))
                triples += [mid, rec.model_dump_json(), webhook_id or ""]
        self.store._expand(keys=[self.store.k("wh", "due")],
                           args=[member, time.time(), self.store.ns, self.store.ttl, *triples])
        if triples:
            self.run_once()  # start the new deliveries now, not at the next wake
        return len(triples) // 3

    # -- one attempt
    def _secret(self, rec: DeliveryRecord) -> str | None:
        if rec.webhook_id is None:
            cb = self.store.callback(rec.job_id)
            return None if cb is None else cb["secret"]
        wh = self.store.get(rec.tenant, rec.webhook_id)
        return None if wh is None else wh.secret

    def attempt(self, msg_id: str) -> DeliveryRecord | None:
        rec = self.store.delivery(msg_id)
        due_key = self.store.k("wh", "due")
        if rec is None or rec.status != "pending":
            self.store.r.zrem(due_key, f"d|{msg_id}")
            return rec
        secret = self._secret(rec)
        t0 = time.perf_counter()
        status_code: int | None = None
        error: str | None = None
        if secret is None:  # the webhook was deleted: nothing to sign with, stop
            error = "the webhook was deleted"
        else:
            try:
                status_code = self._post(rec, secret)
                if not 200 <= status_code < 300:
                    error = (f"answered {status_code} (redirects are not followed)"
                             if 300 <= status_code < 400 else f"answered {status_code}")
            except WebhookURLError as exc:
                error = exc.detail
            except httpx.TimeoutException:
                error = f"no answer within {self.timeout:g} s"
            except httpx.HTTPError as exc:
                error = f"{type(exc).__name__}: {exc}"
        now = utcnow()
        rec.attempts += 1
        rec.log = [*rec.log, Attempt(at=now, status_code=status_code, error=error,
                                     duration_ms=1000 * (time.perf_counter() - t0))][-20:]
        pipe = self.store.r.pipeline()
        if error is None:
            rec.status, rec.delivered_at, rec.next_attempt_at = "delivered", now, None
            if rec.event_at is not None:
                rec.latency_s = now.timestamp() - rec.event_at
            pipe.zrem(due_key, f"d|{msg_id}")
        elif secret is None or rec.attempts > len(self.schedule):
            rec.status, rec.next_attempt_at = "failed", None
            pipe.zrem(due_key, f"d|{msg_id}")
        else:
            wait = self.schedule[rec.attempts - 1]
            rec.next_attempt_at = datetime.fromtimestamp(now.timestamp() + wait, UTC)
            pipe.zadd(due_key, {f"d|{msg_id}": now.timestamp() + wait}, xx=True)
        pipe.set(self.store.k("wh", "delivery", msg_id), rec.model_dump_json(), keepttl=True)
        pipe.execute()
        if error is not None:
            log.info("webhook %s to %s: attempt %d failed: %s", msg_id, rec.url,
                     rec.attempts, error)
        return rec

    def _post(self, rec: DeliveryRecord, secret: str) -> int:
        """POST to the checked address itself (Host header and SNI keep the name)."""
        host, port, addrs = check_url(rec.url, self.networks)
        parts = urlsplit(rec.url)
        ip = addrs[0]
        netloc = (f"[{ip}]" if ":" in ip else ip) + (f":{parts.port}" if parts.port else "")
        pinned = urlunsplit((parts.scheme, netloc, parts.path or "/", parts.query, ""))
        body = rec.body.encode()
        ts = int(time.time())
        headers = {
            "Host": parts.netloc.rsplit("@", 1)[-1],
            "Content-Type": "application/json",
            "webhook-id": rec.id,
            "webhook-timestamp": str(ts),
            "webhook-signature": sign(secret, rec.id, ts, body),
        }
        resp = self._http.post(pinned, content=body, headers=headers,
                               extensions={"sni_hostname": host})
        resp.close()
        return resp.status_code
