"""Benchmark of the fair queue (prints figures; not collected by pytest).

    python tests/bench_fair_claim.py [--queued 1000] [--keys 10] [--postgres URL]

With ``--queued`` jobs queued by ``--keys`` keys (one batch each), the median time of one claim (the fair order's
``UPDATE ... RETURNING``), of one single job's submission (the turn look-ups and the insert) and of a batch's
insert per job; on a SQLite file, and on PostgreSQL when a URL is given (a fresh schema, dropped afterwards).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
import uuid
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sqlalchemy import create_engine, make_url, text  # noqa: E402

from app.store.db import make_engine  # noqa: E402
from app.store.migrate import upgrade  # noqa: E402
from app.store.queue import NewJob, Queue  # noqa: E402

SUMMARY = {"name": "t", "frames": 4, "dofs": 1, "muscles": 1}


def _median_ms(samples: list[float]) -> float:
    return 1000 * statistics.median(samples)


def run(url: str, queued: int, keys: int, label: str) -> None:
    upgrade(url)
    queue = Queue(make_engine(url))
    per_key = queued // keys
    started = time.perf_counter()
    for k in range(keys):
        queue.enqueue_batch([NewJob({"i": i}, "static", {}, SUMMARY) for i in range(per_key)], owner=f"key{k}")
    batch_per_job = (time.perf_counter() - started) / (per_key * keys)
    singles, claims = [], []
    for i in range(50):
        t0 = time.perf_counter()
        queue.enqueue({"single": i}, "static", {}, SUMMARY, owner=f"single{i % 5}")
        singles.append(time.perf_counter() - t0)
    for _ in range(200):
        t0 = time.perf_counter()
        claim = queue.claim_next("bench", 60)
        claims.append(time.perf_counter() - t0)
        assert claim is not None
    print(f"{label}: {per_key * keys} queued by {keys} keys: claim {_median_ms(claims):.2f} ms, single submission "
          f"{_median_ms(singles):.2f} ms, batch insert {1000 * batch_per_job:.2f} ms per job (medians)")
    queue.engine.dispose()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--queued", type=int, default=1000)
    parser.add_argument("--keys", type=int, default=10)
    parser.add_argument("--postgres", default=None, help="a PostgreSQL URL (e.g. $MRS_TEST_POSTGRES_URL)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        run(f"sqlite:///{Path(tmp) / 'bench.db'}", args.queued, args.keys, "SQLite")
    if args.postgres:
        schema = f"mrs_bench_{uuid.uuid4().hex[:12]}"
        admin = create_engine(args.postgres)
        with admin.begin() as conn:
            conn.execute(text(f'CREATE SCHEMA "{schema}"'))
        url = make_url(args.postgres).update_query_dict({"options": f"-csearch_path={schema}"})
        try:
            run(url.render_as_string(hide_password=False), args.queued, args.keys, "PostgreSQL")
        finally:
            with admin.begin() as conn:
                conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
            admin.dispose()


if __name__ == "__main__":
    main()
