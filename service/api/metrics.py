"""Prometheus exposition of the job store's state, computed at scrape time."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.core import GaugeMetricFamily, HistogramMetricFamily

BUCKETS = (1, 2, 5, 10, 20, 30, 60, 120, 300, 600, 1800)


class _Collector:
    def __init__(self, store):
        self.store = store

    def collect(self):
        counts = self.store.counts()
        g = GaugeMetricFamily("hbim_jobs", "Jobs by status", labels=["status"])
        for status, n in counts.items():
            g.add_metric([status], n)
        yield g
        yield GaugeMetricFamily("hbim_queue_depth", "Jobs waiting for a worker", value=counts["queued"])
        durs = self.store.durations()
        buckets = [(str(b), sum(d <= b for d in durs)) for b in BUCKETS] + [("+Inf", len(durs))]
        yield HistogramMetricFamily(
            "hbim_job_duration_seconds", "Run time of succeeded jobs", buckets=buckets, sum_value=float(sum(durs))
        )


def render(store) -> str:
    reg = CollectorRegistry()
    reg.register(_Collector(store))
    return generate_latest(reg).decode()
