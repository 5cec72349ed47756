"""The key layout (no Redis): names, the legacy renames, and the lightness of the store."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from jobs.store.keys import LEGACY_SEGMENTS, Keys

REPO = Path(__file__).resolve().parents[3]


def test_keys_spell_the_documented_layout() -> None:
    k = Keys("ns")
    assert k.job("j_1") == "ns:job:j_1"
    assert k.cancel("j_1") == "ns:job:j_1:cancel"
    assert k.job_events("j_1") == "ns:job:j_1:events"
    assert k.lease("j_1") == "ns:lease:j_1"
    assert k.keeper("host", 42) == "ns:keeper:host:42"
    assert (k.reaper_lock, k.reaper_run_id, k.lost_resent) == (
        "ns:reaper:lock", "ns:reaper:redis-run-id", "ns:reaper:lost-resent")
    assert k.prototype_set("t", "cars") == "ns:prototype-set:t:cars"
    assert k.prototype_sets("t") == "ns:prototype-sets:t"
    assert (k.webhook_due, k.webhook_wake) == ("ns:wh:due", "ns:wh:wake")
    # a client's idempotency key of any length is one fixed-size, tenant-scoped name
    assert len(k.idempotency("t", "x" * 5000)) == len(k.idempotency("t", "y"))
    assert k.idempotency("t", "a") != k.idempotency("u", "a")


def test_every_key_is_in_the_layout_table() -> None:
    """The docstring is the documentation of the layout: each builder's first
    segment appears in it."""
    doc = sys.modules[Keys.__module__].__doc__ or ""
    k = Keys("ns")
    names = [k.job("x"), k.cancel("x"), k.job_events("x"), k.lease("x"), k.keeper("h", 1),
             k.tenant_jobs("t"), k.active("t"), k.state("queued"), k.queued("spectral"),
             k.cache("t", "c"), k.prepared("t"), k.idempotency("t", "i"), k.metrics("m"),
             k.mesh("t", "m"), k.meshes("t"), k.prototype_set("t", "p"),
             k.prototype_sets("t"), k.lock("l"), k.worker("w"), k.reaper_lock,
             k.reaper_run_id, k.lost_resent, k.epoch, k.layout, k.webhook_due,
             k.webhook_wake]
    for name in names:
        assert "{ns}:" + name.split(":")[1] in doc, name


def test_legacy_keys_map_onto_the_glossary_names() -> None:
    k = Keys("lineup-x")
    assert LEGACY_SEGMENTS == {"pset": "prototype-set", "psets": "prototype-sets"}
    assert k.renamed("lineup-x:pset:t:cars") == k.prototype_set("t", "cars")
    assert k.renamed("lineup-x:psets:t") == k.prototype_sets("t")
    # current names, other namespaces and other kinds of keys are not legacy
    assert k.renamed(k.prototype_set("t", "cars")) is None
    assert k.renamed("other:pset:t:cars") is None
    assert k.renamed(k.mesh("t", "m_1")) is None
    assert k.legacy_patterns() == ["lineup-x:pset:*", "lineup-x:psets:*"]


def test_importing_the_store_is_light() -> None:
    """The API, every worker and every tool import the store: it must not pull in the
    spectral library (scipy), the webhook sender (httpx, standardwebhooks) or torch."""
    heavy = ["scipy", "lineup.spectral", "httpx", "standardwebhooks", "torch"]
    code = ("import sys, jobs.store, jobs.events, jobs.config; "
            f"print(','.join(m for m in {heavy!r} if m in sys.modules))")
    # this checkout first on the path, as in the tests' own process
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), *sys.path])}
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                         text=True, check=True, env=env)
    assert out.stdout.strip() == "", f"importing jobs.store loaded {out.stdout.strip()}"
