"""The worker: claim the oldest queued job, solve it with heartbeats, record the outcome; repeat.

One job at a time per process. A background thread renews the lease (and the worker's own
row for /health) every ``heartbeat_seconds`` so a long IPOPT iteration cannot expire it. The
IPOPT iteration callback writes progress and reads the cancel flag at most every
``progress_seconds``, and stops the solve on cancel, time limit, lost lease or shutdown.

Signals: the first SIGTERM/SIGINT is a warm shutdown (the current job may run on for
``shutdown_grace_seconds``, then it is handed back to the queue); a second one is cold
(the job is handed back at the next iteration). How a solve ends its job is the table
:data:`OUTCOMES`; a cancel keeps the last iterate as the result, an exception fails the job
with "solver error: ...".
"""

from __future__ import annotations

import enum
import logging
import os
import signal
import socket
import threading
import time
import traceback
import uuid
from dataclasses import dataclass, field
from typing import Any, Callable

from solver import api

from .. import jobs
from . import child
from ..config import Settings
from ..store.db import make_engine
from ..store.models import JobStatus
from ..store.queue import Claim, Queue

log = logging.getLogger("mrs.worker")

#: A worker offers to run the retention delete this often (the database lets one worker a minute run it).
RETENTION_EVERY_SECONDS = 60.0

#: How a solve that returned ends its job: the solver's status -> the job's status and ``error``
#: (``{solver_status}`` is IPOPT's own word, ``{message}`` the solver's one-sentence reason,
#: ``{limit}`` the job's time limit in seconds).
OUTCOMES: dict[api.SolveStatus, tuple[JobStatus, str | None]] = {
    api.SolveStatus.CONVERGED: (JobStatus.succeeded, None),
    api.SolveStatus.NOT_CONVERGED: (JobStatus.failed, "solver did not converge: {solver_status}"),
    api.SolveStatus.INFEASIBLE: (JobStatus.failed, "solver did not converge: {solver_status}: {message}"),
    api.SolveStatus.TIME_LIMIT: (JobStatus.failed, "time limit of {limit:g} s exceeded"),
    api.SolveStatus.STOPPED: (JobStatus.failed, "solver did not converge: {solver_status}"),
    api.SolveStatus.ERROR: (JobStatus.failed, "solver error: {message}"),
}


class Stop(enum.Enum):
    """Why the worker itself stopped a solve from the iteration callback."""

    #: The user asked: the job ends ``cancelled`` with its last iterate.
    cancel = "cancel"
    #: The job's time limit passed (enforced here too, as IPOPT checks its own only between iterations).
    time_limit = "time limit"
    #: Another worker owns the job now: the result is dropped.
    lost = "lost"
    #: This worker is stopping: the job goes back to the queue.
    shutdown = "shutdown"


def outcome(solution: api.Result, stop: Stop | None, limit: float | None) -> tuple[JobStatus, str | None]:
    """The job's status and error for a returned solve (a lost job or a shutdown never gets here).

    A cancel or time limit that reaches the solver only after it converged does not undo the solution:
    the job succeeds (the stop message and the last iteration can cross in the pipe)."""
    if solution.status is api.SolveStatus.CONVERGED:
        return OUTCOMES[api.SolveStatus.CONVERGED]
    if stop is Stop.cancel:
        return JobStatus.cancelled, "cancelled while running"
    status = api.SolveStatus.TIME_LIMIT if stop is Stop.time_limit else solution.status
    job_status, error = OUTCOMES[status]
    return job_status, None if error is None else error.format(solver_status=solution.solver_status,
                                                          message=solution.message, limit=limit)


def new_worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"


@dataclass
class _Running:
    """The job being solved.

    The heartbeat thread only ever *sets* the two events (``lost``, ``cancel``); every other field is
    read and written by the solving thread alone (``run_job`` and the IPOPT callback it runs). So the
    two threads share nothing but thread-safe events, and no lock is needed.
    """

    claim: Claim
    started: float
    deadline: float | None
    lost: threading.Event = field(default_factory=threading.Event)
    cancel: threading.Event = field(default_factory=threading.Event)
    stop: Stop | None = None
    last_write: float = 0.0
    last_progress: dict[str, Any] | None = None


class Worker:
    """One worker process's loop. ``run()`` returns after a stop request (or ``max_jobs`` jobs)."""

    def __init__(self, settings: Settings, worker_id: str | None = None, parent_pid: int | None = None) -> None:
        self.settings = settings
        self.id = worker_id or new_worker_id()
        self.parent_pid = parent_pid
        self.engine = make_engine(settings.database_url, pool_size=3)
        self.queue = Queue(self.engine, settings.compress_min_bytes)
        self._stop = threading.Event()
        self._stop_at: float | None = None
        self._cold = False
        self._current: _Running | None = None
        self._last_sweep = 0.0
        self._last_retention = -RETENTION_EVERY_SECONDS

    # --- stopping ----------------------------------------------------------------------------------------

    def request_stop(self, cold: bool = False) -> None:
        if self._stop.is_set():
            cold = True
        if self._stop_at is None:
            self._stop_at = time.monotonic()
        self._cold = self._cold or cold
        self._stop.set()

    def install_signal_handlers(self) -> None:
        def handler(signum: int, _frame: Any) -> None:
            log.info("worker %s: %s (%s shutdown)", self.id, signal.Signals(signum).name,
                     "cold" if self._stop.is_set() else "warm")
            self.request_stop()

        signal.signal(signal.SIGTERM, handler)
        signal.signal(signal.SIGINT, handler)

    def _should_abandon(self) -> bool:
        if not self._stop.is_set():
            return False
        return self._cold or (time.monotonic() - (self._stop_at or 0.0)) >= self.settings.shutdown_grace_seconds

    # --- background heartbeat ---------------------------------------------------------------------------

    def _renew(self, running: _Running, progress: dict[str, Any] | None = None) -> None:
        """Renew the job's lease (storing ``progress``); note a lost lease or a cancel request."""
        cancel = self.queue.touch(running.claim, self.id, self.settings.lease_seconds, progress)
        if cancel is None:
            running.lost.set()
        elif cancel:
            running.cancel.set()

    def _heartbeat_loop(self) -> None:
        hostname, pid = socket.gethostname(), os.getpid()
        while True:
            running = self._current
            try:
                if running is not None and not running.lost.is_set():
                    self._renew(running)
                self.queue.worker_seen(self.id, hostname, pid, running.claim.id if running else None)
            except Exception:  # noqa: BLE001 - a database hiccup must not kill the heartbeat
                log.exception("worker %s: heartbeat failed", self.id)
            if self.parent_pid is not None and os.getppid() != self.parent_pid and not self._stop.is_set():
                log.warning("worker %s: parent %s is gone; stopping", self.id, self.parent_pid)
                self.request_stop()
            if self._heartbeat_stop.wait(self.settings.heartbeat_seconds):
                return

    # --- one job -------------------------------------------------------------------------------------------

    def _stop_reason(self, running: _Running, now: float) -> Stop | None:
        if running.lost.is_set():
            return Stop.lost
        if self._should_abandon():
            return Stop.shutdown
        if running.deadline is not None and now > running.deadline:
            return Stop.time_limit
        if now - running.last_write >= self.settings.progress_seconds:
            running.last_write = now
            try:
                self._renew(running, running.last_progress)
            except Exception:  # noqa: BLE001 - the heartbeat keeps the lease meanwhile
                log.exception("worker %s: progress write failed", self.id)
            if running.lost.is_set():
                return Stop.lost
        return Stop.cancel if running.cancel.is_set() else None

    def _check(self) -> bool:
        """Whether the running solve must stop (asked by the child runner every tick, also during set-up)."""
        running = self._current
        if running is None:
            return False
        if running.stop is None:
            running.stop = self._stop_reason(running, time.monotonic())
        return running.stop is not None

    def _on_iteration(self, info: api.IterationInfo) -> bool:
        running = self._current
        if running is None:
            return False
        running.last_progress = {"iteration": info.iteration, "objective": info.objective,
                                 "infeasibility": info.infeasibility,
                                 "elapsed_seconds": round(time.monotonic() - running.started, 3)}
        return self._check()

    def run_job(self, claim: Claim) -> str:
        """Solve one claimed job and record its outcome; returns what happened (for logs and tests)."""
        options = dict(claim.options)
        limit = jobs.time_limit(options, self.settings.max_time_limit)
        if limit is not None:
            options["max_wall_time"] = limit
        started = time.monotonic()
        running = _Running(claim=claim, started=started, deadline=None if limit is None else started + limit,
                           last_write=started)
        if claim.cancel_requested:
            self._finish(running, JobStatus.cancelled, None, "cancelled before the solve started")
            return "cancelled"
        self._current = running
        try:
            log.info("worker %s: job %s attempt %d (%s)", self.id, claim.id, claim.attempt, claim.method)
            problem = claim.problem
            if claim.uploads is not None and not problem:
                problem = self._import(running)
                if problem is None:
                    return "failed"
            memory = self.settings.max_job_memory
            try:
                solution: api.Result | None = child.solve(
                    problem, claim.method, options, on_iteration=self._on_iteration, check=self._check,
                    memory_limit=int(memory) if memory else None)
            except child.Killed:
                solution = None  # stopped by this worker (running.stop says why) before the solver returned
            except child.MemoryLimitExceeded as exc:
                self._finish(running, JobStatus.failed, None,
                             f"memory limit of {memory.human_readable() if memory else 'the machine'} exceeded "
                             f"(MRS_MAX_JOB_MEMORY): {exc}")
                return "failed"
            except child.ChildError as exc:
                log.error("worker %s: job %s raised: %s", self.id, claim.id, exc)
                self._finish(running, JobStatus.failed, None, f"solver error: {exc}")
                return "failed"
            except api.ProblemError as exc:
                self._finish(running, JobStatus.failed, None, f"invalid problem: {exc.field}: {exc.reason}")
                return "failed"
            except Exception as exc:  # noqa: BLE001 - the job fails, the worker lives on
                log.error("worker %s: job %s raised\n%s", self.id, claim.id, traceback.format_exc())
                self._finish(running, JobStatus.failed, None, f"solver error: {type(exc).__name__}: {exc}")
                return "failed"
            if running.lost.is_set() or running.stop is Stop.lost:
                log.warning("worker %s: lost the lease of job %s; dropping its result", self.id, claim.id)
                return "lost"
            if running.stop is Stop.shutdown:
                self._with_retries(f"handing back job {claim.id}", lambda: self.queue.release(claim, self.id), 3)
                log.info("worker %s: handed job %s back to the queue", self.id, claim.id)
                return "released"
            if solution is None:
                status, error = ((JobStatus.cancelled, "cancelled while running") if running.stop is Stop.cancel
                                 else (JobStatus.failed, f"time limit of {limit:g} s exceeded"))
            else:
                status, error = outcome(solution, running.stop, limit)
            self._finish(running, status, solution, error, problem)
            return status.value
        finally:
            self._current = None

    def _import(self, running: _Running) -> dict[str, Any] | None:
        """An import job's problem from its uploads, stored on the job; None after failing the job."""
        from .importing import import_uploads

        claim = running.claim
        try:
            problem = import_uploads(claim.uploads or {})
            data, _settings = api.validate(problem, claim.method, claim.options)
        except api.ProblemError as exc:
            self._finish(running, JobStatus.failed, None, f"import failed: {exc.field}: {exc.reason}")
            return None
        except Exception as exc:  # noqa: BLE001 - OpenSim missing on this worker, the import process died, ...
            log.error("worker %s: job %s import raised\n%s", self.id, claim.id, traceback.format_exc())
            self._finish(running, JobStatus.failed, None, f"import failed: {type(exc).__name__}: {exc}")
            return None
        self._with_retries(f"storing job {claim.id}'s imported problem",
                           lambda: self.queue.set_problem(claim, self.id, problem, jobs.problem_summary(data)))
        return problem

    def _with_retries(self, what: str, action: Callable[[], bool], attempts: int = 6) -> bool:
        """Run a database write, retrying with backoff (1, 2, 4, ... s) so a short outage loses no result."""
        for attempt in range(attempts):
            try:
                return action()
            except Exception:  # noqa: BLE001 - retried, then the lease expiry takes over
                if attempt == attempts - 1:
                    log.exception("worker %s: %s failed; the job will be retried when its lease expires",
                                  self.id, what)
                    return False
                log.warning("worker %s: %s failed; retrying", self.id, what, exc_info=True)
                time.sleep(2.0 ** attempt)
        return False

    def _finish(self, running: _Running, status: JobStatus, solution: api.Result | None, error: str | None,
                problem: dict | None = None) -> None:
        claim = running.claim
        result = None if solution is None else solution.to_dict()  # the JSON form, at the storage edge
        if result is not None and problem:
            result["report"] = self._report(result, problem, solution.static_reference)
        if not self._with_retries(f"recording job {claim.id}", lambda: self.queue.finish(
                claim, self.id, status, result, error, running.last_progress)):
            log.warning("worker %s: job %s was not recorded as %s (taken from it, or the database is gone)",
                        self.id, claim.id, status)

    def _report(self, result: dict, problem: dict, static_reference: dict | None) -> dict | None:
        """The trust report, made here so that it never runs in the API process.

        A dynamic result brings the static solution it started from, so the report solves nothing.
        """
        try:
            return api.trust_report(result, problem, static_reference=static_reference)
        except Exception:  # noqa: BLE001 - a report failure must not lose the result; the API makes one later
            log.error("worker %s: trust report failed\n%s", self.id, traceback.format_exc())
            return None

    # --- the loop ------------------------------------------------------------------------------------------

    def run(self, max_jobs: int | None = None) -> int:
        """Work until stopped; returns the number of jobs handled."""
        self._heartbeat_stop = threading.Event()
        beat = threading.Thread(target=self._heartbeat_loop, name="mrs-heartbeat", daemon=True)
        beat.start()
        handled = 0
        child.warm_up()
        log.info("worker %s: started on %s", self.id, self.engine.dialect.name)
        try:
            while not self._stop.is_set() and (max_jobs is None or handled < max_jobs):
                now = time.monotonic()
                try:
                    if now - self._last_sweep >= self.settings.sweep_seconds:
                        self._last_sweep = now
                        swept = self.queue.requeue_expired()
                        if any(swept.values()):
                            log.warning("worker %s: expired leases: %s", self.id, swept)
                    retention_due = now - self._last_retention >= RETENTION_EVERY_SECONDS
                    if self.settings.retention_days is not None and retention_due:
                        self._last_retention = now
                        if deleted := self.queue.retention(self.settings.retention_days, RETENTION_EVERY_SECONDS):
                            log.info("worker %s: deleted %d jobs past retention", self.id, deleted)
                    claim = (self.queue.claim_next(self.id, self.settings.lease_seconds)
                             if self.queue.has_queued() else None)
                except Exception:  # noqa: BLE001 - database unavailable: wait and retry
                    log.exception("worker %s: cannot reach the database", self.id)
                    self._stop.wait(min(5.0, 10 * self.settings.poll_seconds))
                    continue
                if claim is None:
                    self._stop.wait(self.settings.poll_seconds)
                    continue
                ended = self.run_job(claim)
                handled += 1
                log.info("worker %s: job %s %s", self.id, claim.id, ended)
        finally:
            self._heartbeat_stop.set()
            beat.join(timeout=5)
            try:
                self.queue.worker_seen(self.id, socket.gethostname(), os.getpid(), None, stopped=True)
            except Exception:  # noqa: BLE001
                pass
            self.engine.dispose()
            child.stop_spare()
            log.info("worker %s: stopped after %d jobs", self.id, handled)
        return handled
