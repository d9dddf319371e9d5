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
