"""Fair claiming on the real databases: owners (API keys) take turns, so a key's single job waits behind at most
one job of another key's 50-job batch; priorities go first; concurrent claimers still take each job once."""

from __future__ import annotations

import json

from sqlalchemy import select

from app.store.models import Job
from app.store.queue import NewJob, Queue

from queue_jobs import race_claimers

SUMMARY = {"name": "t", "frames": 4, "dofs": 1, "muscles": 1}


def _batch(queue: Queue, owner: str | None, n: int, priority: int = 0) -> list[str]:
    jobs = [NewJob({"i": i}, "static", {}, SUMMARY, name=f"trial-{i}") for i in range(n)]
    _batch_row, rows = queue.enqueue_batch(jobs, owner=owner, priority=priority, name="study")
    return [row["id"] for row in rows]


def _single(queue: Queue, owner: str | None, priority: int = 0) -> str:
    return queue.enqueue({"single": True}, "static", {}, SUMMARY, owner=owner, priority=priority)["id"]


def _claim(queue: Queue, n: int) -> list[str]:
    out = []
    for _ in range(n):
        claim = queue.claim_next("w", 60)
        assert claim is not None
        out.append(claim.id)
    return out


def test_a_single_job_waits_behind_at_most_one_job_of_another_keys_batch(queue: Queue) -> None:
    batch = _batch(queue, "alice", 50)
    assert _claim(queue, 3) == batch[:3]
    single = _single(queue, "bob")
    assert _claim(queue, 2) == [batch[3], single]  # one of alice's, then bob's, not the 46 left
    assert _claim(queue, 46) == batch[4:] and queue.claim_next("w", 60) is None


def test_a_single_job_submitted_with_the_batch_is_claimed_second(queue: Queue) -> None:
    batch = _batch(queue, "alice", 50)
    single = _single(queue, "bob")
    assert _claim(queue, 3) == [batch[0], single, batch[1]]


def test_two_keys_batches_are_claimed_alternately(queue: Queue) -> None:
    first = _batch(queue, "alice", 50)
    assert _claim(queue, 10) == first[:10]
    second = _batch(queue, "bob", 50)
    claimed = _claim(queue, 20)
    assert claimed == [job for pair in zip(first[10:20], second[:10]) for job in pair]
    third = _single(queue, "carol")  # a third key: behind one job of each of the other two
    assert _claim(queue, 3) == [first[20], second[10], third]


def test_a_keys_own_jobs_keep_their_order_and_owners_without_key_count_as_one(queue: Queue) -> None:
    own = [_single(queue, None) for _ in range(3)]
    other = _single(queue, "alice")
    assert _claim(queue, 4) == [own[0], other, own[1], own[2]]


def test_higher_priority_goes_first_and_a_batch_gives_its_priority_to_every_job(queue: Queue) -> None:
    background = _batch(queue, "alice", 5, priority=-1)
    normal = _single(queue, "alice")
    urgent = _batch(queue, "bob", 2, priority=3)
    assert _claim(queue, 3) == [*urgent, normal]
    assert _claim(queue, 5) == background
    rows = [queue.get(job_id) for job_id in background]
    assert {row["priority"] for row in rows} == {-1} and [row["name"] for row in rows] == [
        f"trial-{i}" for i in range(5)]


def test_a_released_job_keeps_its_turn(queue: Queue) -> None:
    batch = _batch(queue, "alice", 5)
    claim = queue.claim_next("w1", 60)
    single = _single(queue, "bob")
    assert queue.release(claim, "w1")
    assert _claim(queue, 3) == [batch[0], batch[1], single]


def test_concurrent_claimers_take_each_job_once_and_in_the_fair_order(queue: Queue, db_url: str) -> None:
    batch = _batch(queue, "alice", 50)
    singles = [_single(queue, "bob"), _single(queue, "carol")]
    results = race_claimers(db_url, 3)  # all claimers race from the same moment
    claimed = [job_id for part in results for job_id in part]
    assert sorted(claimed) == sorted(batch + singles)
    with queue.engine.connect() as conn:
        started = dict(conn.execute(select(Job.id, Job.started_at)).all())
        attempts = conn.execute(select(Job.attempts)).scalars().all()
    assert set(attempts) == {1}
    for single in singles:  # claimed in the first round: before all but the claimers' first few batch jobs
        before = sum(1 for job_id in batch if started[job_id] < started[single])
        assert before <= len(results), (single, before)


def test_migration_0007_keeps_the_queued_jobs_first_in_line_and_downgrades(blank_db_url: str) -> None:
    from sqlalchemy import text

    from app.store.db import make_engine
    from app.store.migrate import alembic_config, current_revision, upgrade
    from app.store.models import utcnow

    upgrade(blank_db_url, "0006")
    engine = make_engine(blank_db_url)
    try:
        with engine.begin() as conn:  # a job queued before batches existed
            conn.execute(text(
                "INSERT INTO jobs (id, kind, status, method, options, summary, problem, has_result, attempts, "
                "max_attempts, cancel_requested, created_at, owner, stored_bytes) VALUES ('old', 'solve', 'queued', "
                "'static', '{}', :summary, :problem, false, 0, 3, false, :now, 'alice', 0)"),
                {"summary": json.dumps(SUMMARY), "problem": b'j{"i":0}', "now": utcnow()})
        upgrade(blank_db_url)
        queue = Queue(engine)
        row = queue.get("old")
        assert (row["priority"], row["turn"], row["batch_id"], row["name"]) == (0, 0, None, None)
        batch = _batch(queue, "alice", 2)
        assert _claim(queue, 3) == ["old", *batch]
        from alembic import command

        command.downgrade(alembic_config(blank_db_url), "0006")
        assert current_revision(blank_db_url) == "0006"
    finally:
        engine.dispose()
