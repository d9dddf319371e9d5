"""Shared fixtures: real SQLite files in tmp_path and, when MRS_TEST_POSTGRES_URL is set, a fresh schema
of the real PostgreSQL server per test; both built by the Alembic migrations (``blank_db_url``: not yet).
On them, the queue and real `mrs worker` processes (``queue``, ``workers``, ``worker``): a module that overrides
``db_url`` runs these on its database alone."""

from __future__ import annotations

import os
import signal
import uuid
from pathlib import Path
from typing import Callable, Iterator

import pytest
from sqlalchemy import create_engine, make_url, text

from app.store.db import make_engine
from app.store.migrate import upgrade
from app.store.queue import Queue

from harness import WorkerProcess

POSTGRES_URL = os.environ.get("MRS_TEST_POSTGRES_URL")


def _blank_sqlite(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'mrs.db'}"


def _blank_postgres() -> Iterator[str]:
    """A URL whose connections use a new, empty schema (dropped afterwards)."""
    if not POSTGRES_URL:
        pytest.skip("MRS_TEST_POSTGRES_URL is not set (e.g. postgresql+psycopg://postgres@127.0.0.1:5432/test)")
    schema = f"mrs_test_{uuid.uuid4().hex[:12]}"
    admin = create_engine(POSTGRES_URL)
    with admin.begin() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    url = make_url(POSTGRES_URL).update_query_dict({"options": f"-csearch_path={schema}"})
    try:
        yield url.render_as_string(hide_password=False)
    finally:
        with admin.begin() as conn:
            conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


@pytest.fixture
def sqlite_url(tmp_path: Path) -> str:
    url = _blank_sqlite(tmp_path)
    upgrade(url)
    return url


@pytest.fixture
def postgres_url() -> Iterator[str]:
    for url in _blank_postgres():
        upgrade(url)
        yield url


@pytest.fixture(params=["sqlite", "postgres"])
def db_url(request: pytest.FixtureRequest) -> str:
    """Each test using this runs once on SQLite and once on PostgreSQL."""
    return request.getfixturevalue(f"{request.param}_url")


@pytest.fixture(params=["sqlite", "postgres"])
def blank_db_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """An empty database (no migration applied yet), once on SQLite and once on PostgreSQL."""
    if request.param == "sqlite":
        yield _blank_sqlite(tmp_path)
    else:
        yield from _blank_postgres()


@pytest.fixture
def queue(db_url: str) -> Iterator[Queue]:
    """The queue on ``db_url``, as the API and the workers use it."""
    engine = make_engine(db_url)
    yield Queue(engine)
    engine.dispose()


@pytest.fixture
def workers(db_url: str, tmp_path: Path) -> Iterator[Callable[..., list[WorkerProcess]]]:
    """Start workers on ``db_url`` with ``workers(n, **env)``; all are stopped at the end of the test."""
    started: list[WorkerProcess] = []

    def start(n: int = 1, **env: str) -> list[WorkerProcess]:
        new = [WorkerProcess(db_url, tmp_path / f"worker{len(started) + i}.log", env=env).start() for i in range(n)]
        started.extend(new)
        return new

    yield start
    for proc in started:
        proc.stop(signal.SIGKILL if proc.alive() else signal.SIGTERM, timeout=10)


@pytest.fixture
def worker(workers: Callable[..., list[WorkerProcess]]) -> Callable[..., WorkerProcess]:
    """Start one worker with ``worker(**env)`` (stopped at the end of the test, as ``workers`` does)."""
    return lambda **env: workers(1, **env)[0]
