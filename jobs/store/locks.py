"""Namespace-wide locks: short ones that expire by themselves, so a holder that dies
never blocks the others for longer than the lock's TTL."""

from __future__ import annotations

from jobs.store.part import StorePart, text


class Locks(StorePart):
    """Named locks (``{ns}:lock:{name}``) and the reaper's owned lock."""

    def try_lock(self, name: str, ttl_seconds: int) -> bool:
        """Take the namespace-wide lock ``name`` unless someone holds it (expires by itself)."""
        return bool(self.r.set(self.keys.lock(name), "1", nx=True, ex=ttl_seconds))

    def unlock(self, name: str) -> None:
        self.r.delete(self.keys.lock(name))

    def is_locked(self, name: str) -> bool:
        return bool(self.r.exists(self.keys.lock(name)))

    def hold_reaper_lock(self, owner: str, ttl_ms: int) -> bool:
        """Take the one-active-reaper lock for ``owner``, or extend it if ``owner``
        holds it already; ``False`` while another owner holds it (``SET NX PX``: a
        dead holder blocks the others for ``ttl_ms`` at most)."""
        key = self.keys.reaper_lock
        if self.r.set(key, owner, nx=True, px=ttl_ms):
            return True
        if text(self.r.get(key)) == owner:
            self.r.pexpire(key, ttl_ms)
            return True
        return False

    def release_reaper_lock(self) -> None:
        """Free the reaper lock whoever holds it (tests that run one pass at once)."""
        self.r.delete(self.keys.reaper_lock)
