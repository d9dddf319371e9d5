"""The worker: claim the oldest queued job, solve it with heartbeats, record the outcome; repeat.

One job at a time per process. A background thread renews the lease (and the worker's own
row for /health) every ``heartbeat_seconds`` so a long IPOPT iteration cannot expire it. The
IPOPT iteration callback writes progress and reads the cancel flag at most every
``progress_seconds``, and stops the solve on cancel, time limit, lost lease or shutdown.

Signals: the first SIGTERM/SIGINT is a warm shutdown (the current job may run on for
``shutdown_grace_seconds``, then it is handed back to the queue); a second one is cold
(the job is handed back at the next iteration). Outcomes:

* converged -> ``succeeded``; not converged -> ``failed`` "solver did not converge: <status>",
  result kept; time limit -> ``failed`` "time limit of N s exceeded", result kept;
  cancel -> ``cancelled``, last iterate kept; an exception -> ``failed`` "solver error: ...".
"""

from __future__ import annotations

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

from ..config import Settings
from ..store.db import make_engine
from ..store.models import JobStatus
from ..store.queue import Claim, Queue

log = logging.getLogger("mrs.worker")

WALL_TIME_STATUS = "Maximum_WallTime_Exceeded"


def new_worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"


@dataclass
class _Running:
    """What the heartbeat thread and the iteration callback share about the current job."""

    claim: Claim
    started: float
    deadline: float | None
    time_limit: float | None
    lost: bool = False
    cancel_requested: bool = False
    stop_reason: str | None = None  # cancel | timelimit | lost | shutdown
    last_write: float = 0.0
    last_progress: dict[str, Any] | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)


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

    def _heartbeat_loop(self) -> None:
        hostname, pid = socket.gethostname(), os.getpid()
        while True:
            running = self._current
            try:
                if running is not None and not running.lost:
                    cancel = self.queue.touch(running.claim, self.id, self.settings.lease_seconds)
                    if cancel is None:
                        running.lost = True
                    elif cancel:
                        running.cancel_requested = True
                self.queue.worker_seen(self.id, hostname, pid, running.claim.id if running else None)
            except Exception:  # noqa: BLE001 - a database hiccup must not kill the heartbeat
                log.exception("worker %s: heartbeat failed", self.id)
            if self.parent_pid is not None and os.getppid() != self.parent_pid and not self._stop.is_set():
                log.warning("worker %s: parent %s is gone; stopping", self.id, self.parent_pid)
                self.request_stop()
            if self._heartbeat_stop.wait(self.settings.heartbeat_seconds):
                return

    # --- one job -------------------------------------------------------------------------------------------

    def _time_limit(self, options: dict[str, Any]) -> float | None:
        limit = options.get("max_wall_time")
        cap = self.settings.max_time_limit
        if cap is not None:
            limit = cap if limit is None else min(float(limit), cap)
        return None if limit is None else float(limit)

    def _on_iteration(self, info: Any) -> bool:
        running = self._current
        if running is None:
            return False
        now = time.monotonic()
        progress = {"iteration": info.iteration, "objective": info.objective, "infeasibility": info.infeasibility,
                    "elapsed_seconds": round(now - running.started, 3)}
        running.last_progress = progress
        if running.lost:
            running.stop_reason = "lost"
        elif self._should_abandon():
            running.stop_reason = "shutdown"
        elif running.deadline is not None and now > running.deadline:
            running.stop_reason = "timelimit"
        elif now - running.last_write >= self.settings.progress_seconds:
            running.last_write = now
            try:
                cancel = self.queue.touch(running.claim, self.id, self.settings.lease_seconds, progress)
            except Exception:  # noqa: BLE001
                log.exception("worker %s: progress write failed", self.id)
                cancel = False
            if cancel is None:
                running.lost = True
                running.stop_reason = "lost"
            elif cancel:
                running.cancel_requested = True
        if running.stop_reason is None and running.cancel_requested:
            running.stop_reason = "cancel"
        return running.stop_reason is not None

    def run_job(self, claim: Claim) -> str:
        """Solve one claimed job and record its outcome; returns what happened (for logs and tests)."""
        from solver import api

        options = dict(claim.options)
        limit = self._time_limit(options)
        if limit is not None:
            options["max_wall_time"] = limit
        started = time.monotonic()
        running = _Running(claim=claim, started=started, time_limit=limit,
                           deadline=None if limit is None else started + limit,
                           cancel_requested=claim.cancel_requested, last_write=started)
        self._current = running
        try:
            if running.cancel_requested:
                self._finish(running, JobStatus.cancelled, None, "cancelled before the solve started")
                return "cancelled"
            log.info("worker %s: job %s attempt %d (%s)", self.id, claim.id, claim.attempt, claim.method)
            try:
                solution = api.solve(claim.problem, claim.method, options, on_iteration=self._on_iteration)
                result = solution.to_dict()
            except api.ProblemError as exc:
                self._finish(running, JobStatus.failed, None, f"invalid problem: {exc.field}: {exc.reason}")
                return "failed"
            except Exception as exc:  # noqa: BLE001 - the job fails, the worker lives on
                log.error("worker %s: job %s raised\n%s", self.id, claim.id, traceback.format_exc())
                self._finish(running, JobStatus.failed, None, f"solver error: {type(exc).__name__}: {exc}")
                return "failed"
            reason = running.stop_reason
            status = str(result.get("solver_status", ""))
            time_limited = solution.status is api.SolveStatus.TIME_LIMIT
            if running.lost or reason == "lost":
                log.warning("worker %s: lost the lease of job %s; dropping its result", self.id, claim.id)
                return "lost"
            if reason == "shutdown":
                self._with_retries(f"handing back job {claim.id}", lambda: self.queue.release(claim, self.id), 3)
                log.info("worker %s: handed job %s back to the queue", self.id, claim.id)
                return "released"
            if reason == "cancel":
                self._finish(running, JobStatus.cancelled, result, "cancelled while running")
                return "cancelled"
            if reason == "timelimit" or time_limited:
                self._finish(running, JobStatus.failed, result, f"time limit of {limit:g} s exceeded")
                return "failed"
            if result.get("converged"):
                self._finish(running, JobStatus.succeeded, result, None)
                return "succeeded"
            self._finish(running, JobStatus.failed, result, f"solver did not converge: {status}")
            return "failed"
        finally:
            self._current = None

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

    def _finish(self, running: _Running, status: JobStatus, result: dict[str, Any] | None, error: str | None) -> None:
        claim = running.claim
        if not self._with_retries(f"recording job {claim.id}", lambda: self.queue.finish(
                claim, self.id, status, result, error, running.last_progress)):
            log.warning("worker %s: job %s was not recorded as %s (taken from it, or the database is gone)",
                        self.id, claim.id, status)

    # --- the loop ------------------------------------------------------------------------------------------

    def run(self, max_jobs: int | None = None) -> int:
        """Work until stopped; returns the number of jobs handled."""
        from solver import api  # noqa: F401 - pay the solver's imports (casadi) before the first job

        self._heartbeat_stop = threading.Event()
        beat = threading.Thread(target=self._heartbeat_loop, name="mrs-heartbeat", daemon=True)
        beat.start()
        handled = 0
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
                    claim = (self.queue.claim_next(self.id, self.settings.lease_seconds)
                             if self.queue.has_queued() else None)
                except Exception:  # noqa: BLE001 - database unavailable: wait and retry
                    log.exception("worker %s: cannot reach the database", self.id)
                    self._stop.wait(min(5.0, 10 * self.settings.poll_seconds))
                    continue
                if claim is None:
                    self._stop.wait(self.settings.poll_seconds)
                    continue
                outcome = self.run_job(claim)
                handled += 1
                log.info("worker %s: job %s %s", self.id, claim.id, outcome)
        finally:
            self._heartbeat_stop.set()
            beat.join(timeout=5)
            try:
                self.queue.worker_seen(self.id, socket.gethostname(), os.getpid(), None, stopped=True)
            except Exception:  # noqa: BLE001
                pass
            self.engine.dispose()
            log.info("worker %s: stopped after %d jobs", self.id, handled)
        return handled
