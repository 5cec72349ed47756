"""Moving keys an older layout wrote to their current names, once per namespace.

Layout 2 (:data:`jobs.store.keys.LAYOUT_VERSION`) spells the prototype-set keys as
the glossary does (``{ns}:prototype-set:…`` for ``{ns}:pset:…``). Every API and
worker process runs :meth:`Migrations.migrate_keys` when it starts (its reaper, and
the registration of the built-in set), so a deployment upgraded in place finds its
sets under the new names before it serves. The version key makes the repeat cheap
(one GET); each move is one atomic script, so processes starting together cannot
lose a key between them, and a run cut short is finished by the next one.
"""

from __future__ import annotations

from jobs.store.keys import LAYOUT_VERSION
from jobs.store.part import StorePart, text

#: move KEYS[1] to KEYS[2]; when both exist (a new writer came first) a set is merged
#: into the new one and a record keeps its new copy. 1: renamed, 2: merged, 0: gone
_MOVE = """
if redis.call('EXISTS', KEYS[1]) == 0 then return 0 end
if redis.call('EXISTS', KEYS[2]) == 0 then redis.call('RENAME', KEYS[1], KEYS[2]) return 1 end
if redis.call('TYPE', KEYS[1]).ok == 'set' then
  redis.call('SUNIONSTORE', KEYS[2], KEYS[2], KEYS[1])
end
redis.call('DEL', KEYS[1])
return 2
"""


class Migrations(StorePart):
    """The one-time key migrations of the store."""

    def layout_version(self) -> int:
        """The layout this namespace's keys follow (1: never migrated)."""
        return int(text(self.r.get(self.keys.layout)) or 1)

    def migrate_keys(self) -> int:
        """Rename the keys of older layouts (idempotent); returns how many moved."""
        if self.layout_version() >= LAYOUT_VERSION:
            return 0
        moved = 0
        for pattern in self.keys.legacy_patterns():
            for raw in self.r.scan_iter(match=pattern, count=1000):
                old = text(raw) or ""
                new = self.keys.renamed(old)
                if new is not None and int(self.r.eval(_MOVE, 2, old, new)):
                    moved += 1
        self.r.set(self.keys.layout, LAYOUT_VERSION)
        return moved
