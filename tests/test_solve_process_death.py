"""A solve process that dies on its own (SIGKILL as the out-of-memory killer sends it, SIGSEGV as a crash in MUMPS
or IPOPT) ends its job within seconds, retried while attempts remain; its worker takes the next job and then idles
without spinning. Real `mrs worker` processes on SQLite and PostgreSQL."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from app.store.queue import Queue
from app.worker import child

from harness import CANCELLABLE_JOB, MEDIUM_JOB, SETUP_BOUND_JOB, SMALL_JOB, cpu_seconds, wait_for
from queue_jobs import finished, submit

pytestmark = pytest.mark.slow

#: What the job's error says about each death.
CAUSES = {signal.SIGKILL: "the solve process was killed by signal 9 (SIGKILL: out of memory?)",
          signal.SIGSEGV: "the solve process died of signal 11 (SIGSEGV: a crash in native code)"}
#: The shipped idle poll (the harness's FAST_ENV polls twice as often), so the idle CPU measured is a real worker's.
IDLE_ENV = {"MRS_POLL_SECONDS": "0.1"}
#: The end state and message are due this soon after the kill.
DUE_SECONDS = 5.0


def _assert_idle(pid: int, seconds: float = 2.0) -> None:
    """The worker uses under 10% of one core while it waits for work."""
    cpu, wall = cpu_seconds(pid), time.monotonic()
    time.sleep(seconds)
    used, elapsed = cpu_seconds(pid) - cpu, time.monotonic() - wall
    assert used < 0.1 * elapsed, f"an idle worker used {used:.2f} s of CPU in {elapsed:.2f} s"


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGSEGV], ids=["SIGKILL", "SIGSEGV"])
@pytest.mark.parametrize("phase", ["set-up", "iterating"])
def test_a_dead_solve_process_fails_its_job_on_the_last_attempt_and_the_worker_goes_on(
        queue: Queue, worker, phase: str, signum: signal.Signals) -> None:
    job_id = submit(queue, SETUP_BOUND_JOB if phase == "set-up" else CANCELLABLE_JOB, max_attempts=1)
    behind = submit(queue, SMALL_JOB)
    proc = worker(**IDLE_ENV)
    pid = proc.solve_pid()
    if phase == "set-up":
        wait_for(lambda: queue.get(job_id)["status"] == "running", 30, 0.02, "the claim")
        assert queue.get(job_id)["progress"] is None
    else:
        wait_for(lambda: queue.get(job_id)["progress"], 60, 0.02, "IPOPT iterations")
    os.kill(pid, signum)
    row = wait_for(lambda: finished(queue, job_id), DUE_SECONDS, 0.05, "the job to end")
    assert row["status"] == "failed" and row["attempts"] == 1 and not row["has_result"]
    assert row["error"] == f"{CAUSES[signum]}; the job crashed on its last attempt (1 of 1)"
    assert (row["progress"] is None) == (phase == "set-up")  # the last iteration reported stays on a failed job
    assert wait_for(lambda: finished(queue, behind), 60, 0.05, "the next job")["status"] == "succeeded"
    assert proc.solve_pid(2) != pid  # a fresh solve process
    _assert_idle(proc.pid)
    assert proc.alive()


def test_a_crash_costs_an_attempt_and_the_job_is_retried_to_success(queue: Queue, worker) -> None:
    job_id = submit(queue, MEDIUM_JOB, max_attempts=2)
    proc = worker(**IDLE_ENV)
    os.kill(proc.solve_pid(), signal.SIGKILL)  # as soon as the job is sent: in set-up
    row = wait_for(lambda: (r := queue.get(job_id))["error"] and r, DUE_SECONDS, 0.02, "the crash to be recorded")
    assert row["error"] == f"{CAUSES[signal.SIGKILL]}; the job crashed on attempt 1 of 2 and was re-queued"
    assert row["status"] in ("queued", "running")  # the worker may have claimed it again already
    row = wait_for(lambda: finished(queue, job_id), 60, 0.05, "the retry")
    assert row["status"] == "succeeded" and row["attempts"] == 2 and row["error"] is None
    assert len(set(proc.solve_pids())) == 2
    _assert_idle(proc.pid)


@pytest.mark.parametrize(("exitcode", "cause"), [
    (-signal.SIGABRT, "the solve process died of signal 6 (SIGABRT: an abort in native code)"),
    (-signal.SIGBUS, "the solve process died of signal 7 (SIGBUS: a bad memory access in native code)"),
    (-signal.SIGTERM, "the solve process was killed by signal 15 (SIGTERM)"),
    (-signal.SIGUSR1, "the solve process died of signal 10 (SIGUSR1)"),
    (-40, "the solve process died of signal 40 (an unnamed signal)"),
    (3, "the solve process exited with code 3"),
])
def test_every_way_a_solve_process_ends_is_named(exitcode: int, cause: str) -> None:
    assert child.describe_exit(exitcode) == cause
    assert child.describe_exit(-signal.SIGSEGV, guess=False) == "the solve process died of signal 11 (SIGSEGV)"


GIB = 1 << 30


@pytest.mark.parametrize(("exitcode", "address_space", "limit", "memory"), [
    (-signal.SIGSEGV, int(0.9 * GIB), GIB, True),  # native code that did not check an allocation
    (-signal.SIGABRT, int(0.85 * GIB), GIB, True),  # std::bad_alloc not caught
    (1, int(0.95 * GIB), GIB, True),  # a Fortran runtime's "Allocation would exceed memory limit"
    (-signal.SIGKILL, int(0.99 * GIB), GIB, False),  # the out-of-memory killer, never RLIMIT_AS
    (-signal.SIGSEGV, int(0.5 * GIB), GIB, False),  # far from the limit: a crash
    (-signal.SIGSEGV, int(0.9 * GIB), None, False),  # no limit
    (-signal.SIGSEGV, None, GIB, False),  # never sampled
])
def test_a_death_near_the_memory_limit_is_a_memory_failure_except_a_sigkill(
        exitcode: int, address_space: int | None, limit: int | None, memory: bool) -> None:
    assert child.died_of_memory(exitcode, address_space, limit) is memory


def test_the_address_space_of_a_solve_process_is_sampled() -> None:
    solves = child.SolveProcesses()
    solves.start()
    try:
        # the interpreter's, once it has started (during its exec the kernel reports a few kB)
        size = wait_for(lambda: (n := solves._spare.address_space()) and n > 10 * 2**20 and n, 30, 0.05, "VmSize")
        assert size < 64 * GIB
    finally:
        solves.stop()


def test_a_solve_process_runs_nice_steps_below_its_worker() -> None:
    solves = child.SolveProcesses(nice=7)
    solves.start()
    try:
        pid = solves._spare.proc.pid
        own = os.getpriority(os.PRIO_PROCESS, 0)
        assert wait_for(lambda: os.getpriority(os.PRIO_PROCESS, pid) == min(own + 7, 19), 30, 0.05, "niceness")
        # in a session of its own, whose autogroup (where the kernel has them) is as nice: else sessions share
        # the CPU equally and the niceness would not rank the solve below the API's session
        assert wait_for(lambda: os.getsid(pid) == pid, 30, 0.05, "its own session")
        autogroup = Path(f"/proc/{pid}/autogroup")
        if autogroup.exists():
            assert autogroup.read_text().split()[-1] == str(min(own + 7, 19))
    finally:
        solves.stop()
