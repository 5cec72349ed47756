"""The dispatcher: expands notifications and sends deliveries; one per worker process.

What happens when a job ends (or, opted in, moves)::

    JobStore.update ──MULTI──> record + {ns}:wh:due  "n|<job>|<event>|<seq>"  (+ wake)
                                              │  (same transaction: a job never ends
                                              │   without its notification being stored)
    Dispatcher (a thread in every worker process)
        claim due notifications with a lease ──> expand each (its own thread) into one
        delivery per subscribed webhook (+ the job's callback_url), due now in the
        tenant's schedule ──> claim deliveries round-robin across tenants, at most
        ``per_tenant`` of one tenant in flight ──> POST, signed, on a pool thread
        ──> 2xx: delivered | else: due again after the retry schedule's wait

**Fairness.** A tenant holds at most ``per_tenant`` of the ``threads`` at once, so
receivers of one tenant that hang until the timeout leave ``threads - per_tenant``
threads to everyone else; the claim picks due deliveries round-robin over tenants.

**On time.** When idle the loop sleeps until the earliest claimable due time (or a
push to the wake list, or at most ``poll_interval``), so a retry starts at its
scheduled time; when a capped tenant frees a thread the loop looks again within one
``poll_interval``.

Redirects are never followed; each attempt has a short timeout.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime
from urllib.parse import urlsplit, urlunsplit

import httpx

from jobs.webhooks.destinations import Network, WebhookURLError, check_url
from jobs.webhooks.schedule import RETRY_SCHEDULE, TERMINAL_EVENTS
from jobs.webhooks.signing import message_id, sign
from jobs.webhooks.store import Attempt, DeliveryRecord, WebhookStore, utcnow

log = logging.getLogger("lineup.webhooks")

USER_AGENT = "Lineup-Webhooks/1"
#: the longest the loop sleeps without looking at the schedule
POLL_SECONDS = 0.5


class Dispatcher:
    """Expands notifications and sends deliveries; one per worker process.

    Args:
        store: the namespace's :class:`WebhookStore`.
        load_job: job id -> ``(tenant, public job dict)`` or None (expired/unknown).
        networks: allowed destination networks (``[]``: public only).
        timeout: seconds per attempt (connect + read).
        threads: attempts in flight at once (a slow receiver holds one thread).
        per_tenant: attempts of one tenant in flight at once (default a quarter of
            ``threads``, at least 1).
        schedule: waits before each retry.
        poll_interval: the longest the idle loop sleeps before looking again.
    """

    def __init__(
        self, store: WebhookStore, load_job: Callable[[str], tuple[str, dict] | None], *,
        networks: list[Network], timeout: float = 5.0, threads: int = 16,
        per_tenant: int | None = None, schedule: Iterable[float] = RETRY_SCHEDULE,
        poll_interval: float = POLL_SECONDS,
    ) -> None:
        self.store = store
        self.load_job = load_job
        self.networks = networks
        self.timeout = timeout
        self.threads = int(threads)
        self.per_tenant = max(1, min(per_tenant or self.threads // 4, self.threads))
        self.schedule = tuple(schedule)
        self.poll_interval = float(poll_interval)
        self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="webhook")
        self._lock = threading.Lock()
        self._busy: dict[str, int] = {}  # tenant -> its attempts in flight here
        self._inflight = 0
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
                self.run_once(block=self.poll_interval)
            except Exception:  # Redis away, ...: keep the loop alive, try again soon
                log.exception("webhook dispatcher iteration failed")
                self._stop.wait(1.0)

    def in_flight(self) -> dict[str, int]:
        """Tenant -> attempts of it running on this dispatcher's threads now."""
        with self._lock:
            return dict(self._busy)

    def run_once(self, block: float = 0.0) -> int:
        """Expand due notifications and start due deliveries (as threads allow)."""
        with self._lock:
            free = self.threads - self._inflight
            busy = dict(self._busy)
        members = self.store.schedule.claim(free, busy=busy, cap=self.per_tenant)
        for m in members:
            if m.startswith("n|"):
                try:
                    self.expand(m)
                except Exception:  # the lease brings it back
                    log.exception("webhook notification %s failed", m)
            elif m.startswith("d|"):
                _, msg_id, *rest = m.split("|", 2)
                self._start(msg_id, rest[0] if rest else "")
        if not members and block > 0:
            self._idle(block, free)
        return len(members)

    def _idle(self, block: float, free: int) -> None:
        if free <= 0:  # every thread busy: wait for one to end, not for the wake list
            self._freed.wait(block)
            self._freed.clear()
            return
        with self._lock:
            capped = [t for t, n in self._busy.items() if n >= self.per_tenant]
        nxt = self.store.schedule.next_due(capped)
        wait = block if nxt is None else min(block, nxt - time.time())
        # sleep until then or until something is enqueued (a push to the wake list)
        self.store.schedule.wait_for_work(max(wait, 0.02))

    def _start(self, msg_id: str, tenant: str) -> None:
        with self._lock:
            self._busy[tenant] = self._busy.get(tenant, 0) + 1
            self._inflight += 1
        try:
            self._pool.submit(self._handle, msg_id, tenant)
        except RuntimeError:  # shut down: the lease brings it back
            self._done(tenant)

    def _done(self, tenant: str) -> bool:
        with self._lock:
            was_capped = self._busy.get(tenant, 0) >= self.per_tenant
            self._busy[tenant] -= 1
            if not self._busy[tenant]:
                del self._busy[tenant]
            self._inflight -= 1
        self._freed.set()
        return was_capped

    def _handle(self, msg_id: str, tenant: str) -> None:
        try:
            self.attempt(msg_id, tenant or None)
        except Exception:  # the lease brings it back
            log.exception("webhook delivery %s failed", msg_id)
        finally:
            if self._done(tenant):  # the tenant's next delivery may go now: look again
                try:
                    pipe = self.store.r.pipeline()
                    self.store.schedule.wake(pipe)
                    pipe.execute()
                except Exception:  # noqa: BLE001 - the poll looks again anyway
                    pass

    # -- notifications -> deliveries
    def expand(self, member: str) -> int:
        _, job_id, event, at, seq = member.split("|", 4)
        loaded = self.load_job(job_id)
        triples: list[str] = []
        tenant = ""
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
        self.store.schedule.expand(member, tenant, self.store.ttl, triples)
        return len(triples) // 3

    # -- one attempt
    def _secret(self, rec: DeliveryRecord) -> str | None:
        if rec.webhook_id is None:
            cb = self.store.callback(rec.job_id)
            return None if cb is None else cb["secret"]
        wh = self.store.get(rec.tenant, rec.webhook_id)
        return None if wh is None else wh.secret

    def attempt(self, msg_id: str, tenant: str | None = None) -> DeliveryRecord | None:
        rec = self.store.delivery(msg_id)
        if rec is None or rec.status != "pending":
            owner = rec.tenant if rec is not None else tenant
            if owner is not None:
                self.store.schedule.set_due(owner, msg_id, None)
            self.store.r.zrem(self.store.schedule.shared, f"d|{msg_id}")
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
            except httpx.ConnectError:
                error = "could not connect (refused or unreachable)"
            except httpx.RemoteProtocolError:
                error = "the receiver closed the connection without an HTTP answer"
            except httpx.HTTPError as exc:  # the class names the failure; no OS wording
                error = f"the request failed ({type(exc).__name__})"
        now = utcnow()
        rec.attempts += 1
        rec.log = [*rec.log, Attempt(at=now, status_code=status_code, error=error,
                                     duration_ms=1000 * (time.perf_counter() - t0))][-20:]
        due_at: float | None = None
        if error is None:
            rec.status, rec.delivered_at, rec.next_attempt_at = "delivered", now, None
            if rec.event_at is not None:
                rec.latency_s = now.timestamp() - rec.event_at
        elif secret is None or rec.attempts > len(self.schedule):
            rec.status, rec.next_attempt_at = "failed", None
        else:
            due_at = now.timestamp() + self.schedule[rec.attempts - 1]
            rec.next_attempt_at = datetime.fromtimestamp(due_at, UTC)
        self.store.save_delivery(rec, due_at)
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
