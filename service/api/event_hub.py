"""One Redis reader for every open event stream of an API process, and the stream caps.

``GET /v1/jobs/{id}/events`` used to hold one connection of the asyncio client's pool
(100 connections by default) for each open stream, blocked in ``XREAD BLOCK``: the
101st stream of the process broke mid-body with ``MaxConnectionsError`` (and a
traceback), so a tenant holding 100 streams took every other tenant's away.

Now (measured in ``bench/reliability.py``, the ``streams`` case):

* :class:`EventHub` keeps **one** dedicated connection that ``XREAD BLOCK``\\ s over the
  stream keys of every subscriber at once and fans each entry out to the subscribers of
  its key (an ``asyncio.Queue`` each). A new subscription wakes the blocked read through
  a private wake stream (``Keys.events_wake``), so it is read at once -- no polling.
  The reader reads each key from the lowest position any of its subscribers still
  needs; each subscriber drops what it has already seen (stream ids are ordered), so a
  ``Last-Event-ID`` resume and a fresh snapshot can share a key.
* the short reads (the snapshot, the record check of an idle stream) go through a
  small **blocking** pool (``events_redis_connections``): a burst waits a moment for a
  connection instead of failing.
* :class:`StreamSlots` caps the open streams per tenant (``max_streams_per_tenant``) and
  per process (``max_streams``); the route takes the slot *before* it answers, so a
  refusal is a whole 429 problem with ``Retry-After``, never a stream cut after its
  headers.
* a stream that ends for any reason -- the job ended, the client went away, the server
  shuts down, Redis went away -- ends quietly: one log line at most, no traceback.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import uuid
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from redis.asyncio import BlockingConnectionPool
from redis.asyncio import Redis as AsyncRedis
from redis.exceptions import RedisError

log = logging.getLogger("lineup.api.events")

#: a subscriber's queue; a client that far behind is dropped (it resumes with Last-Event-ID)
QUEUE_MAX = 1000
#: the longest XREAD BLOCK of the reader (it is woken sooner by a new subscription)
READ_BLOCK_MS = 15_000
#: wait before the reader tries Redis again after an error
RETRY_S = 1.0

#: what a subscriber's queue yields to end its stream: the reason
END = "end"


def stream_id(s: str) -> tuple[int, int]:
    ms, _, seq = s.partition("-")
    return int(ms), int(seq or 0)


def _s(v: Any) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


@dataclass(eq=False)
class Subscription:
    """One open stream's place in the hub: its key, what it has seen, its queue."""

    key: str
    last: tuple[int, int]
    queue: asyncio.Queue[tuple[str, dict[str, str]] | tuple[str, None]] = field(
        default_factory=lambda: asyncio.Queue(QUEUE_MAX))
    closed: bool = False

    def offer(self, entry_id: str, fields: dict[str, str]) -> bool:
        """Queue an entry not seen yet; False when the subscriber is too far behind."""
        eid = stream_id(entry_id)
        if eid <= self.last or self.closed:
            return True
        try:
            self.queue.put_nowait((entry_id, fields))
        except asyncio.QueueFull:
            return False
        self.last = eid
        return True

    def end(self, reason: str) -> None:
        if self.closed:
            return
        self.closed = True
        while True:  # the end must fit even into a full queue
            try:
                self.queue.put_nowait((END, None))  # type: ignore[arg-type]
                return
            except asyncio.QueueFull:
                self.queue.get_nowait()


class EventHub:
    """The multiplexed reader (one Redis connection for all streams of the process)."""

    def __init__(self, redis_url: str, wake_key: str, *, short_connections: int = 16,
                 read_timeout: float = READ_BLOCK_MS / 1000 + 10) -> None:
        self.wake_key = f"{wake_key}"
        # the reader's own client: one connection, never shared with the short reads
        self._reader = AsyncRedis.from_url(
            redis_url, socket_connect_timeout=5, socket_timeout=read_timeout,
            max_connections=1)
        #: short reads (snapshots, record checks): a small pool that waits, never fails
        self.short = AsyncRedis(connection_pool=BlockingConnectionPool.from_url(
            redis_url, max_connections=short_connections, timeout=10,
            socket_connect_timeout=5, socket_timeout=10))
        self._subs: dict[str, set[Subscription]] = {}
        self._task: asyncio.Task[None] | None = None
        self._wake_id = "0-0"
        self._closed = False
        self.healthy = True

    # ------------------------------------------------------------ subscribers
    async def subscribe(self, key: str, after: str) -> Subscription:
        """Entries of ``key`` after the stream id ``after`` go to the returned queue."""
        sub = Subscription(key, stream_id(after))
        self._subs.setdefault(key, set()).add(sub)
        if self._closed:
            sub.end("shutdown")
            return sub
        if self._task is None or self._task.done():
            self._task = asyncio.create_task(self._run(), name="lineup-event-hub")
        else:
            await self._wake()
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        sub.closed = True
        subs = self._subs.get(sub.key)
        if subs is not None:
            subs.discard(sub)
            if not subs:
                del self._subs[sub.key]

    @property
    def subscribers(self) -> int:
        return sum(len(s) for s in self._subs.values())

    async def _wake(self) -> None:
        try:
            await self.short.xadd(self.wake_key, {"w": "1"}, maxlen=10, approximate=True)
            await self.short.expire(self.wake_key, 3600)
        except RedisError:
            pass  # the reader reads the new key at its next pass anyway

    # ------------------------------------------------------------ the reader
    def _positions(self) -> dict[str, str]:
        out: dict[str, str] = {self.wake_key: self._wake_id}
        for key, subs in self._subs.items():
            if subs:
                ms, seq = min(s.last for s in subs)
                out[key] = f"{ms}-{seq}"
        return out

    async def _run(self) -> None:
        try:
            if self._wake_id == "0-0":
                last = await self._reader.xrevrange(self.wake_key, count=1)
                self._wake_id = _s(last[0][0]) if last else "0-0"
            while self._subs and not self._closed:
                try:
                    got = await self._reader.xread(self._positions(), count=100,
                                                   block=READ_BLOCK_MS)
                except (RedisError, OSError) as exc:
                    self._fail(exc)
                    await asyncio.sleep(RETRY_S)
                    continue
                self.healthy = True
                self._deliver(got or [])
        except asyncio.CancelledError:
            pass
        finally:
            self._task = None

    def _deliver(self, got: Iterable[Any]) -> None:
        for raw_key, entries in got:
            key = _s(raw_key)
            if key == self.wake_key:
                if entries:
                    self._wake_id = _s(entries[-1][0])
                continue
            for sub in list(self._subs.get(key, ())):
                for entry_id, fields in entries:
                    if not sub.offer(_s(entry_id), {_s(k): _s(v) for k, v in fields.items()}):
                        log.info("an event stream fell %d events behind; ended (the client "
                                 "resumes with Last-Event-ID)", QUEUE_MAX)
                        sub.end("behind")
                        self.unsubscribe(sub)
                        break

    def _fail(self, exc: BaseException) -> None:
        """Redis went away: end every stream (clients reconnect after ``retry``)."""
        if self.healthy:
            log.warning("the event streams' Redis reader failed (%s: %s); %d open streams "
                        "ended, clients reconnect", type(exc).__name__, exc, self.subscribers)
        self.healthy = False
        for subs in list(self._subs.values()):
            for sub in list(subs):
                sub.end("redis")
                self.unsubscribe(sub)

    def end_all(self, reason: str = "shutdown") -> None:
        """End every open stream now and take no new ones (the server is stopping)."""
        self._closed = True
        for subs in list(self._subs.values()):
            for sub in list(subs):
                sub.end(reason)
        self._subs.clear()

    async def aclose(self) -> None:
        """Server shutdown: end every open stream, then close the connections."""
        self.end_all("shutdown")
        task = self._task
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        for client in (self._reader, self.short):
            with contextlib.suppress(Exception):  # shutting down
                await client.aclose()


def end_streams_on_signals(get_hub: Any) -> Any:
    """Chain SIGTERM / SIGINT so a stopping server ends its open streams first.

    uvicorn waits for every open connection before it runs the app's shutdown, and an
    event stream stays open until its job ends: without this a ``lineup api`` asked to
    stop waited for the jobs (or, with a graceful timeout, cancelled the streams with a
    traceback each). Called from the app's startup, where uvicorn's own handlers are
    installed (main thread only: elsewhere there are no signal handlers to chain).
    Returns a function that puts the previous handlers back.
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    loop = asyncio.get_running_loop()
    previous: dict[int, Any] = {}

    def handler(signum: int, frame: Any) -> None:
        h = get_hub()
        if h is not None:
            loop.call_soon_threadsafe(h.end_all, "shutdown")
        prev = previous.get(signum)
        if callable(prev):
            prev(signum, frame)

    for sig in (signal.SIGTERM, signal.SIGINT):
        try:
            previous[sig] = signal.getsignal(sig)
            signal.signal(sig, handler)
        except (ValueError, OSError):  # pragma: no cover - not the main interpreter
            previous.pop(sig, None)

    def restore() -> None:
        for sig, prev in previous.items():
            try:
                if signal.getsignal(sig) is handler:
                    signal.signal(sig, prev)
            except (ValueError, OSError, TypeError):  # pragma: no cover
                pass

    return restore


def new_hub_id() -> str:
    return uuid.uuid4().hex[:12]


class StreamSlots:
    """Open streams of this process, per tenant: at most ``per_tenant`` and ``total``."""

    def __init__(self, per_tenant: int, total: int) -> None:
        self.per_tenant, self.total = per_tenant, total
        self._open: dict[str, int] = {}

    def open(self, tenant: str) -> int:
        return self._open.get(tenant, 0)

    @property
    def open_total(self) -> int:
        return sum(self._open.values())

    def try_take(self, tenant: str) -> str | None:
        """Take a slot (None), or say which cap refused it ("tenant" / "total")."""
        if self.open(tenant) >= self.per_tenant:
            return "tenant"
        if self.open_total >= self.total:
            return "total"
        self._open[tenant] = self.open(tenant) + 1
        return None

    def give_back(self, tenant: str) -> None:
        n = self.open(tenant) - 1
        if n > 0:
            self._open[tenant] = n
        else:
            self._open.pop(tenant, None)
