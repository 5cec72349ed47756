"""Noticing that Redis lost its data: the epoch key and its durable witness.

A Redis without persistence (or whose AOF was lost) comes back empty: every record,
queue and catalogue entry is gone, and without this nothing would say so -- lost
jobs would answer 404 like ids that never existed, and the built-in set would be
missing until a restart. So the service keeps an **epoch**::

    {ns}:epoch                          JSON {"id", "since", "previous", "lost_at"}
    system/redis-epoch/{ns}.json        the same, in the artifact store (durable)

:func:`current_epoch` reads the key; when it is missing it creates a new epoch
(``SET NX``: one process wins) and compares it with the copy in the artifact store,
which outlives Redis: a store copy with another id means the data was lost
(``previous`` and ``lost_at`` are then set, and the caller re-seeds what the service
needs, e.g. the built-in set). Job ids carry their creation time
(:func:`~jobs.store.new_job_id`), so an unknown id created before the epoch's
``since`` is a job lost with the data (410 ``job-lost``), not one that never existed.
"""

from __future__ import annotations

import json
import logging
import time
import uuid
from dataclasses import dataclass
from typing import Any

from jobs.store import JobStore, job_id_time
from lineup.store import ArtifactStore

log = logging.getLogger("lineup.epoch")


@dataclass(frozen=True)
class Epoch:
    id: str
    since: float
    previous: str | None = None
    lost_at: float | None = None

    @property
    def after_loss(self) -> bool:
        return self.previous is not None

    def lost_job(self, job_id: str) -> bool:
        """Whether an unknown ``job_id`` was issued before this epoch began after a loss."""
        t = job_id_time(job_id)
        return self.after_loss and t is not None and t < self.since

    def public(self) -> dict[str, Any]:
        return {"id": self.id, "since": self.since, "data_lost_at": self.lost_at}


def read_epoch(jobs: JobStore) -> Epoch | None:
    """The epoch as stored (``None`` until a reaper or the API created it)."""
    raw = jobs.read_epoch()
    return None if raw is None else _parse(raw)


def _parse(raw: Any) -> Epoch:
    d = json.loads(raw)
    return Epoch(d["id"], float(d["since"]), d.get("previous"), d.get("lost_at"))


def _witness_key(jobs: JobStore) -> str:
    return f"system/redis-epoch/{jobs.ns}.json"


def current_epoch(jobs: JobStore, store: ArtifactStore | None) -> tuple[Epoch, bool]:
    """The epoch, and whether *this call* found the data lost (then re-seed)."""
    raw = jobs.read_epoch()
    created_here = False
    if raw is None:
        witness = _read_witness(jobs, store)
        now = time.time()
        new = {"id": uuid.uuid4().hex[:16], "since": now,
               "previous": witness.get("id") if witness else None,
               "lost_at": now if witness else None}
        if jobs.create_epoch(json.dumps(new)):
            created_here = True
            if store is not None:
                store.put_bytes(_witness_key(jobs), json.dumps(new).encode())
        raw = jobs.read_epoch() or json.dumps(new)
    epoch = _parse(raw)
    if created_here and epoch.after_loss:
        log.error("Redis lost its data (epoch %s replaced by %s); jobs created before "
                  "now answer 410 job-lost", epoch.previous, epoch.id)
    return epoch, created_here and epoch.after_loss


def _read_witness(jobs: JobStore, store: ArtifactStore | None) -> dict[str, Any] | None:
    if store is None:
        return None
    try:
        return json.loads(store.get_bytes(_witness_key(jobs)))
    except (KeyError, ValueError, OSError):
        return None
