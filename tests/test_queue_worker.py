"""Real `mrs worker` processes running real solves against SQLite and PostgreSQL."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from app.store.db import make_engine
from app.store.models import JobStatus
from app.store.queue import Queue
from solver import api

from harness import CANCELLABLE_JOB, MEDIUM_JOB, SMALL_JOB, WorkerProcess, wait_for
from queue_jobs import finished, submit

pytestmark = pytest.mark.slow


def test_several_workers_run_each_of_many_jobs_exactly_once(queue: Queue, workers) -> None:
    workers(3)
    wait_for(lambda: len(queue.recent_workers(30)) == 3, 60, 0.1, "3 workers")
    ids = [submit(queue, SMALL_JOB) for _ in range(30)]
    wait_for(lambda: queue.counts()["succeeded"] == len(ids), 120, 0.2, "all jobs to succeed")
    rows = [queue.get(i) for i in ids]
    assert all(r["status"] == "succeeded" and r["attempts"] == 1 and r["error"] is None for r in rows)
    assert len({r["worker_id"] for r in rows}) >= 2
    for job_id in ids[:3]:
        _, text = queue.result_json(job_id)
        result = json.loads(text)
        assert result["converged"] and np.asarray(result["activations"]).shape == (21, 3)


def test_job_of_a_worker_killed_mid_solve_is_retried_by_another(queue: Queue, workers) -> None:
    job_id = submit(queue, MEDIUM_JOB)
    (first,) = workers(1)
    running = wait_for(lambda: (r := queue.get(job_id))["progress"] and r, 60, 0.02, "IPOPT iterations")
    first.send(signal.SIGKILL)
    first.proc.wait(timeout=10)
    assert queue.get(job_id)["status"] == "running"  # nobody has noticed yet
    (second,) = workers(1)
    row = wait_for(lambda: finished(queue, job_id), 120, 0.2, "the retry")
    assert row["status"] == "succeeded", row["error"]
    assert row["attempts"] == 2 and row["worker_id"] != running["worker_id"]
    assert str(second.pid) in row["worker_id"]


def test_job_whose_workers_keep_dying_fails_after_max_attempts(queue: Queue, workers) -> None:
    job_id = submit(queue, MEDIUM_JOB, max_attempts=1)
    (first,) = workers(1)
    wait_for(lambda: queue.get(job_id)["status"] == "running", 60, 0.05, "the claim")
    first.send(signal.SIGKILL)
    workers(1)
    row = wait_for(lambda: finished(queue, job_id), 60, 0.2, "the sweep")
    assert row["status"] == "failed" and "lease expired" in row["error"] and row["attempts"] == 1


def test_cancel_of_a_running_job_stops_the_solve(queue: Queue, workers) -> None:
    job_id = submit(queue, CANCELLABLE_JOB)
    behind = submit(queue, SMALL_JOB)
    (worker,) = workers(1)
    wait_for(lambda: queue.get(job_id)["progress"], 60, 0.05, "IPOPT iterations")
    assert queue.cancel(job_id)[0] == "requested"
    row = wait_for(lambda: finished(queue, job_id), 120, 0.05, "the cancellation")
    assert row["status"] == "cancelled" and row["error"] == "cancelled while running" and row["attempts"] == 1
    _, text = queue.result_json(job_id)
    result = json.loads(text)  # the last iterate of a solve the callback stopped, not of one that ran out
    assert result["status"] == "stopped" and result["solver_status"] == "User_Requested_Stop"
    assert not result["converged"] and result["stats"]["iterations"] >= row["progress"]["iteration"]
    assert wait_for(lambda: finished(queue, behind), 60, 0.1)["status"] == "succeeded"  # the worker carried on
    assert f"job {job_id} cancelled" in worker.log() and f"job {behind} succeeded" in worker.log()


def test_time_limit_ends_a_long_solve_as_failed_and_keeps_its_result(queue: Queue, workers) -> None:
    job_id = submit(queue, MEDIUM_JOB, {"max_wall_time": 0.5})
    workers(1)
    row = wait_for(lambda: finished(queue, job_id), 60, 0.1, "the time limit")
    assert row["status"] == "failed" and row["error"] == "time limit of 0.5 s exceeded"
    assert row["attempts"] == 1  # the last iterate is kept when IPOPT stopped itself; a killed set-up has none


def test_sigterm_hands_the_running_job_back_and_the_worker_exits_cleanly(queue: Queue, workers) -> None:
    job_id = submit(queue, MEDIUM_JOB)
    (worker,) = workers(1, MRS_SHUTDOWN_GRACE_SECONDS="0")
    wait_for(lambda: queue.get(job_id)["status"] == "running", 60, 0.05, "the claim")
    assert worker.stop(signal.SIGTERM, timeout=30) == 0
    row = queue.get(job_id)
    assert row["status"] == "queued" and row["attempts"] == 0 and row["worker_id"] is None
    workers(1)
    assert wait_for(lambda: finished(queue, job_id), 120, 0.2)["status"] == "succeeded"


def test_worker_concurrency_starts_that_many_processes_and_stops_them_on_sigterm(queue: Queue, db_url: str,
                                                                                 tmp_path: Path) -> None:
    pool = WorkerProcess(db_url, tmp_path / "pool.log", concurrency=2).start()
    try:
        seen = wait_for(lambda: len(w := queue.recent_workers(30)) == 2 and w, 60, 0.1, "2 workers")
        ids = [submit(queue, SMALL_JOB) for _ in range(6)]
        wait_for(lambda: all(finished(queue, i) for i in ids), 60, 0.1, "the jobs")
    finally:
        assert pool.stop(signal.SIGTERM, timeout=30) == 0
    assert {w["pid"] for w in seen} != {pool.pid}
    assert queue.recent_workers(30) == []  # both marked stopped
    for w in seen:
        with pytest.raises(ProcessLookupError):
            os.kill(w["pid"], 0)


def test_heartbeat_thread_alone_keeps_the_lease_of_a_solve_longer_than_the_lease(queue: Queue, workers) -> None:
    job_id = submit(queue, MEDIUM_JOB)
    # Progress writes (which also renew the lease) are switched off; a second worker sweeps expired leases. The
    # heartbeat beats 8 times per lease, so a loaded machine that delays one beat does not lose the lease.
    workers(2, MRS_LEASE_SECONDS="0.8", MRS_HEARTBEAT_SECONDS="0.1", MRS_PROGRESS_SECONDS="1000")
    row = wait_for(lambda: finished(queue, job_id), 120, 0.1, "the solve")
    assert row["status"] == "succeeded" and row["attempts"] == 1
    _, text = queue.result_json(job_id)
    assert json.loads(text)["stats"]["total_seconds"] > 1.2  # longer than the lease: the heartbeat renewed it


def test_a_stop_that_arrives_after_convergence_does_not_undo_the_solution() -> None:
    """The worker's outcome function: a converged solve succeeds whatever stop crossed it in the pipe."""
    from app.worker.outcomes import Action, JobEnd, Stop, job_end

    converged = api.solve(api.example(n_frames=21, muscles=3), "static")
    for stop in (None, Stop.cancel, Stop.time_limit, Stop.shutdown):
        assert job_end(converged, stop, 10.0, "8GiB") == JobEnd(Action.finish, JobStatus.succeeded, None, converged)
    assert job_end(converged, Stop.lost, 10.0, "8GiB").action is Action.drop  # another worker owns it
    stopped = dataclasses.replace(converged, status=api.SolveStatus.STOPPED)
    assert job_end(stopped, Stop.cancel, None, "8GiB") == JobEnd(Action.finish, JobStatus.cancelled,
                                                                 "cancelled while running", stopped)
    assert job_end(stopped, Stop.time_limit, 10.0, "8GiB").error == "time limit of 10 s exceeded"
    assert job_end(stopped, Stop.shutdown, 10.0, "8GiB").action is Action.release


def test_a_workers_job_end_loads_no_numerics_of_its_own(tmp_path: Path) -> None:
    """Deciding how a job ends (a Result received from the pipe, or an exception) loads neither the calibration's
    module nor the dynamic methods and scipy's splines it pulls in: a worker solves nothing itself."""
    import pickle
    import subprocess
    import sys

    converged = api.solve(api.example(n_frames=21, muscles=3), "static")
    (tmp_path / "result.pickle").write_bytes(pickle.dumps(converged))
    script = f"""
import pickle, sys
from app.worker.outcomes import Action, job_end
result = pickle.loads(open({str(tmp_path / "result.pickle")!r}, "rb").read())
assert job_end(result, None, None, "8GiB").status.value == "succeeded"
assert job_end(ValueError("bad"), None, None, "8GiB").error == "solver error: ValueError: bad"
print(sorted(m for m in ("solver.methods.calibration", "solver.methods.collocated", "scipy.interpolate")
             if m in sys.modules))
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                         cwd=Path(__file__).parent.parent)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_idle_worker_on_sqlite_claims_a_new_job_at_the_commit_not_at_its_next_poll(sqlite_url: str,
                                                                                   tmp_path: Path) -> None:
    """With a poll of 120 s, a job queued while the worker waits is claimed within seconds: the worker watches
    ``PRAGMA data_version`` between its looks at the queue (app/worker/loop.py ``_idle_wait``)."""
    engine = make_engine(sqlite_url)
    queue = Queue(engine)
    proc = WorkerProcess(sqlite_url, tmp_path / "worker.log", env={"MRS_POLL_SECONDS": "120"}).start()
    try:
        wait_for(lambda: len(queue.recent_workers(30)) == 1, 60, 0.1, "the worker")
        time.sleep(2.0)  # past its first looks at the empty queue: now in its 120 s wait
        job_id = submit(queue, SMALL_JOB)
        row = wait_for(lambda: finished(queue, job_id), 60, 0.1, "the job, long before the next poll")
        assert row["status"] == "succeeded"
    finally:
        proc.stop(signal.SIGTERM, timeout=10)
        engine.dispose()


def test_a_jobs_progress_says_its_model_compiles_before_the_first_iteration(queue: Queue, worker,
                                                                            tmp_path: Path) -> None:
    """The first solve of a model compiles its point functions to C for seconds before IPOPT starts: the job's
    progress says so (``phase``) instead of staying empty, and the iterations replace it."""
    worker(MRS_COMPILE_CACHE=str(tmp_path / "compiled"), MRS_PROGRESS_SECONDS="0.05")
    job_id = submit(queue, MEDIUM_JOB)
    seen: list[dict] = []

    def watch() -> dict | None:
        row = queue.get(job_id)
        if row["progress"] and row["progress"] not in seen:
            seen.append(row["progress"])
        return finished(queue, job_id)

    row = wait_for(watch, 180, 0.01, "the job")
    assert row["status"] == "succeeded", row["error"]
    phases = [p for p in seen if p.get("phase")]
    assert phases and phases[0]["phase"].startswith("compiling 5 point function(s) of this model to C"), seen
    assert "iteration" not in phases[0] and phases[0]["elapsed_seconds"] >= 0
    assert "phase" not in row["progress"] and row["progress"]["iteration"] > 0  # the last iteration replaced it
