"""Jobs put straight into a Queue as the API submits them, and their end read back: for tests with real workers."""

from __future__ import annotations

from typing import Any

from app import submission
from app.config import Settings
from app.store.models import FINISHED
from app.store.queue import Queue


def submit(queue: Queue, job: dict[str, Any], options: dict[str, Any] | None = None,
           max_attempts: int | None = None) -> str:
    """Validate, summarize and queue ``job`` (problem, method, options) as ``POST /jobs`` does; its id.

    ``options`` are merged over the job's own, for a variant such as a time limit."""
    merged = {**job["options"], **(options or {})}
    return submission.submit(queue, Settings(), job["problem"], job["method"], merged, max_attempts)["id"]


def finished(queue: Queue, job_id: str) -> dict[str, Any] | None:
    """The job's row once it has finished, else None (a ``wait_for`` predicate)."""
    row = queue.get(job_id)
    return row if row["status"] in FINISHED else None


def _claim_until_empty(url: str, worker: str, ready, go, out) -> None:  # noqa: ANN001 - multiprocessing primitives
    """A claimer process: connect, say ready, wait for ``go``, then claim and finish jobs until none is left; puts
    the ids it claimed, in order, on ``out``."""
    from app.store.db import make_engine

    engine = make_engine(url, pool_size=2)
    queue = Queue(engine)
    queue.counts()  # connected
    ready.put(worker)
    go.wait()
    claimed = []
    while (claim := queue.claim_next(worker, 60)) is not None:
        assert queue.finish(claim, worker, "succeeded", {"by": worker}, None)
        claimed.append(claim.id)
    engine.dispose()
    out.put(claimed)


def race_claimers(url: str, n: int) -> list[list[str]]:
    """Start ``n`` claimer processes on the database at ``url``, let them race from the same moment until the
    queue is empty, and return each one's claimed job ids in order (each process must exit cleanly)."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    ready, go, out = ctx.Queue(), ctx.Event(), ctx.Queue()
    procs = [ctx.Process(target=_claim_until_empty, args=(url, f"w{i}", ready, go, out)) for i in range(n)]
    for p in procs:
        p.start()
    for _ in procs:
        ready.get(timeout=60)
    go.set()
    results = [out.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(timeout=30)
        assert p.exitcode == 0
    return results
