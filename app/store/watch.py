"""Which of a set of jobs are still unfinished, in one query: what a long-polling ``GET /jobs/{id}?wait=`` asks
the database on behalf of every request waiting in an API process."""

from __future__ import annotations

import sqlite3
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


class ChangeProbe:
    """Whether the database may have changed since the last look, cheaply: on a SQLite file, ``PRAGMA data_version``
    on a connection of its own (another connection's commit changes it; a few microseconds, no table read), so that
    a long poll's tick queries the jobs only after some commit. On other databases (or if the probe fails) every
    look says it may have changed."""

    def __init__(self, engine: Engine) -> None:
        self._conn: sqlite3.Connection | None = None
        self._version: int | None = None
        database = engine.url.database
        if engine.dialect.name == "sqlite" and database and database != ":memory:" and "mode=memory" not in database:
            try:  # timeout 0: a locked file answers at once ("may have changed"), never blocks the caller
                self._conn = sqlite3.connect(database, timeout=0, check_same_thread=False,
                                             uri=database.startswith("file:"))
            except sqlite3.Error:
                self._conn = None

    @property
    def watching(self) -> bool:
        """Whether :meth:`changed` can say "unchanged" at all (a SQLite file it could open)."""
        return self._conn is not None

    def changed(self) -> bool:
        """True unless the database is known not to have changed since the previous call (the first call: True)."""
        if self._conn is None:
            return True
        try:
            version = self._conn.execute("PRAGMA data_version").fetchone()[0]
        except sqlite3.Error:
            return True
        if version == self._version:
            return False
        self._version = version
        return True

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None
