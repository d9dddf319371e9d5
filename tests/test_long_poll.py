"""Long polling, ``GET /jobs/{id}?wait=S``, on SQLite and PostgreSQL: the answer comes as soon as the job finishes
(within the watcher's ticks, not at the end of the wait), after the wait with the current state when it does not,
404 when the job is deleted meanwhile, and 422 for a wait out of range. The Python client's ``wait`` uses it."""

from __future__ import annotations

import threading
import time
from typing import Iterator

import pytest
import sqlalchemy
from fastapi.testclient import TestClient

from app.client import Client
from app.config import Settings
from app.http.job_watch import MAX_WAIT_SECONDS
from app.http.main import create_app
from app.store.db import make_engine
from app.store.models import Job
from app.store.queue import Queue
from app.store.watch import ChangeProbe, still_unfinished
from solver import api

JOB = {"problem": api.example(n_frames=21, muscles=3), "method": "static"}


@pytest.fixture
def served(db_url: str) -> Iterator[tuple[TestClient, Queue]]:
    """The in-process API and a queue of its own on the same database (standing in for a worker)."""
    engine = make_engine(db_url, pool_size=2)
    with TestClient(create_app(Settings(database_url=db_url))) as client:
        yield client, Queue(engine)
    engine.dispose()


def _later(seconds: float, action) -> threading.Thread:  # noqa: ANN001 - a callable
    thread = threading.Thread(target=lambda: (time.sleep(seconds), action()), daemon=True)
    thread.start()
    return thread


def _finish_next(queue: Queue) -> None:
    claim = queue.claim_next("w", 60)
    assert claim is not None
    assert queue.finish(claim, "w", "succeeded", {"done": True}, None)


def test_a_long_poll_answers_when_the_job_finishes(served: tuple[TestClient, Queue]) -> None:
    client, queue = served
    job_id = client.post("/jobs", json=JOB).json()["id"]
    finisher = _later(0.5, lambda: _finish_next(queue))
    started = time.monotonic()
    answer = client.get(f"/jobs/{job_id}", params={"wait": 20})
    waited = time.monotonic() - started
    finisher.join()
    assert answer.status_code == 200 and answer.json()["status"] == "succeeded"
    assert 0.45 <= waited < 5.0, waited  # at the finish, not after the 20 s asked for


def test_a_long_poll_gives_the_current_state_after_the_wait(served: tuple[TestClient, Queue]) -> None:
    client, _queue = served
    job_id = client.post("/jobs", json=JOB).json()["id"]
    started = time.monotonic()
    answer = client.get(f"/jobs/{job_id}", params={"wait": 0.3})
    assert answer.json()["status"] == "queued" and time.monotonic() - started >= 0.3


def test_a_finished_job_answers_at_once(served: tuple[TestClient, Queue]) -> None:
    client, queue = served
    job_id = client.post("/jobs", json=JOB).json()["id"]
    _finish_next(queue)
    started = time.monotonic()
    assert client.get(f"/jobs/{job_id}", params={"wait": 20}).json()["status"] == "succeeded"
    assert time.monotonic() - started < 5.0


def test_a_job_deleted_during_the_wait_is_404(served: tuple[TestClient, Queue]) -> None:
    client, queue = served
    job_id = client.post("/jobs", json=JOB).json()["id"]

    def delete_row() -> None:  # at once, as an operator's DELETE would (a cancel first would wake the wait)
        with queue.engine.begin() as conn:
            conn.execute(sqlalchemy.delete(Job).where(Job.id == job_id))

    deleter = _later(0.3, delete_row)
    answer = client.get(f"/jobs/{job_id}", params={"wait": 20})
    deleter.join()
    assert answer.status_code == 404


def test_several_waiters_of_several_jobs_all_wake(served: tuple[TestClient, Queue]) -> None:
    client, queue = served
    ids = [client.post("/jobs", json=JOB).json()["id"] for _ in range(3)]
    answers: dict[str, str] = {}

    def wait(job_id: str) -> None:
        answers[job_id] = client.get(f"/jobs/{job_id}", params={"wait": 20}).json()["status"]

    waiters = [threading.Thread(target=wait, args=(i,)) for i in ids for _ in range(2)]
    for w in waiters:
        w.start()
    time.sleep(0.3)
    for _ in ids:
        _finish_next(queue)
    started = time.monotonic()
    for w in waiters:
        w.join(timeout=20)
    assert time.monotonic() - started < 5.0
    assert answers == {i: "succeeded" for i in ids}


@pytest.mark.parametrize("wait", [-1, MAX_WAIT_SECONDS + 1, "soon"])
def test_a_wait_out_of_range_is_refused_naming_it(served: tuple[TestClient, Queue], wait: object) -> None:
    client, _queue = served
    job_id = client.post("/jobs", json=JOB).json()["id"]
    answer = client.get(f"/jobs/{job_id}", params={"wait": wait})
    assert answer.status_code == 422 and answer.json()["detail"][0]["field"] == "wait"


def test_still_unfinished_names_only_queued_and_running_jobs(served: tuple[TestClient, Queue]) -> None:
    client, queue = served
    done, waiting = (client.post("/jobs", json=JOB).json()["id"] for _ in range(2))
    _finish_next(queue)  # the oldest: ``done``
    assert still_unfinished(queue.engine, [done, waiting, "0" * 32]) == {waiting}
    assert still_unfinished(queue.engine, []) == set()


def test_the_client_wait_returns_at_the_finish_not_at_its_next_poll(served: tuple[TestClient, Queue]) -> None:
    test_client, queue = served
    client = Client(str(test_client.base_url), transport=test_client._transport)
    job = client.submit(JOB["problem"])
    seen: list[str] = []
    _later(0.4, lambda: _finish_next(queue))
    started = time.monotonic()
    final = client.wait(job, poll=10, progress=lambda state: seen.append(state.status))
    assert final.status == "succeeded" and time.monotonic() - started < 5.0
    assert seen[-1] == "succeeded"


def test_the_service_caps_the_wait(db_url: str) -> None:
    with TestClient(create_app(Settings(database_url=db_url, max_wait_seconds=0.1))) as client:
        job_id = client.post("/jobs", json=JOB).json()["id"]
        started = time.monotonic()
        assert client.get(f"/jobs/{job_id}", params={"wait": 20}).json()["status"] == "queued"
        assert time.monotonic() - started < 5.0


def test_the_change_probe_tells_a_sqlite_file_changed_only_after_another_connections_commit(tmp_path) -> None:
    """What lets a long poll's tick skip its query: PRAGMA data_version moves on a commit of the engine's
    connections (a job finished by a worker, a row deleted by another request), not on reads."""
    engine = make_engine(f"sqlite:///{tmp_path / 'probe.db'}")
    with engine.begin() as conn:
        conn.execute(sqlalchemy.text("CREATE TABLE t (x INTEGER)"))
    probe = ChangeProbe(engine)
    assert probe.changed() and not probe.changed()  # the first look, then nothing new
    with engine.connect() as conn:
        conn.execute(sqlalchemy.text("SELECT * FROM t")).all()
    assert not probe.changed()
    with engine.begin() as conn:
        conn.execute(sqlalchemy.text("INSERT INTO t VALUES (1)"))
    assert probe.changed() and not probe.changed()
    probe.close()
    assert probe.changed()  # closed: it can no longer tell, so it says it may have
    memory = ChangeProbe(sqlalchemy.create_engine("sqlite://"))
    assert memory.changed() and memory.changed()
