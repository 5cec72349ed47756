"""Prometheus metrics shared by the API and the workers, counted in Redis.

The API process and every worker process change the same numbers, so the counts
live in Redis (:meth:`jobs.store.JobStore.incr_counter` and the counters the
record transitions bump) and a custom collector reads them at scrape time: one
consistent value across any number of processes and machines, no multiprocess
directory to manage. The API mounts :func:`render_metrics` at ``/metrics``.

Exposed families (names are stable):

``lineup_jobs{state}``                       gauge: jobs queued / running now
``lineup_dispatch{lane,what}``               gauge, fair scheduling: jobs ``in_flight``,
                                             ``dispatched`` (not started), the ``window``
``lineup_jobs_created_total{kind}``          jobs created
``lineup_jobs_finished_total{kind,status}``  jobs that ended succeeded / failed / canceled
``lineup_job_duration_seconds{kind}``        histogram of start -> finish time
``lineup_cache_hits_total{kind}``            requests answered from an earlier identical job
``lineup_basis_cache_total{result}``         eigenbasis look-ups in BasisCache (hit / miss)
``lineup_job_redeliveries_total{kind}``      starts after the first (worker died mid-job)

With ``per_tenant=True`` (the API shows them only to a scrape with the metrics token,
``LINEUP_METRICS_TOKEN``), also:

``lineup_tenant_active_jobs{tenant}``        gauge: the tenant's queued + running jobs
``lineup_tenant_stored_bytes{tenant}``       gauge: bytes its meshes are charged (quota)
``lineup_tenant_meshes{tenant}``             gauge: its stored meshes
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator

from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
    Metric,
)
from prometheus_client.exposition import CONTENT_TYPE_LATEST

from jobs.store import JobStore

#: counter hash names in Redis (``{ns}:metrics:{name}``), field = label value
CACHE_HITS = "cache_hits"
BASIS_CACHE = "basis_cache"
REDELIVERIES = "redeliveries"


class RedisMetricsCollector:
    """A prometheus_client collector that reads the shared counters from Redis."""

    def __init__(self, store: JobStore, *, per_tenant: bool = False) -> None:
        self.store = store
        self.per_tenant = per_tenant

    def collect(self) -> Iterator[Metric]:
        s = self.store
        g = GaugeMetricFamily("lineup_jobs", "Jobs queued or running now.", labels=["state"])
        g.add_metric(["queued"], s.count_in_state("queued"))
        g.add_metric(["running"], s.count_in_state("running"))
        yield g

        d = GaugeMetricFamily("lineup_dispatch", "Fair scheduling per lane: jobs in flight, "
                              "given out and not started, the dispatch window.",
                              labels=["lane", "what"])
        for ln in ("spectral", "neural"):
            for what, n in s.dispatch_counts(ln).items():
                d.add_metric([ln, what], n)
        yield d

        c = CounterMetricFamily("lineup_jobs_created", "Jobs created.", labels=["kind"])
        for kind, n in sorted(s.counters("created").items()):
            c.add_metric([kind], n)
        yield c

        f = CounterMetricFamily(
            "lineup_jobs_finished", "Jobs finished, by final status.", labels=["kind", "status"]
        )
        for field, n in sorted(s.counters("finished").items()):
            kind, _, status = field.partition("|")
            f.add_metric([kind, status], n)
        yield f

        h = HistogramMetricFamily(
            "lineup_job_duration_seconds", "Job run time (start to finish).", labels=["kind"]
        )
        per_kind: dict[str, dict[str, float]] = defaultdict(dict)
        for field, n in s.counters("duration").items():
            kind, _, bound = field.partition("|")
            per_kind[kind][bound] = n
        for kind, d in sorted(per_kind.items()):
            # every bucket, empty ones too: Prometheus histograms are cumulative and
            # only the buckets a job fell into exist in Redis
            buckets = [(str(float(b)), d.get(str(b), 0.0)) for b in JobStore.DURATION_BUCKETS]
            h.add_metric(
                [kind], buckets + [("+Inf", d.get("+Inf", 0.0))], sum_value=d.get("sum", 0.0)
            )
        yield h

        ch = CounterMetricFamily(
            "lineup_cache_hits", "Requests answered from an earlier identical job.", labels=["kind"]
        )
        for kind, n in sorted(s.counters(CACHE_HITS).items()):
            ch.add_metric([kind], n)
        yield ch

        bc = CounterMetricFamily(
            "lineup_basis_cache", "Eigenbasis cache look-ups.", labels=["result"]
        )
        for result, n in sorted(s.counters(BASIS_CACHE).items()):
            bc.add_metric([result], n)
        yield bc

        rd = CounterMetricFamily(
            "lineup_job_redeliveries", "Job starts after the first one.", labels=["kind"]
        )
        for kind, n in sorted(s.counters(REDELIVERIES).items()):
            rd.add_metric([kind], n)
        yield rd
        if self.per_tenant:
            yield from self._tenants()

    def _tenants(self) -> Iterator[Metric]:
        s = self.store
        act = GaugeMetricFamily("lineup_tenant_active_jobs",
                                "A tenant's queued + running jobs.", labels=["tenant"])
        prefix = s.keys.active("")
        for raw in sorted(s.r.scan_iter(match=prefix + "*", count=1000)):
            key = raw.decode() if isinstance(raw, bytes) else str(raw)
            act.add_metric([key[len(prefix):]], s.r.zcard(key))
        yield act
        usage = s.storage_tenants()
        sb = GaugeMetricFamily("lineup_tenant_stored_bytes",
                               "Bytes a tenant's meshes are charged.", labels=["tenant"])
        sm = GaugeMetricFamily("lineup_tenant_meshes", "A tenant's stored meshes.",
                               labels=["tenant"])
        for tenant, (nbytes, meshes) in sorted(usage.items()):
            sb.add_metric([tenant], nbytes)
            sm.add_metric([tenant], meshes)
        yield sb
        yield sm


def render_metrics(store: JobStore, *, per_tenant: bool = False) -> tuple[bytes, str]:
    """The Prometheus text exposition of the shared metrics and its content type
    (``per_tenant``: the tenant-labelled families too)."""
    reg = CollectorRegistry(auto_describe=False)
    reg.register(RedisMetricsCollector(store, per_tenant=per_tenant))
    return generate_latest(reg), CONTENT_TYPE_LATEST
