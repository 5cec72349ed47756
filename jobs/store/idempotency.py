"""Idempotency keys: one ``Idempotency-Key`` of a tenant names one job for 24 h."""

from __future__ import annotations

import json

from jobs.store.part import StorePart

#: how long a key names its job (the Stripe convention)
IDEMPOTENCY_TTL_SECONDS = 86400


class Idempotency(StorePart):
    """``Idempotency-Key`` -> ``(job_id, body_hash)``, per tenant."""

    def get_idempotency(self, tenant: str, key: str) -> tuple[str, str] | None:
        """``(job_id, body_hash)`` stored for this tenant's Idempotency-Key, or ``None``."""
        raw = self.r.get(self.keys.idempotency(tenant, key))
        if raw is None:
            return None
        d = json.loads(raw)
        return d["job_id"], d["body_hash"]

    def set_idempotency(
        self, tenant: str, key: str, job_id: str, body_hash_: str,
        ttl_seconds: int = IDEMPOTENCY_TTL_SECONDS,
    ) -> tuple[str, str]:
        """Remember the key -> job; if another request won the race, return *its* pair.

        (``SET NX``: the first writer wins, so two concurrent POSTs with one key end
        on one job; the loser should delete or cancel its own fresh record.)
        """
        ok = self.r.set(
            self.keys.idempotency(tenant, key),
            json.dumps({"job_id": job_id, "body_hash": body_hash_}),
            nx=True,
            ex=ttl_seconds,
        )
        if ok:
            return job_id, body_hash_
        got = self.get_idempotency(tenant, key)
        return got if got is not None else (job_id, body_hash_)

    def clear_idempotency(self, tenant: str, key: str) -> None:
        """Forget a key whose request failed before its job existed."""
        self.r.delete(self.keys.idempotency(tenant, key))
