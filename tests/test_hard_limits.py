"""Each solve runs in a child process the worker stops at any moment: cancel, time limit and shutdown land
while IPOPT is still setting up a large problem (no iteration, no callback), and the memory limit fails
a job without killing the worker. Real `mrs worker` processes on SQLite."""

from __future__ import annotations

import re
import signal
from functools import partial
from pathlib import Path

import pytest

from app import submission
from app.config import Settings
from app.store.db import make_engine
from app.store.models import FINISHED
from app.store.queue import Queue
from solver import api

from harness import WorkerProcess, wait_for

pytestmark = pytest.mark.slow

#: IPOPT's set-up alone takes over a minute on 2 cores (2026-12): any stop observed is a kill in set-up.
SETUP_BOUND = api.example(n_frames=401, muscles=6)
SETUP_OPTIONS = {"mesh_intervals": 5000, "transcription": "hermite-simpson"}
SMALL = api.example(n_frames=21, muscles=3)


@pytest.fixture
def queue(sqlite_url: str) -> Queue:
    engine = make_engine(sqlite_url)
    yield Queue(engine)
    engine.dispose()


@pytest.fixture
def worker(sqlite_url: str, tmp_path: Path):
    started: list[WorkerProcess] = []

    def start(**env: str) -> WorkerProcess:
        proc = WorkerProcess(sqlite_url, tmp_path / f"worker{len(started)}.log", env=env).start()
        started.append(proc)
        return proc

    yield start
    for proc in started:
        proc.stop(signal.SIGKILL if proc.alive() else signal.SIGTERM, timeout=10)


def _submit(queue: Queue, problem: dict, method: str, options: dict) -> str:
    return submission.submit(queue, Settings(), problem, method, options)["id"]


def _finished(queue: Queue, job_id: str):
    row = queue.get(job_id)
    return row if row["status"] in FINISHED else None


def _solve_pid(proc: WorkerProcess) -> int:
    """The pid of the solve process the worker sent its last job to (from its log)."""
    found = wait_for(lambda: re.findall(r"job sent to solve process (\d+)", proc.log()), 60, 0.05, "the solve process")
    return int(found[-1])


def _gone(pid: int) -> bool:
    """No such process, or a zombie (dead; reaping an orphan is init's business)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return True
    return "State:\tZ" in status


def _in_setup(queue: Queue, job_id: str, proc: WorkerProcess) -> int:
    pid = _solve_pid(proc)
    wait_for(lambda: queue.get(job_id)["status"] == "running", 30, 0.05, "the claim")
    assert queue.get(job_id)["progress"] is None  # no IPOPT iteration yet
    return pid


def test_cancel_during_problem_setup_kills_the_solve(queue: Queue, worker) -> None:
    job_id = _submit(queue, SETUP_BOUND, "fiber-length-implicit", SETUP_OPTIONS)
    behind = _submit(queue, SMALL, "static", {})
    proc = worker()
    pid = _in_setup(queue, job_id, proc)
    assert queue.cancel(job_id)[0] == "requested"
    row = wait_for(lambda: _finished(queue, job_id), 30, 0.05, "the cancellation")
    assert row["status"] == "cancelled" and row["error"] == "cancelled while running" and row["progress"] is None
    assert wait_for(lambda: _gone(pid), 10, 0.05, "the solve process to be gone")
    assert wait_for(lambda: _finished(queue, behind), 60, 0.1)["status"] == "succeeded"  # the worker lives on
    assert _solve_pid(proc) != pid  # a killed solve process is never reused


def test_a_solve_process_that_ended_normally_serves_the_next_jobs(queue: Queue, worker) -> None:
    """Reuse spares the next job the interpreter start and solver import (about 0.5 s)."""
    ids = [_submit(queue, SMALL, "static", {}) for _ in range(3)]
    proc = worker()
    for job_id in ids:
        assert wait_for(partial(_finished, queue, job_id), 60, 0.05)["status"] == "succeeded"
    pids = re.findall(r"job sent to solve process (\d+)", proc.log())
    assert len(pids) == 3 and len(set(pids)) == 1


def test_time_limit_during_problem_setup_fails_the_job(queue: Queue, worker) -> None:
    job_id = _submit(queue, SETUP_BOUND, "fiber-length-implicit", {**SETUP_OPTIONS, "max_wall_time": 1.5})
    proc = worker()
    pid = _solve_pid(proc)
    row = wait_for(lambda: _finished(queue, job_id), 30, 0.05, "the time limit")
    assert row["status"] == "failed" and row["error"] == "time limit of 1.5 s exceeded" and row["attempts"] == 1
    assert row["progress"] is None and not row["has_result"]  # killed in set-up
    assert wait_for(lambda: _gone(pid), 10, 0.05, "the solve process to be gone")


def test_shutdown_during_problem_setup_hands_the_job_back_without_an_attempt(queue: Queue, worker) -> None:
    job_id = _submit(queue, SETUP_BOUND, "fiber-length-implicit", SETUP_OPTIONS)
    proc = worker(MRS_SHUTDOWN_GRACE_SECONDS="0")
    pid = _in_setup(queue, job_id, proc)
    assert proc.stop(signal.SIGTERM, timeout=30) == 0
    row = queue.get(job_id)
    assert row["status"] == "queued" and row["attempts"] == 0 and row["worker_id"] is None
    assert "handed job" in proc.log() and _gone(pid)


def test_a_sigkilled_worker_takes_its_solve_process_with_it(queue: Queue, worker) -> None:
    job_id = _submit(queue, SETUP_BOUND, "fiber-length-implicit", SETUP_OPTIONS)
    proc = worker()
    pid = _in_setup(queue, job_id, proc)
    proc.stop(signal.SIGKILL)
    assert wait_for(lambda: _gone(pid), 10, 0.05, "the orphaned solve process to die")


def test_memory_limit_fails_the_job_and_the_worker_lives_on(queue: Queue, worker) -> None:
    job_id = _submit(queue, SETUP_BOUND, "fiber-length-implicit", SETUP_OPTIONS)
    behind = _submit(queue, SMALL, "static", {})
    proc = worker(MRS_MAX_JOB_MEMORY="250MiB")
    row = wait_for(lambda: _finished(queue, job_id), 120, 0.1, "the memory limit")
    assert row["status"] == "failed" and row["error"].startswith("memory limit of 250.0MiB exceeded"), row["error"]
    assert wait_for(lambda: _finished(queue, behind), 60, 0.1) and proc.alive()  # the worker took the next job
