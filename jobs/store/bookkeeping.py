"""Namespace-wide bookkeeping of the reapers and of the data epoch.

Small values with no record of their own: the epoch (:mod:`jobs.epoch` decides what
it means), the Redis ``run_id`` the reapers saw last, and when each lost task
message was last sent again (:class:`jobs.reaper.Reaper`).
"""

from __future__ import annotations

from collections.abc import Iterable

from jobs.store.part import StorePart, text


class Bookkeeping(StorePart):
    """The epoch and the reapers' shared memory."""

    def read_epoch(self) -> str | None:
        """The stored epoch (JSON), ``None`` before one was created or after a loss."""
        return text(self.r.get(self.keys.epoch))

    def create_epoch(self, value: str) -> bool:
        """Store a new epoch unless one exists (``SET NX``: one process wins)."""
        return bool(self.r.set(self.keys.epoch, value, nx=True))

    def redis_restarted(self) -> bool:
        """Whether Redis restarted since any reaper last asked: its ``run_id`` is new
        per start, the one stored came back from the AOF (no stored one: first start,
        or the data is gone, and then there is nothing queued to re-send)."""
        run_id = str(self.r.info("server").get("run_id", ""))
        seen = text(self.r.getset(self.keys.reaper_run_id, run_id))
        return seen is not None and seen != run_id

    def resent_times(self) -> dict[str, float]:
        """Job id -> Unix time its lost message was last sent again."""
        return {text(k) or "": float(v) for k, v in self.r.hgetall(self.keys.lost_resent).items()}

    def note_resent(self, job_id: str, when: float) -> None:
        self.r.hset(self.keys.lost_resent, job_id, when)

    def forget_resent(self, job_ids: Iterable[str]) -> None:
        ids = list(job_ids)
        if ids:
            self.r.hdel(self.keys.lost_resent, *ids)
