"""Deleting a whole namespace: what a test session does with its private one."""

from __future__ import annotations

from typing import Any

from jobs.store.part import StorePart

#: keys deleted per DEL
_BATCH = 500


class Purge(StorePart):
    """Namespace-wide deletion."""

    def purge_namespace(self) -> int:
        """Delete every key of this namespace (tests); returns the count."""
        n = 0
        batch: list[Any] = []
        for k in self.r.scan_iter(match=self.keys.everything, count=1000):
            batch.append(k)
            if len(batch) >= _BATCH:
                n += self.r.delete(*batch)
                batch = []
        if batch:
            n += self.r.delete(*batch)
        return n
