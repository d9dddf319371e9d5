"""Bunches: after a quick job a worker claims several queued jobs in one transaction, solves them one after the
other in its solve process (sent in one message) and records them in one transaction. On SQLite and PostgreSQL:
the queue's bunch operations keep the fair order, each job's lease, attempt and cancel flag; real workers solve
each job of a bunch once, end a cancelled one cancelled, hand back the ones behind a slow job, and a worker killed
while it holds a bunch loses none of its jobs."""

from __future__ import annotations

import signal
import threading
import time

import pytest

from app import submission
from app.config import Settings
from app.store import counters
from app.store.models import JobStatus
from app.store.queue import Finish, NewJob, Queue
from app.worker import outcomes
from app.worker.child import NotStarted
from app.worker.outcomes import Action, Stop

from harness import MEDIUM_JOB, SMALL_JOB, WorkerProcess, wait_for
from queue_jobs import finished, submit

SUMMARY = {"name": "t", "frames": 4, "dofs": 1, "muscles": 1}
#: A worker that claims bunches of 4 and writes progress (reading the cancel flags of the jobs it holds) often.
BUNCHING = {"MRS_BUNCH_SIZE": "4", "MRS_PROGRESS_SECONDS": "0.05"}


def _batch(queue: Queue, owner: str, n: int) -> list[str]:
    _batch_row, rows = queue.enqueue_batch([NewJob({"i": i}, "static", {}, SUMMARY) for i in range(n)], owner=owner)
    return [row["id"] for row in rows]


def test_a_bunch_is_the_next_jobs_in_the_fair_order_each_with_its_own_lease(queue: Queue) -> None:
    batch = _batch(queue, "alice", 10)
    single = queue.enqueue({"single": True}, "static", {}, SUMMARY, owner="bob")["id"]
    claims = queue.claim_many("w", 60, 4)
    assert [c.id for c in claims] == [batch[0], single, batch[1], batch[2]]  # as four claim_next calls would
    rows = [queue.get(c.id) for c in claims]
    assert all(r["status"] == "running" and r["worker_id"] == "w" and r["attempts"] == 1 and r["lease_expires_at"]
               for r in rows)
    assert [c.id for c in queue.claim_many("w", 60, 100)] == batch[3:] and queue.claim_many("w", 60, 4) == []
    assert counters.read(queue.engine)[counters.CLAIMS][counters.labels_key()] == 11


def test_a_job_on_its_last_attempt_is_never_held_behind_another(queue: Queue) -> None:
    """A worker killed while holding a bunch costs each held job an attempt: a job with none to spare is claimed
    alone at the head of the queue, and skipped by the bunches claimed before it gets there."""
    first = queue.enqueue({"i": 0}, "static", {}, SUMMARY, max_attempts=3)["id"]
    once = queue.enqueue({"i": 1}, "static", {}, SUMMARY, max_attempts=1)["id"]
    later = [queue.enqueue({"i": i}, "static", {}, SUMMARY, max_attempts=3)["id"] for i in range(2, 4)]
    assert [c.id for c in queue.claim_many("w", 60, 4)] == [first, *later]
    assert [c.id for c in queue.claim_many("w", 60, 4)] == [once]
    assert queue.claim_many("w", 60, 4) == []


def test_concurrent_bunch_claimers_take_each_job_once(queue: Queue) -> None:
    ids = _batch(queue, "alice", 60)
    taken: dict[str, list[str]] = {"a": [], "b": [], "c": []}

    def claimer(worker: str) -> None:
        while claims := queue.claim_many(worker, 60, 4):
            taken[worker].extend(c.id for c in claims)

    threads = [threading.Thread(target=claimer, args=(worker,)) for worker in taken]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    claimed = [job_id for ids_of_one in taken.values() for job_id in ids_of_one]
    assert sorted(claimed) == sorted(ids)  # each once
    assert all(taken[w] == sorted(taken[w], key=ids.index) for w in taken)  # each claimer in the fair order


def test_touch_many_renews_each_lease_and_tells_cancelled_and_lost_jobs_apart(queue: Queue) -> None:
    ids = _batch(queue, "alice", 3)
    claims = queue.claim_many("w", 0.5, 3)
    assert queue.cancel(ids[1])[0] == "requested"
    assert queue.release(claims[2], "w")  # taken from w: its lease is lost
    flags = queue.touch_many(claims, "w", 60, (ids[0], {"iteration": 3}))
    assert flags == {ids[0]: False, ids[1]: True, ids[2]: None}
    assert queue.get(ids[0])["progress"] == {"iteration": 3} and queue.get(ids[1])["progress"] is None
    time.sleep(0.6)  # past the claim's lease, not the renewed one
    assert queue.requeue_expired() == {"cancelled": [], "failed": [], "requeued": []}


def test_finish_many_records_the_jobs_still_held_and_counts_their_solves(queue: Queue) -> None:
    ids = _batch(queue, "alice", 3)
    claims = queue.claim_many("w", 60, 3)
    assert queue.release(claims[1], "w")
    stats = {"total_seconds": 0.02, "iterations": 9}
    done = queue.finish_many([Finish(c, JobStatus.succeeded, {"stats": stats}, None, {"iteration": 9})
                              for c in claims], "w")
    assert done == [True, False, True]
    assert [queue.get(i)["status"] for i in ids] == ["succeeded", "queued", "succeeded"]
    assert queue.get(ids[0])["progress"] == {"iteration": 9}
    stored = counters.read(queue.engine)
    assert sum(stored["mrs_solve_iterations_count"].values()) == 2


def test_a_job_of_a_bunch_never_started_goes_back_unless_it_was_cancelled() -> None:
    assert outcomes.job_end(NotStarted(), None, None, "").action is Action.release
    assert outcomes.job_end(NotStarted(), Stop.handback, None, "").action is Action.release
    assert outcomes.job_end(NotStarted(), Stop.cancel, None, "") is outcomes.CANCELLED_BEFORE_START
    assert outcomes.job_end(NotStarted(), Stop.lost, None, "").action is Action.drop


def test_a_bunch_sent_while_the_one_before_steps_over_its_skipped_jobs_is_solved() -> None:
    """The worker sends the next bunch once every job of a bunch is answered, and a skipped job is answered before
    the solve process has stepped past it: the solve process keeps that bunch for its loop instead of reading it
    as a stop (it did, and then both waited on each other for ever)."""
    import multiprocessing
    import os

    from app.worker.child import _child

    job = (SMALL_JOB["problem"], "static", {}, None, "solve")
    ours, theirs = multiprocessing.get_context("spawn").Pipe()
    proc = multiprocessing.get_context("spawn").Process(target=_child, args=(theirs, os.getpid()), daemon=True)
    proc.start()
    try:
        # all three wait in the pipe while the process starts: it reads the stop and the next bunch in job 0's
        # iterations, answers job 1 skipped, and then steps over job 1
        ours.send(("bunch", 1, [job, job]))
        ours.send(("stop", 1, 1))
        ours.send(("bunch", 2, [job]))
        answers = []
        while len(answers) < 3:
            assert ours.poll(60), f"no answer after {answers}: the next bunch was lost"
            message = ours.recv()
            if message[0] != "iteration":
                answers.append(message[:2])
        assert sorted(answers) == [("result", 0), ("result", 0), ("skipped", 1)]
    finally:
        ours.close()
        proc.join(10)
        if proc.is_alive():
            proc.kill()


def _bunching(queue: Queue, proc: WorkerProcess) -> None:
    """Solve small jobs on ``proc`` until one was quick enough that it claims bunches (up to 20: on a loaded machine
    several in a row can take longer than QUICK_SECONDS)."""
    for _ in range(20):
        job_id = submit(queue, SMALL_JOB)
        wait_for(lambda: finished(queue, job_id), 60, 0.02, "a small job")  # noqa: B023 - called at once
        if "claims up to 4 job(s) at a time" in proc.log():
            return
    pytest.fail("no small job was quick enough to claim bunches")


def _finished(queue: Queue, job_id: str) -> dict:
    return wait_for(lambda: finished(queue, job_id), 120, 0.1, f"job {job_id}")


def _submit_together(queue: Queue, jobs: list[dict]) -> list[str]:
    """Queue ``jobs`` in one transaction (as a batch), so that one claim can take them all."""
    _batch_row, rows = submission.submit_batch(queue, Settings(), jobs)
    return [row["id"] for row in rows]


@pytest.mark.slow
def test_a_bunch_solves_each_job_once_ends_a_cancelled_one_and_hands_back_those_behind_a_slow_one(
        queue: Queue, worker) -> None:
    proc = worker(**BUNCHING)
    _bunching(queue, proc)
    slow, cancelled, *behind = _submit_together(queue, [MEDIUM_JOB, SMALL_JOB, SMALL_JOB, SMALL_JOB])
    wait_for(lambda: queue.get(cancelled)["status"] == "running", 60, 0.005, "the bunch's claim")
    assert queue.get(slow)["status"] == "running" and queue.cancel(cancelled)[0] == "requested"
    rows = {job_id: _finished(queue, job_id) for job_id in (slow, cancelled, *behind)}
    assert rows[cancelled]["status"] == "cancelled" and rows[cancelled]["error"] == "cancelled before the solve started"
    for job_id in (slow, *behind):
        assert rows[job_id]["status"] == "succeeded" and rows[job_id]["attempts"] == 1, rows[job_id]
    log = proc.log()
    assert "4 jobs sent to solve process" in log
    assert all(f"handed job {job_id} back to the queue" in log for job_id in behind)  # not kept behind the slow one
    assert all(log.count(f"job {job_id} succeeded") == 1 for job_id in (slow, *behind))


def test_a_bunch_of_imports_only_runs_them_one_at_a_time(queue: Queue, worker) -> None:
    """Imports in a bunch are not plain solves: they run one by one after the others, and with no other job in the
    bunch the worker goes straight to them (garbage files fail each import, the worker lives on)."""
    proc = worker(**BUNCHING)
    _bunching(queue, proc)
    garbage = {"model": ("m.osim", "not xml"), "ik": ("walk.mot", "x"), "id": ("walk.sto", "y")}
    jobs = [submission.checked_import(Settings(), garbage, {}, "static") for _ in range(3)]
    _batch_row, rows = queue.enqueue_batch(jobs)
    for row in rows:
        assert _finished(queue, row["id"])["status"] == "failed"
    assert proc.alive() and "Traceback" not in proc.log()


@pytest.mark.slow
def test_the_jobs_of_a_worker_killed_while_it_holds_a_bunch_come_back_and_are_solved_once(
        queue: Queue, workers) -> None:
    (killed,) = workers(1, **BUNCHING)
    _bunching(queue, killed)
    held = _submit_together(queue, [MEDIUM_JOB, SMALL_JOB, SMALL_JOB])
    wait_for(lambda: all(queue.get(job_id)["status"] == "running" for job_id in held), 60, 0.005, "the bunch")
    killed.send(signal.SIGKILL)
    killed.proc.wait(timeout=10)
    assert [queue.get(job_id)["status"] for job_id in held] == ["running"] * 3  # held by nobody now
    (second,) = workers(1, **BUNCHING)
    rows = [_finished(queue, job_id) for job_id in held]
    assert all(r["status"] == "succeeded" and r["attempts"] == 2 and str(second.pid) in r["worker_id"] for r in rows)
    assert all(second.log().count(f"job {job_id} succeeded") == 1 for job_id in held)
