"""Benchmark of the workers' retention delete at many finished jobs (prints figures; not collected by pytest).

    python tests/bench_retention.py [--jobs 100000] [--calls 30]

On a SQLite file with ``--jobs`` finished jobs, none past retention (so each delete deletes nothing), the median
time of one delete without the (status, finished_at) index and with it (cutoff computed by the worker, as a bound
parameter, or by the database), and of a worker's retention call when another worker ran it within the minute
(then only the guarded UPDATE of the maintenance row runs).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from datetime import timedelta
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sqlalchemy import insert, text  # noqa: E402

from app.store.db import make_engine  # noqa: E402
from app.store.migrate import upgrade  # noqa: E402
from app.store.models import Job, JobStatus, utcnow  # noqa: E402
from app.store.queue import Queue  # noqa: E402

SUMMARY = {"name": "t", "frames": 4, "dofs": 1, "muscles": 1}


def _fill(queue: Queue, n: int) -> None:
    now = utcnow()
    finished = (JobStatus.succeeded, JobStatus.failed, JobStatus.cancelled)
    rows = [dict(id=f"{i:032x}", status=finished[i % 3], method="static", options={}, summary=SUMMARY,
                 problem={"i": i}, has_result=False, attempts=1, max_attempts=3, cancel_requested=False,
                 created_at=now - timedelta(seconds=n - i), finished_at=now - timedelta(seconds=n - i))
            for i in range(n)]
    with queue.engine.begin() as conn:
        for start in range(0, n, 10_000):
            conn.execute(insert(Job), rows[start:start + 10_000])


def _median_ms(action, calls: int) -> float:  # noqa: ANN001 - a no-argument callable
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        action()
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=100_000)
    parser.add_argument("--calls", type=int, default=30)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        url = f"sqlite:///{folder}/bench.db"
        upgrade(url)
        engine = make_engine(url, pool_size=1)
        queue = Queue(engine)
        _fill(queue, args.jobs)
        by_database = lambda: queue.delete_finished_before(queue.db_now(-30 * 86400.0))  # noqa: E731
        by_worker = lambda: queue.delete_finished_before(utcnow() - timedelta(days=30))  # noqa: E731
        with engine.begin() as conn:
            conn.execute(text("DROP INDEX ix_jobs_status_finished_at"))
        without = _median_ms(by_worker, args.calls), _median_ms(by_database, args.calls)
        with engine.begin() as conn:
            conn.execute(text("CREATE INDEX ix_jobs_status_finished_at ON jobs (status, finished_at)"))
        with_index = _median_ms(by_worker, args.calls), _median_ms(by_database, args.calls)
        assert queue.retention(30) == 0
        gated = _median_ms(lambda: queue.retention(30), args.calls)
        engine.dispose()
    print(f"{args.jobs} finished jobs on SQLite, none past retention; median of {args.calls} calls")
    print("  retention DELETE, cutoff by the worker's clock / by the database's:")
    print(f"    without the (status, finished_at) index: {without[0]:7.2f} ms / {without[1]:7.2f} ms")
    print(f"    with it:                                 {with_index[0]:7.2f} ms / {with_index[1]:7.2f} ms")
    print(f"  retention call within the minute of another run: {gated:7.2f} ms")


if __name__ == "__main__":
    main()
