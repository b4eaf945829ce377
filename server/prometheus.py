"""Prometheus metrics of one app (a registry per app: no module-level state).

Scraped at ``/metrics``. Names:

- ``humantrack_messages_total{route, result}``: result stored | duplicate | rejected | test
- ``humantrack_samples_total{kind}``: phone samples, UWB fixes and ranges stored
- ``humantrack_samples_dropped_total{reason}``: nonfinite | outside_site | bad_range | unknown_anchor | late
- ``humantrack_ingest_latency_seconds{route}``: request received -> reply (includes the commit)
- ``humantrack_sample_to_pose_seconds``: a message's receipt -> the pose it completed leaves the tracker
- ``humantrack_tracker_lag_seconds{person}``, ``humantrack_data_age_seconds{person}``,
  ``humantrack_queue_depth{queue}``, ``humantrack_persons``: read from the runtime at scrape time
- ``process_resident_memory_bytes`` and friends (prometheus_client's process collector)
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Histogram, ProcessCollector, generate_latest
from prometheus_client.core import GaugeMetricFamily
from prometheus_client.registry import Collector

#: Histogram buckets (s) fine enough to read a p99 against the 100 ms / 300 ms targets.
LATENCY_BUCKETS = (
    0.002, 0.005, 0.01, 0.02, 0.03, 0.05, 0.075, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.75, 1.0, 2.0, 5.0,
)  # fmt: skip


class _Callback(Collector):
    """Gauges computed at scrape time by a callback returning ``{name: (help, labels, [(values, v)])}``."""

    def __init__(self, fn: Callable[[], dict[str, tuple[str, list[str], list[tuple[list[str], float]]]]]):
        self.fn = fn

    def collect(self) -> Iterable[Any]:
        for name, (help_, labels, samples) in self.fn().items():
            g = GaugeMetricFamily(name, help_, labels=labels)
            for values, v in samples:
                g.add_metric(values, v)
            yield g


class Metrics:
    """The app's metrics. ``add_gauges(fn)`` registers scrape-time gauges (the runtime does)."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        r = self.registry
        ProcessCollector(registry=r)
        self.messages = Counter("humantrack_messages", "ingest messages", ["route", "result"], registry=r)
        self.samples = Counter("humantrack_samples", "samples stored", ["kind"], registry=r)
        self.dropped = Counter("humantrack_samples_dropped", "samples dropped", ["reason"], registry=r)
        self.ingest_latency = Histogram(
            "humantrack_ingest_latency_seconds",
            "ingest reply time",
            ["route"],
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.pose_lag = Histogram(
            "humantrack_sample_to_pose_seconds",
            "receipt of a message to the pose it completed",
            buckets=LATENCY_BUCKETS,
            registry=r,
        )

    def add_gauges(
        self, fn: Callable[[], dict[str, tuple[str, list[str], list[tuple[list[str], float]]]]]
    ) -> None:
        self.registry.register(_Callback(fn))

    def drop(self, counts: dict[str, int]) -> None:
        for reason, n in counts.items():
            if n:
                self.dropped.labels(reason).inc(n)

    def render(self) -> bytes:
        return generate_latest(self.registry)
