"""Which of a set of jobs are still unfinished, in one query: what a long-polling ``GET /jobs/{id}?wait=`` asks
the database on behalf of every request waiting in an API process."""

from __future__ import annotations

from typing import Iterable

from sqlalchemy import Engine, bindparam, select

from .models import UNFINISHED, Job

_STILL_UNFINISHED = select(Job.id).where(Job.id.in_(bindparam("ids", expanding=True)), Job.status.in_(UNFINISHED))


def still_unfinished(engine: Engine, job_ids: Iterable[str]) -> set[str]:
    """The ids among ``job_ids`` whose job is queued or running (a finished or deleted job is not among them)."""
    ids = list(job_ids)
    if not ids:
        return set()
    with engine.connect() as conn:
        return set(conn.execute(_STILL_UNFINISHED, {"ids": ids}).scalars())
