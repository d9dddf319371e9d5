"""GET /metrics: the Prometheus text of jobs by status, queue depth, live workers, and the claims, retries, lease
expiries and solve histograms the queue counts in the database (on SQLite and PostgreSQL), parsed back with
prometheus-client's own parser."""

from __future__ import annotations

from datetime import timedelta

import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families

from app.config import Settings
from app.http.main import create_app
from app.store.models import JobStatus, utcnow


def _samples(text: str) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    return {(s.name, tuple(sorted(s.labels.items()))): s.value
            for family in text_string_to_metric_families(text) for s in family.samples}


def _enqueue(queue, method: str = "static", max_attempts: int = 3) -> str:  # noqa: ANN001
    return queue.enqueue({"p": 1}, method, {}, {"name": "x"}, max_attempts=max_attempts)["id"]


def test_metrics_count_jobs_claims_retries_expiries_and_solves(db_url: str) -> None:
    with TestClient(create_app(Settings(database_url=db_url))) as client:
        queue = client.app.state.queue
        empty = client.get("/metrics")
        assert empty.status_code == 200 and empty.headers["content-type"].startswith("text/plain; version=")
        before = _samples(empty.text)
        assert before[("mrs_claims_total", ())] == 0 and before[("mrs_queue_depth", (("priority", "0"),))] == 0

        solved, crashing, lost, waiting = (_enqueue(queue) for _ in range(4))
        claim = queue.claim_next("w1", 30)
        assert claim.id == solved
        stats = {"iterations": 12, "total_seconds": 0.7, "solve_seconds": 0.5}
        assert queue.finish(claim, "w1", JobStatus.succeeded, {"stats": stats}, None)
        crash = queue.claim_next("w1", 30)
        assert queue.crashed(crash, "w1", "killed by SIGKILL") == JobStatus.queued
        lease = queue.claim_next("w2", 0.01)  # the crashed job comes back first: it is the older one
        assert lease.id == crashing
        assert queue.requeue_expired(now=utcnow() + timedelta(seconds=1))["requeued"] == [crashing]
        queue.worker_seen("w1", "host", 1, None)

        got = _samples(client.get("/metrics").text)
        assert got[("mrs_jobs", (("status", "succeeded"),))] == 1
        assert got[("mrs_jobs", (("status", "queued"),))] == 3  # crashing, lost, waiting
        assert got[("mrs_queue_depth", (("priority", "0"),))] == 3
        queue.enqueue({"p": 1}, "static", {}, {"name": "urgent"}, priority=5)
        depth = _samples(client.get("/metrics").text)
        assert (depth[("mrs_queue_depth", (("priority", "0"),))], depth[("mrs_queue_depth", (("priority", "5"),))]) \
            == (3, 1)
        assert got[("mrs_workers_alive", ())] == 1
        assert got[("mrs_claims_total", ())] == 3
        assert got[("mrs_retries_total", (("cause", "crash"),))] == 1
        assert got[("mrs_retries_total", (("cause", "lease_expired"),))] == 1
        assert got[("mrs_lease_expiries_total", ())] == 1
        assert before[("mrs_retries_total", (("cause", "crash"),))] == 0
        static = (("method", "static"),)
        assert got[("mrs_solve_seconds_count", static)] == 1 and got[("mrs_solve_seconds_sum", static)] == 0.7
        assert got[("mrs_solve_seconds_bucket", (("le", "0.5"), *static))] == 0
        assert got[("mrs_solve_seconds_bucket", (("le", "1.0"), *static))] == 1
        assert got[("mrs_solve_seconds_bucket", (("le", "+Inf"), *static))] == 1
        assert got[("mrs_solve_iterations_bucket", (("le", "10.0"), *static))] == 0
        assert got[("mrs_solve_iterations_bucket", (("le", "20.0"), *static))] == 1
        assert got[("mrs_solve_iterations_sum", static)] == 12
        assert {lost, waiting} <= {r["id"] for r in queue.list([JobStatus.queued])[0]}


def test_metrics_are_open_like_health_when_keys_exist(sqlite_url: str) -> None:
    with TestClient(create_app(Settings(database_url=sqlite_url))) as client:
        client.app.state.keys.create("admin", admin=True)
        assert client.get("/jobs").status_code == 401
        assert client.get("/health").status_code == 200 and client.get("/metrics").status_code == 200


def test_metrics_answer_503_when_the_database_is_gone(sqlite_url: str, tmp_path) -> None:  # noqa: ANN001
    with TestClient(create_app(Settings(database_url=sqlite_url))) as client:
        client.app.state.queue.engine.dispose()
        broken = f"sqlite:///{tmp_path / 'missing' / 'nothing.db'}"
        from app.store.db import make_engine

        client.app.state.queue.engine = make_engine(broken)
        answer = client.get("/metrics")
        assert answer.status_code == 503 and "database unavailable" in answer.json()["detail"]


@pytest.mark.parametrize("value, bounds", [(0.05, 15), (4.0, 10), (1e6, 1)])
def test_a_histogram_observation_counts_in_every_bucket_at_or_above_it(value: float, bounds: int) -> None:
    """One observation writes its own bucket's row; the exposed cumulative buckets count it in every bucket at or
    above it, added to the cumulative rows an older database holds."""
    from app.store import counters

    increments = counters.observation(counters.SOLVE_SECONDS, value, {"method": "static"})
    assert sum(1 for (name, _), _v in increments.items() if name.endswith("_in_bucket")) == 1
    stored: dict[str, dict[str, float]] = {}
    for (name, labels), v in increments.items():
        stored.setdefault(name, {})[labels] = v
    buckets = counters.cumulative_buckets(counters.SOLVE_SECONDS, stored)["static"]
    assert sum(1 for _le, count in buckets if count == 1) == bounds and buckets[-1] == ("+Inf", 1.0)
    older = {"mrs_solve_seconds_bucket": {counters.labels_key({"method": "static", "le": le}): 2.0
                                          for le, _ in buckets}}
    both = counters.cumulative_buckets(counters.SOLVE_SECONDS, {**stored, **older})["static"]
    assert [count for _le, count in both] == [count + 2.0 for _le, count in buckets]
