"""The Prometheus text of ``GET /metrics``: read from the database at each scrape, so that it is the same from
every API process and counts what every worker did (the counts are kept in the ``counters`` table)."""

from __future__ import annotations

import json
from typing import Any, Iterator

from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, HistogramMetricFamily, Metric

from ..store import counters
from ..store.models import JobStatus

#: The causes of a retry (always exposed, 0 until one happens, so that rate() works from the start).
RETRY_CAUSES = ("crash", "lease_expired")
COUNTER_HELP = {
    counters.CLAIMS: ("Jobs claimed by a worker (each attempt once).", ()),
    counters.RETRIES: ("Jobs re-queued for another attempt, by cause (crash of the solve process, lease expired).",
                       ("cause",)),
    counters.LEASE_EXPIRIES: ("Running jobs whose worker's lease expired (swept to queued, failed or cancelled).",
                              ()),
}
HISTOGRAM_HELP = {
    counters.SOLVE_SECONDS: "Seconds a finished job's solve took (the result's stats.total_seconds), by method.",
    counters.ITERATIONS: "IPOPT iterations of a finished job's solve, by method.",
}


class Snapshot:
    """A collector of one reading of the database (counts by status, live workers, the counters table)."""

    def __init__(self, jobs: dict[str, int], queued: dict[int, int], workers_alive: int,
                 stored: dict[str, dict[str, float]]) -> None:
        self.jobs, self.queued, self.workers_alive, self.stored = jobs, queued, workers_alive, stored

    def collect(self) -> Iterator[Metric]:
        jobs = GaugeMetricFamily("mrs_jobs", "Jobs in the database by status.", labels=["status"])
        for status in JobStatus:
            jobs.add_metric([status.value], self.jobs.get(status.value, 0))
        yield jobs
        depth = GaugeMetricFamily("mrs_queue_depth", "Queued jobs by priority.", labels=["priority"])
        for priority, n in sorted(self.queued.items()):
            depth.add_metric([str(priority)], n)
        yield depth
        yield GaugeMetricFamily("mrs_workers_alive", "Workers that beat within the last three heartbeats.",
                                value=self.workers_alive)
        for name, (text, label_names) in COUNTER_HELP.items():
            family = CounterMetricFamily(name, text, labels=list(label_names))
            rows = self.stored.get(name, {})
            if not label_names:
                family.add_metric([], sum(rows.values()))
            else:
                values = {(label_names[0], cause): 0.0 for cause in RETRY_CAUSES}
                for key, value in rows.items():
                    values[(label_names[0], json.loads(key).get(label_names[0], ""))] = value
                for (_, cause), value in sorted(values.items()):
                    family.add_metric([cause], value)
            yield family
        for name, text in HISTOGRAM_HELP.items():
            yield _histogram(name, text, self.stored)


def _histogram(name: str, text: str, stored: dict[str, dict[str, float]]) -> HistogramMetricFamily:
    family = HistogramMetricFamily(name, text, labels=["method"])
    sums = {json.loads(k)["method"]: v for k, v in stored.get(f"{name}_sum", {}).items()}
    for method, cumulative in counters.cumulative_buckets(name, stored).items():
        family.add_metric([method], cumulative, sum_value=sums.get(method, 0.0))
    return family


def exposition(jobs: dict[str, int], queued: dict[int, int], workers_alive: int, stored: dict[str, Any]) -> bytes:
    """The Prometheus text format of one reading."""
    registry = CollectorRegistry(auto_describe=False)
    registry.register(Snapshot(jobs, queued, workers_alive, stored))
    return generate_latest(registry)
