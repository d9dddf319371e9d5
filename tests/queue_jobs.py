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


def claim_until_empty(url: str, worker: str, ready, go, out) -> None:  # noqa: ANN001 - multiprocessing primitives
    """A claimer process: connect, say ready, wait for ``go``, then claim and finish jobs until none is left; puts
    the ids it claimed, in order, on ``out`` (for the tests of concurrent claiming)."""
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
