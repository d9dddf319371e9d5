"""Each solve runs in a child process the worker stops at any moment: cancel, time limit and shutdown land
while IPOPT is still setting up a large problem (no iteration, no callback), and the memory limit fails
a job without killing the worker. Real `mrs worker` processes on SQLite."""

from __future__ import annotations

import signal
from functools import partial
from pathlib import Path

import pytest

from app.store.queue import Queue

from harness import SETUP_BOUND_JOB, SMALL_JOB, WorkerProcess, wait_for
from queue_jobs import finished, submit

pytestmark = pytest.mark.slow


@pytest.fixture
def db_url(sqlite_url: str) -> str:
    """SQLite only: what these tests check happens in the worker and its solve process, not in the database."""
    return sqlite_url


def _gone(pid: int) -> bool:
    """No such process, or a zombie (dead; reaping an orphan is init's business)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return True
    return "State:\tZ" in status


def _in_setup(queue: Queue, job_id: str, proc: WorkerProcess) -> int:
    pid = proc.solve_pid()
    wait_for(lambda: queue.get(job_id)["status"] == "running", 30, 0.05, "the claim")
    assert queue.get(job_id)["progress"] is None  # no IPOPT iteration yet
    return pid


def test_cancel_during_problem_setup_kills_the_solve(queue: Queue, worker) -> None:
    job_id = submit(queue, SETUP_BOUND_JOB)
    behind = submit(queue, SMALL_JOB)
    proc = worker()
    pid = _in_setup(queue, job_id, proc)
    assert queue.cancel(job_id)[0] == "requested"
    row = wait_for(lambda: finished(queue, job_id), 30, 0.05, "the cancellation")
    assert row["status"] == "cancelled" and row["error"] == "cancelled while running" and row["progress"] is None
    assert wait_for(lambda: _gone(pid), 10, 0.05, "the solve process to be gone")
    assert wait_for(lambda: finished(queue, behind), 60, 0.1)["status"] == "succeeded"  # the worker lives on
    assert proc.solve_pid(2) != pid  # a killed solve process is never reused


def test_a_solve_process_that_ended_normally_serves_the_next_jobs(queue: Queue, worker) -> None:
    """Reuse spares the next job the interpreter start and the solver import."""
    ids = [submit(queue, SMALL_JOB) for _ in range(3)]
    proc = worker()
    for job_id in ids:
        assert wait_for(partial(finished, queue, job_id), 60, 0.05)["status"] == "succeeded"
    pids = proc.solve_pids()
    assert len(pids) == 3 and len(set(pids)) == 1


def test_time_limit_during_problem_setup_fails_the_job(queue: Queue, worker) -> None:
    job_id = submit(queue, SETUP_BOUND_JOB, {"max_wall_time": 1.5})
    proc = worker()
    pid = proc.solve_pid()
    row = wait_for(lambda: finished(queue, job_id), 30, 0.05, "the time limit")
    assert row["status"] == "failed" and row["error"] == "time limit of 1.5 s exceeded" and row["attempts"] == 1
    assert row["progress"] is None and not row["has_result"]  # killed in set-up
    assert wait_for(lambda: _gone(pid), 10, 0.05, "the solve process to be gone")


def test_shutdown_during_problem_setup_hands_the_job_back_without_an_attempt(queue: Queue, worker) -> None:
    job_id = submit(queue, SETUP_BOUND_JOB)
    proc = worker(MRS_SHUTDOWN_GRACE_SECONDS="0")
    pid = _in_setup(queue, job_id, proc)
    assert proc.stop(signal.SIGTERM, timeout=30) == 0
    row = queue.get(job_id)
    assert row["status"] == "queued" and row["attempts"] == 0 and row["worker_id"] is None
    assert "handed job" in proc.log() and _gone(pid)


def test_a_sigkilled_worker_takes_its_solve_process_with_it(queue: Queue, worker) -> None:
    job_id = submit(queue, SETUP_BOUND_JOB)
    proc = worker()
    pid = _in_setup(queue, job_id, proc)
    proc.stop(signal.SIGKILL)
    assert wait_for(lambda: _gone(pid), 10, 0.05, "the orphaned solve process to die")


def test_memory_limit_fails_the_job_and_the_worker_lives_on(queue: Queue, worker) -> None:
    job_id = submit(queue, SETUP_BOUND_JOB)
    behind = submit(queue, SMALL_JOB)
    proc = worker(MRS_MAX_JOB_MEMORY="250MiB")
    row = wait_for(lambda: finished(queue, job_id), 120, 0.1, "the memory limit")
    assert row["status"] == "failed" and row["error"].startswith("memory limit of 250.0MiB exceeded"), row["error"]
    assert wait_for(lambda: finished(queue, behind), 60, 0.1) and proc.alive()  # the worker took the next job
