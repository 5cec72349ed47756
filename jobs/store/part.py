"""What every part of the store shares: the client, the namespace's keys, the TTL,
and the one optimistic read-modify-write loop (WATCH/MULTI) that every change of a
stored record goes through."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

from redis import Redis
from redis.client import Pipeline
from redis.exceptions import WatchError

from jobs.store.keys import Keys

T = TypeVar("T")
#: queues the writes of one optimistic transaction on a pipeline (see StorePart.watched)
Writes = Callable[[Pipeline], Any]


def text(v: Any) -> str | None:
    """A Redis reply as ``str`` (clients with and without ``decode_responses``)."""
    if v is None:
        return None
    return v.decode() if isinstance(v, bytes) else str(v)


class StorePart:
    """The base of every part of :class:`jobs.store.JobStore` (they are mixins of it).

    Args:
        redis: a client (``decode_responses`` either way).
        namespace: key prefix (``Settings.namespace``).
        ttl_seconds: finished jobs (and their cache entries) expire after this long.
    """

    def __init__(self, redis: Redis, namespace: str = "lineup", ttl_seconds: int = 7 * 86400):
        self.r = redis
        self.ns = namespace
        self.ttl = int(ttl_seconds)
        self.keys = Keys(namespace)

    def system_key(self, name: str) -> str:
        """``{ns}:<name>``: bookkeeping of test kinds and tools (:meth:`Keys.system`)."""
        return self.keys.system(name)

    def ping(self) -> bool:
        try:
            return bool(self.r.ping())
        except Exception:
            return False

    def watched(
        self, keys: str | list[str], step: Callable[[Pipeline, bytes], tuple[T, Writes | None]]
    ) -> T | None:
        """Optimistic read-modify-write of ``keys[0]`` (the WATCH/MULTI retry loop).

        ``step(pipe, raw)`` may read more (the pipeline is in immediate mode, every key
        of ``keys`` watched) and returns ``(result, writes)``; ``writes(pipe)`` queues
        the changes, run in one MULTI/EXEC that fails if any watched key changed since
        -- then the whole step runs again on the new values. ``writes=None``: nothing
        to write. Returns ``None`` when ``keys[0]`` does not exist.
        """
        watch = [keys] if isinstance(keys, str) else list(keys)
        while True:
            with self.r.pipeline() as pipe:
                try:
                    pipe.watch(*watch)
                    raw = pipe.get(watch[0])
                    if raw is None:
                        pipe.unwatch()
                        return None
                    result, writes = step(pipe, raw)
                    if writes is None:
                        pipe.unwatch()
                        return result
                    pipe.multi()
                    writes(pipe)
                    pipe.execute()
                    return result
                except WatchError:
                    continue
