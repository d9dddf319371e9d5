"""The queue's SQL on the real databases: claims, leases, guarded transitions, sweeps, migrations."""

from __future__ import annotations

from datetime import timedelta

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import LargeBinary, event, insert, select, text, type_coerce, update
from sqlalchemy.exc import IntegrityError

from app.store import models as models_module
from app.store import queue as queue_module
from app.store.db import make_engine
from app.store.jsontype import CompressedJSON, encode
from app.store.migrate import current_revision, upgrade
from app.store.models import Base, Job, JobStatus, Maintenance, one_of, utcnow
from app.store.queue import Queue

from harness import wait_for
from queue_jobs import race_claimers

SUMMARY = {"name": "t", "frames": 4, "dofs": 1, "muscles": 1}


def _enqueue(queue: Queue, n: int = 1, **kwargs) -> list[str]:
    return [queue.enqueue({"i": i}, "static", {}, SUMMARY, **kwargs)["id"] for i in range(n)]


def test_models_and_migrations_agree(db_url: str) -> None:
    engine = make_engine(db_url)
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn, opts={"compare_type": True}), Base.metadata)
    engine.dispose()
    assert diff == []


def test_migration_0002_renames_formulation_to_method_and_keeps_the_jobs(blank_db_url: str) -> None:
    upgrade(blank_db_url, "0001")
    engine = make_engine(blank_db_url)
    try:
        now = utcnow()
        with engine.begin() as conn:  # a job as the 0001 schema stored it
            conn.execute(text(
                "INSERT INTO jobs (id, status, formulation, options, summary, problem, has_result, attempts, "
                "max_attempts, cancel_requested, created_at) VALUES ('old', 'queued', 'tendon-force-implicit', "
                "'{}', :summary, :problem, false, 0, 3, false, :now)"),
                {"summary": '{"name": "t", "frames": 4, "dofs": 1, "muscles": 1}',
                 "problem": encode({"time": [0.0, 0.1]}), "now": now})
        upgrade(blank_db_url)
        assert current_revision(blank_db_url) not in (None, "0001")  # 0002 and any later revision applied
        queue = Queue(engine)
        row = queue.get("old")
        assert row["method"] == "tendon-force-implicit" and row["status"] == "queued" and row["summary"] == SUMMARY
        assert row["owner"] is None and row["stored_bytes"] == 0  # 0003: submitted while the service was open
        claim = queue.claim_next("w1", 30)
        assert claim.id == "old" and claim.method == "tendon-force-implicit" and claim.problem == {"time": [0.0, 0.1]}
        with pytest.raises(IntegrityError):  # the status CHECK survived the rename
            with engine.begin() as conn:
                conn.execute(update(Job).where(Job.id == "old").values(status="exploded"))
    finally:
        engine.dispose()


def test_plain_postgresql_urls_use_the_installed_psycopg_driver() -> None:
    from app.store.db import normalize_url

    assert normalize_url("postgresql://u:p@h:5432/db") == "postgresql+psycopg://u:p@h:5432/db"
    assert normalize_url("postgres://u@h/db") == "postgresql+psycopg://u@h/db"
    assert normalize_url("sqlite:///./mrs.db") == "sqlite:///./mrs.db"


def test_json_blobs_are_compressed_when_large_and_round_trip() -> None:
    small, large = {"a": [1, 2]}, {"a": list(range(5000))}
    column = CompressedJSON()
    for value, tag in ((small, b"j"), (large, b"z")):
        blob = column.process_bind_param(value, None)
        assert blob[:1] == tag and column.process_result_value(blob, None) == value
    assert len(encode(large)) < len(encode(large, min_compress=10**9)) / 2
    assert CompressedJSON(parse=False).process_result_value(encode(large), None) == encode(large, 10**9)[1:]


def test_a_compressed_blob_is_a_zlib_stream_that_the_standard_zlib_module_reads() -> None:
    """ISA-L writes the blobs; the API sends their stream as HTTP's ``deflate`` coding, which any client's zlib
    inflates, and databases written by earlier versions (Python's zlib) stay readable."""
    import zlib

    value = {"rows": [[0.1 * i, float(i) ** 0.5] for i in range(5000)], "name": "trial"}
    blob = encode(value)
    assert blob[:1] == b"z" and zlib.decompress(blob[1:]) == encode(value, min_compress=10**9)[1:]
    assert zlib.decompressobj().decompress(blob[1:]) == encode(value, min_compress=10**9)[1:]  # as httpx inflates


def _stored_blob(queue: Queue, job_id: str) -> bytes:
    with queue.engine.connect() as conn:
        return bytes(conn.execute(select(type_coerce(Job.problem, LargeBinary)).where(Job.id == job_id)).scalar_one())


def test_a_result_with_its_arrays_kept_is_stored_as_the_same_json_as_with_nested_lists() -> None:
    """The worker stores ``to_dict(arrays=True)`` (orjson writes the arrays): byte for byte the JSON of the nested
    lists, NaN as null, on a result with gaps and a non-contiguous column."""
    import dataclasses

    import numpy as np

    from solver import api

    result = api.solve(api.example(n_frames=21, muscles=3), "static")
    forces = np.asfortranarray(result.tendon_forces)
    forces[3, 1] = np.nan
    result = dataclasses.replace(result, tendon_forces=forces, extra={"report": {"rows": [1.0, float("nan")]}})
    lists, arrays = result.to_dict(), result.to_dict(arrays=True)
    assert isinstance(arrays["tendon_forces"], np.ndarray) and lists["tendon_forces"][3][1] is None
    assert encode(arrays, min_compress=10**9) == encode(lists, min_compress=10**9)


def test_large_problem_is_stored_compressed(queue: Queue) -> None:
    problem = {"time": [float(i) for i in range(5000)]}
    job_id = queue.enqueue(problem, "static", {}, SUMMARY)["id"]
    assert _stored_blob(queue, job_id)[:1] == b"z"
    assert queue.claim_next("w1", 30).problem == problem


def test_the_compression_threshold_is_the_queues_setting(db_url: str) -> None:
    engine = make_engine(db_url)
    try:
        never = Queue(engine, compress_min_bytes=10**9)
        job_id = never.enqueue({"time": [float(i) for i in range(5000)]}, "static", {}, SUMMARY)["id"]
        assert _stored_blob(never, job_id)[:1] == b"j"
    finally:
        engine.dispose()


def test_blobs_written_by_earlier_versions_stay_readable(queue: Queue) -> None:
    """Plain and compressed blobs as the store wrote them before the column type existed."""
    import json
    import zlib

    problem = {"time": [0.0, 0.1]}
    result = {"objective": 1.5, "rows": list(range(3000))}
    plain = b"j" + json.dumps(problem, separators=(",", ":")).encode()
    compressed = b"z" + zlib.compress(json.dumps(result, separators=(",", ":")).encode(), 6)
    now = utcnow()
    with queue.engine.begin() as conn:
        conn.execute(insert(Job.__table__).values(
            id="old", status="succeeded", method="static", options={}, summary=SUMMARY,
            problem=type_coerce(plain, LargeBinary), result=type_coerce(compressed, LargeBinary), has_result=True,
            attempts=1, max_attempts=3, cancel_requested=False, created_at=now, finished_at=now))
        assert conn.execute(select(Job.problem).where(Job.id == "old")).scalar_one() == problem
    row, text_ = queue.result_json("old")
    assert row["status"] == "succeeded" and json.loads(text_) == result


def test_sqlite_runs_in_wal_mode_with_a_busy_timeout(queue: Queue) -> None:
    if queue.postgres:
        pytest.skip("SQLite only")
    with queue.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() >= 10_000


def test_status_column_accepts_exactly_the_job_statuses(queue: Queue) -> None:
    """The CHECK constraint is generated from JobStatus, and the migrated database enforces it."""
    assert one_of("status", JobStatus) == "status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')"
    job_id = _enqueue(queue)[0]
    for status in JobStatus:
        with queue.engine.begin() as conn:
            conn.execute(update(Job).where(Job.id == job_id).values(status=status))
    for status in ("exploded", "QUEUED", ""):
        with pytest.raises(IntegrityError):
            with queue.engine.begin() as conn:
                conn.execute(update(Job).where(Job.id == job_id).values(status=status))


def test_claim_takes_the_oldest_queued_job_and_sets_a_lease(queue: Queue) -> None:
    first, second = _enqueue(queue, 2)
    claim = queue.claim_next("w1", lease_seconds=30)
    assert claim is not None and claim.id == first and claim.attempt == 1 and claim.problem == {"i": 0}
    row = queue.get(first)
    assert row["status"] == "running" and row["worker_id"] == "w1" and row["attempts"] == 1
    assert row["lease_expires_at"] is not None and row["started_at"] is not None
    assert queue.claim_next("w2", 30).id == second
    assert queue.claim_next("w3", 30) is None


def test_finish_is_refused_to_a_worker_that_no_longer_holds_the_job(queue: Queue) -> None:
    _enqueue(queue)
    claim = queue.claim_next("w1", 30)
    assert not queue.finish(claim, "intruder", "succeeded", {"ok": 1}, None)
    assert queue.touch(claim, "intruder", 30) is None
    assert queue.finish(claim, "w1", "succeeded", {"ok": 1}, None)
    assert not queue.finish(claim, "w1", "failed", None, "again")  # not running any more
    row, text_ = queue.result_json(claim.id)
    assert row["status"] == "succeeded" and row["has_result"] and text_ == b'{"ok":1}'


def test_expired_lease_is_requeued_and_the_stale_worker_cannot_finish(queue: Queue) -> None:
    job_id = _enqueue(queue, max_attempts=2)[0]
    stale = queue.claim_next("w1", lease_seconds=0.01)
    swept = queue.requeue_expired(now=utcnow() + timedelta(seconds=1))
    assert swept["requeued"] == [job_id]
    row = queue.get(job_id)
    assert row["status"] == "queued" and row["worker_id"] is None and "lease expired" in row["error"]
    fresh = queue.claim_next("w2", lease_seconds=0.01)
    assert fresh.attempt == 2
    assert not queue.finish(stale, "w1", "succeeded", {}, None)
    swept = queue.requeue_expired(now=utcnow() + timedelta(seconds=1))
    assert swept["failed"] == [job_id]
    row = queue.get(job_id)
    assert row["status"] == "failed" and "2 attempts" in row["error"] and row["finished_at"] is not None


def test_heartbeat_keeps_the_lease_alive(queue: Queue) -> None:
    job_id = _enqueue(queue)[0]
    claim = queue.claim_next("w1", lease_seconds=0.01)
    assert queue.touch(claim, "w1", lease_seconds=60, progress={"iteration": 3, "objective": float("nan")}) is False
    assert queue.requeue_expired(now=utcnow() + timedelta(seconds=1))["requeued"] == []
    assert queue.get(job_id)["progress"] == {"iteration": 3, "objective": None}


def test_release_hands_the_job_back_without_using_an_attempt(queue: Queue) -> None:
    job_id = _enqueue(queue)[0]
    claim = queue.claim_next("w1", 30)
    assert queue.release(claim, "w1")
    row = queue.get(job_id)
    assert row["status"] == "queued" and row["attempts"] == 0 and row["worker_id"] is None


def test_cancel_is_immediate_when_queued_requested_when_running_refused_when_finished(queue: Queue) -> None:
    queued_id, running_id = _enqueue(queue, 2)
    claim = queue.claim_next("w1", 30)
    assert claim.id == queued_id
    other = _enqueue(queue)[0]  # queued behind the running one
    outcome, row = queue.cancel(other)
    assert outcome == "cancelled" and row["status"] == "cancelled" and row["finished_at"] is not None
    outcome, row = queue.cancel(queued_id)
    assert outcome == "requested" and row["status"] == "running" and row["cancel_requested"]
    assert queue.touch(claim, "w1", 30) is True  # the worker sees the request
    assert queue.finish(claim, "w1", "cancelled", {"partial": True}, "cancelled while running")
    assert queue.cancel(queued_id)[0] == "finished"
    assert queue.cancel("nope")[0] == "missing"
    assert queue.claim_next("w2", 30).id == running_id  # cancelled jobs are never claimed


def test_expired_lease_of_a_job_being_cancelled_ends_cancelled(queue: Queue) -> None:
    job_id = _enqueue(queue)[0]
    queue.claim_next("w1", lease_seconds=0.01)
    queue.cancel(job_id)
    assert queue.requeue_expired(now=utcnow() + timedelta(seconds=1))["cancelled"] == [job_id]
    assert queue.get(job_id)["status"] == "cancelled"


def test_a_crash_costs_an_attempt_requeues_the_job_while_attempts_remain_then_fails_it(queue: Queue) -> None:
    job_id = _enqueue(queue, max_attempts=2)[0]
    first = queue.claim_next("w1", 30)
    assert queue.crashed(first, "intruder", "the solve process exited with code 3") is None
    assert queue.crashed(first, "w1", "the solve process exited with code 3") is JobStatus.queued
    row = queue.get(job_id)
    assert row["status"] == "queued" and row["attempts"] == 1 and row["worker_id"] is None
    assert row["error"] == "the solve process exited with code 3; the job crashed on attempt 1 of 2 and was re-queued"
    assert row["finished_at"] is None and row["lease_expires_at"] is None
    assert queue.crashed(first, "w1", "again") is None  # not this worker's any more
    second = queue.claim_next("w2", 30)
    assert second.attempt == 2 and queue.touch(second, "w2", 30, progress={"iteration": 4}) is False
    assert queue.crashed(second, "w2", "the solve process exited with code 3") is JobStatus.failed
    row = queue.get(job_id)
    assert row["status"] == "failed" and row["attempts"] == 2 and row["worker_id"] == "w2"
    assert row["error"] == "the solve process exited with code 3; the job crashed on its last attempt (2 of 2)"
    assert row["finished_at"] is not None and row["progress"] == {"iteration": 4}  # where it crashed


def test_a_crash_of_a_job_being_cancelled_ends_it_cancelled(queue: Queue) -> None:
    job_id = _enqueue(queue)[0]
    claim = queue.claim_next("w1", 30)
    queue.cancel(job_id)
    assert queue.crashed(claim, "w1", "the solve process exited with code 3") is JobStatus.cancelled
    row = queue.get(job_id)
    assert row["status"] == "cancelled" and row["error"] == "cancelled (the solve process exited with code 3)"


def _db_time(queue: Queue):
    with queue.engine.connect() as conn:
        return conn.execute(select(queue.db_now())).scalar_one()


@pytest.mark.parametrize("skew", [timedelta(hours=1), -timedelta(hours=1)], ids=["ahead", "behind"])
def test_leases_heartbeats_and_the_sweep_go_by_the_database_clock_not_the_workers(
        queue: Queue, monkeypatch: pytest.MonkeyPatch, skew: timedelta) -> None:
    """A worker whose clock is an hour off neither expires a live lease nor keeps a dead one alive."""
    for module in (queue_module, models_module):
        monkeypatch.setattr(module, "utcnow", lambda: utcnow() + skew)
    live, dead = _enqueue(queue, 2)
    before = _db_time(queue)
    claim = queue.claim_next("w1", lease_seconds=30)
    assert queue.touch(claim, "w1", lease_seconds=30) is False
    after = _db_time(queue)
    row = queue.get(live)
    assert before <= row["heartbeat_at"] <= after  # the database's time, not the worker's
    assert before + timedelta(seconds=30) <= row["lease_expires_at"] <= after + timedelta(seconds=30)
    queue.claim_next("w2", lease_seconds=0.01)
    wait_for(lambda: _db_time(queue) > queue.get(dead)["lease_expires_at"], 5, 0.01, "the short lease to expire")
    assert queue.requeue_expired() == {"cancelled": [], "failed": [], "requeued": [dead]}
    queue.worker_seen("w1", "host", 1, live)
    assert [w["id"] for w in queue.recent_workers(10)] == ["w1"]


def test_retention_runs_at_most_once_a_minute_per_database(db_url: str) -> None:
    """Two workers' queues on one database: the first to ask runs the delete, the other skips it."""
    one, two = Queue(make_engine(db_url)), Queue(make_engine(db_url))
    old, recent = _enqueue(one, 2)
    for job_id in (old, recent):
        one.cancel(job_id)
    with one.engine.begin() as conn:
        conn.execute(update(Job).where(Job.id == old).values(finished_at=utcnow() - timedelta(days=31)))
    assert one.retention(days=30) == 1 and one.get(old) is None and one.get(recent) is not None
    assert two.retention(days=30) is None and one.retention(days=30) is None  # within the minute
    with one.engine.begin() as conn:  # a minute later
        conn.execute(update(Maintenance).values(last_run_at=utcnow() - timedelta(seconds=61)))
    assert two.retention(days=30) == 0 and one.retention(days=30) is None
    assert two.retention(days=1e-9, every_seconds=1e9) is None
    for queue in (one, two):
        queue.engine.dispose()


def test_the_retention_delete_searches_its_index(sqlite_url: str) -> None:
    queue = Queue(make_engine(sqlite_url))
    statements: list[tuple[str, tuple]] = []
    event.listen(queue.engine, "before_cursor_execute",
                 lambda _c, _cur, statement, parameters, _ctx, _many: statements.append((statement, parameters)))
    queue.retention(days=30)
    statement, parameters = statements[-1]
    assert statement.startswith("DELETE FROM jobs")
    with queue.engine.connect() as conn:
        plan = conn.exec_driver_sql("EXPLAIN QUERY PLAN " + statement, parameters).all()
    assert "INDEX ix_jobs_status_finished_at (status=? AND finished_at<?)" in " ".join(r[-1] for r in plan)
    queue.engine.dispose()


def test_delete_removes_only_finished_jobs(queue: Queue) -> None:
    done, waiting = _enqueue(queue, 2)
    claim = queue.claim_next("w1", 30)
    queue.finish(claim, "w1", "failed", None, "x")
    assert queue.delete(waiting) == "unfinished"
    assert queue.delete(done) == "deleted"
    assert queue.get(done) is None and queue.delete(done) == "missing"


def test_list_is_newest_first_with_status_filter_and_pages(queue: Queue) -> None:
    ids = _enqueue(queue, 5)
    queue.cancel(ids[1])
    rows, total = queue.list(limit=2, offset=0)
    assert total == 5 and [r["id"] for r in rows] == [ids[4], ids[3]]
    rows, total = queue.list(limit=2, offset=4)
    assert [r["id"] for r in rows] == [ids[0]]
    rows, total = queue.list(["cancelled"])
    assert total == 1 and rows[0]["id"] == ids[1]
    assert queue.counts() == {"queued": 4, "running": 0, "succeeded": 0, "failed": 0, "cancelled": 1}


def test_concurrent_claimers_take_each_job_exactly_once(queue: Queue, db_url: str) -> None:
    ids = set(_enqueue(queue, 150))
    results = race_claimers(db_url, 4)  # all claimers race from the same moment
    claimed = [job_id for part in results for job_id in part]
    assert len(claimed) == len(set(claimed)) == len(ids) and set(claimed) == ids
    with queue.engine.connect() as conn:
        attempts = conn.execute(select(Job.attempts, Job.status)).all()
    assert all(a == 1 and s == "succeeded" for a, s in attempts)
    assert sum(1 for part in results if part) >= 2  # the work was really shared


def test_postgres_claim_uses_skip_locked(queue: Queue) -> None:
    if not queue.postgres:
        pytest.skip("PostgreSQL only")
    first, second = _enqueue(queue, 2)
    # A claimer holding the oldest row locked must not block or steal from another claimer.
    with queue.engine.connect() as conn:
        with conn.begin():
            conn.execute(text("SELECT id FROM jobs WHERE id = :id FOR UPDATE"), {"id": first})
            claim = queue.claim_next("w2", 30)
            assert claim is not None and claim.id == second
