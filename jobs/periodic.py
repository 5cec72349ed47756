"""A daemon thread that runs one pass every so often: the lease keeper and the reaper.

Both must outlive anything a pass can meet: a Redis outage skips the pass (the next
one tries again), any other error is logged and never ends the thread -- a reaper
that died on one bad record would leave every later orphan unreaped.
"""

from __future__ import annotations

import logging
import threading
from typing import Any, Self

from redis.exceptions import RedisError

log = logging.getLogger("lineup.liveness")


class Periodic:
    """Calls :meth:`tick` every ``interval`` seconds in a daemon thread until stopped."""

    interval: float
    name = "lineup-periodic"

    def __init__(self) -> None:
        self._halt = threading.Event()

    def start(self) -> Self:
        threading.Thread(target=self._loop, name=self.name, daemon=True).start()
        return self

    def stop(self) -> None:
        self._halt.set()

    def tick(self) -> Any:  # pragma: no cover - overridden
        raise NotImplementedError

    def _loop(self) -> None:
        while not self._halt.wait(self.interval):
            try:
                self.tick()
            except RedisError:  # Redis away: try again next pass
                continue
            except Exception:  # never let the thread die
                log.exception("%s pass failed", self.name)
