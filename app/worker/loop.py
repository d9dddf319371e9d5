"""The worker: claim the oldest queued job, solve it with heartbeats, record the outcome; repeat.

One job at a time per process, solved in a child process of the worker's :class:`SolveProcesses` pool
(``child.py``); after a quick job, a bunch of up to ``bunch_size`` jobs, claimed in one transaction, solved one
after the other by the child (sent in one message) and recorded in one transaction (:meth:`Worker.run_bunch`).
A background thread renews the leases of the jobs held (and the worker's own row for /health) every
``heartbeat_seconds`` so a long IPOPT iteration cannot expire them. The IPOPT iteration callback writes progress
and reads the cancel flag at most every ``progress_seconds``, and stops the solve on cancel, time limit, lost
lease or shutdown. How a solve ends its job is decided in one place, :func:`outcomes.job_end`.

Signals: the first SIGTERM/SIGINT is a warm shutdown (the current job may run on for
``shutdown_grace_seconds``, then it is handed back to the queue); a second one is cold
(the job is handed back at the next tick). Every ``sweep_seconds`` a worker re-queues jobs whose lease
expired, and every ``RETENTION_EVERY_SECONDS`` it offers to run the retention delete (one worker per database
runs it).
"""

from __future__ import annotations

import dataclasses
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

from .. import submission
from ..config import Settings
from ..store.db import make_engine
from ..store.models import JobStatus
from ..store.queue import Claim, Finish, Queue
from ..store.watch import ChangeProbe
from . import outcomes
from .child import ChildError, Crashed, Job, Killed, MemoryLimitExceeded, NotStarted, SolveProcesses
from .outcomes import Action, JobEnd, Stop

log = logging.getLogger("mrs.worker")

#: A worker offers to run the retention delete this often (the database lets one worker a minute run it).
RETENTION_EVERY_SECONDS = 60.0
#: A job solved within this many seconds makes the worker claim a bunch of ``MRS_BUNCH_SIZE`` jobs next; the ended
#: jobs of a bunch are recorded once a later one has run this long.
QUICK_SECONDS = 0.1
#: The jobs of a bunch not started while one has run this long go back to the queue, for other workers.
HAND_BACK_SECONDS = 0.5
#: An idle worker on a SQLite file looks at ``PRAGMA data_version`` this often and at the queue only after a commit
#: (a job queued waits about this long for a worker, instead of half ``poll_seconds``), or after ``IDLE_LOOK_SECONDS``.
PROBE_SECONDS = 0.005
#: On a SQLite file, an idle worker's longest wait between looks at the queue with no commit seen (a safety net).
IDLE_LOOK_SECONDS = 1.0
#: What a solve raises in the normal course of things (anything else is logged with its traceback).
_EXPECTED = (Killed, Crashed, MemoryLimitExceeded, ChildError, NotStarted, api.ProblemError,
             outcomes.ImportFailed)


def group_processes(settings: Settings) -> int:
    """How many independent groups of a job this worker's solve process solves at once: ``MRS_GROUP_PROCESSES``,
    else every core (a pool of several workers sets it to 1 for each, see app/worker/processes.py)."""
    if settings.group_processes is not None:
        return settings.group_processes
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def new_worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"


@dataclass
class _Running:
    """A job this worker holds: the one being solved, or one of a bunch waiting for its turn (``started`` 0).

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
    #: the problem to solve, as the solve process takes it: the stored JSON text, or an import job's problem once
    #: imported
    problem: bytes | dict[str, Any] | None = None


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
        #: every job this worker holds (claimed, not recorded yet): the heartbeat renews their leases
        self._held: tuple[_Running, ...] = ()
        #: how many jobs the next claim takes: ``bunch_size`` after quick jobs, else 1
        self._claim_size = 1
        self._last_sweep = 0.0
        self._last_retention = -RETENTION_EVERY_SECONDS
        self.solves = SolveProcesses(nice=settings.solve_nice, group_processes=group_processes(settings))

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

    def _renew(self, running: _Running | None = None, progress: dict[str, Any] | None = None) -> None:
        """Renew the leases of the jobs held (storing ``progress`` on ``running``'s); note lost leases and cancel
        requests."""
        held = [r for r in self._held if not r.lost.is_set()]
        if not held:
            return
        if len(held) == 1:
            flags = {held[0].claim.id: self.queue.touch(held[0].claim, self.id, self.settings.lease_seconds,
                                                        progress if running is held[0] else None)}
        else:
            flags = self.queue.touch_many([r.claim for r in held], self.id, self.settings.lease_seconds,
                                          None if running is None or progress is None
                                          else (running.claim.id, progress))
        for r in held:
            cancel = flags.get(r.claim.id)
            if cancel is None:
                r.lost.set()
            elif cancel:
                r.cancel.set()

    def _heartbeat_loop(self) -> None:
        hostname, pid = socket.gethostname(), os.getpid()
        while True:
            running = self._current
            try:
                self._renew()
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

    def _on_phase(self, text: str) -> None:
        """The running job's progress says what its solve does until IPOPT's first iteration (a compile)."""
        running = self._current
        if running is not None:
            running.last_progress = {"phase": text, "elapsed_seconds": round(time.monotonic() - running.started, 3)}

    def _options(self, claim: Claim) -> tuple[dict[str, Any], float | None]:
        """The job's solver options with its time limit (capped by ``MRS_MAX_TIME_LIMIT``) as ``max_wall_time``,
        and that limit."""
        options = dict(claim.options)
        limit = submission.time_limit(options, self.settings.max_time_limit)
        if limit is not None:
            options["max_wall_time"] = limit
        return options, limit

    def _end(self, ended: Any, stop: Stop | None, limit: float | None) -> JobEnd:
        """How a job ends, from what its solve gave (a result or an exception) and why it was stopped."""
        memory = self.settings.max_job_memory
        return outcomes.job_end(ended, stop, limit, memory.human_readable() if memory else "the machine")

    def run_job(self, claim: Claim, waiting: tuple[_Running, ...] = ()) -> str:
        """Solve one claimed job and record its outcome; returns what happened (for logs and tests). The leases of
        the jobs ``waiting`` (held, to be run next) are renewed meanwhile."""
        options, limit = self._options(claim)
        started = time.monotonic()
        running = _Running(claim=claim, started=started, deadline=None if limit is None else started + limit,
                           last_write=started, problem=claim.problem_json)
        self._current = running
        self._held = (running, *waiting)
        try:
            end = outcomes.CANCELLED_BEFORE_START if claim.cancel_requested else self._solve(running, options, limit)
            self._quick(end, time.monotonic() - started)
            self._record(running, end)
            return end.label
        finally:
            self._current = None
            self._held = ()

    def _quick(self, end: JobEnd, seconds: float) -> None:
        """Claim a bunch next after a job solved within ``QUICK_SECONDS``, one job after any other."""
        size = self.settings.bunch_size if end.result is not None and seconds < QUICK_SECONDS else 1
        if size != self._claim_size:
            log.info("worker %s: claims up to %d job(s) at a time now", self.id, size)
        self._claim_size = size

    def run_bunch(self, claims: list[Claim]) -> list[str]:
        """Solve several claimed jobs one after the other in one solve process (sent in one message) and record
        their outcomes in one transaction; returns what happened to each.

        Jobs other than plain solves (imports, calibrations) run one at a time after the others. While a job runs
        longer than ``QUICK_SECONDS``, the ended ones are recorded, and after ``HAND_BACK_SECONDS`` the ones not
        started go back to the queue (for other workers); so do all of them when the worker stops."""
        plain = [c for c in claims if c.uploads is None and c.kind == "solve" and not c.cancel_requested]
        others = tuple(_Running(claim=c, started=0.0, deadline=None) for c in claims if c not in plain)
        runnings: list[tuple[_Running, dict[str, Any], float | None]] = []
        for claim in plain:
            options, limit = self._options(claim)
            runnings.append((_Running(claim=claim, started=0.0, deadline=None, problem=claim.problem_json), options,
                             limit))
        self._held = (*(r for r, _, _ in runnings), *others)
        labels: dict[str, str] = {}
        ended: list[tuple[_Running, JobEnd]] = []

        def on_start(index: int) -> None:
            running, _, limit = runnings[index]
            now = time.monotonic()
            running.started = running.last_write = now
            running.deadline = None if limit is None else now + limit
            self._current = running
            log.info("worker %s: job %s attempt %d (%s, %d of a bunch of %d)", self.id, running.claim.id,
                     running.claim.attempt, running.claim.method, index + 1, len(runnings))

        def skips() -> list[int]:
            current = self._current
            elapsed = 0.0 if current is None else time.monotonic() - current.started
            if ended and elapsed >= QUICK_SECONDS:  # the ones done wait for no slow one
                self._record_many(ended, labels)
                ended.clear()
            out = []
            for index, (running, _, _) in enumerate(runnings):
                if running is current or running.claim.id in labels or running.started:
                    continue
                if running.stop is None:
                    running.stop = (Stop.lost if running.lost.is_set() else Stop.cancel if running.cancel.is_set()
                                    else Stop.shutdown if self._stop.is_set()
                                    else Stop.handback if elapsed >= HAND_BACK_SECONDS else None)
                if running.stop is not None:
                    out.append(index)
            return out

        memory = self.settings.max_job_memory
        memory_limit = int(memory) if memory else None
        try:
            jobs = [Job(r.problem, r.claim.method, options, r.claim.kind) for r, options, _ in runnings]
            # no plain solve when every job of the bunch is an import, a calibration or flagged for cancel
            solved = self.solves.solve_many(jobs, self._on_iteration, self._check, on_start, skips,
                                            memory_limit, self._on_phase) if jobs else ()
            for index, result in solved:
                running, _, limit = runnings[index]
                if isinstance(result, ChildError) or (isinstance(result, Exception)
                                                      and not isinstance(result, _EXPECTED)):
                    log.error("worker %s: job %s raised: %s", self.id, running.claim.id, result)
                stop = Stop.lost if running.lost.is_set() else running.stop
                end = self._end(result, stop, limit)
                if running is self._current:
                    self._quick(end, time.monotonic() - running.started)
                    self._current = None
                ended.append((running, end))
            self._record_many(ended, labels)
        finally:
            self._current = None
            self._held = tuple(r for r in self._held if r.claim.id not in labels)
        for i, waiting in enumerate(others):
            labels[waiting.claim.id] = self.run_job(waiting.claim, others[i + 1:])
        self._held = ()
        return [labels.get(c.id, "lost") for c in claims]

    def _record_many(self, ended: list[tuple[_Running, JobEnd]], labels: dict[str, str]) -> None:
        """Record the ends of jobs of a bunch: the finished ones in one transaction, any other one by one."""
        finishes = [(r, e) for r, e in ended if e.action is Action.finish]
        for running, end in ended:
            if end.action is not Action.finish:
                self._record(running, end)
        if finishes:
            items = [Finish(r.claim, e.status, None if e.result is None else e.result.to_dict(arrays=True), e.error,
                            r.last_progress) for r, e in finishes]
            done: list[bool] = []

            def write() -> bool:
                done[:] = self.queue.finish_many(items, self.id)
                return True

            if not self._with_retries(f"recording {len(items)} jobs", write):
                done[:] = [False] * len(items)
            for (running, end), recorded in zip(finishes, done):
                if not recorded:
                    log.warning("worker %s: job %s was not recorded as %s (taken from it, or the database is gone)",
                                self.id, running.claim.id, end.status)
        for running, end in ended:
            labels[running.claim.id] = end.label
            log.info("worker %s: job %s %s", self.id, running.claim.id, end.label)
        recorded_ids = {r.claim.id for r, _ in ended}
        self._held = tuple(r for r in self._held if r.claim.id not in recorded_ids)

    def _solve(self, running: _Running, options: dict[str, Any], limit: float | None) -> JobEnd:
        """Import the problem if the job is an import, solve it in a solve process, and decide how the job ends."""
        claim = running.claim
        log.info("worker %s: job %s attempt %d (%s)", self.id, claim.id, claim.attempt, claim.method)
        memory = self.settings.max_job_memory
        try:
            if claim.uploads is not None and not claim.problem:
                running.problem = self._import(running)
            ended: api.Result | api.Calibration | Exception = self.solves.solve(
                running.problem, claim.method, options, on_iteration=self._on_iteration, check=self._check,
                memory_limit=int(memory) if memory else None, kind=claim.kind, on_phase=self._on_phase)
            if isinstance(ended, api.Result) and options.get("joint_loads") and claim.uploads is not None:
                ended = self._joint_loads(claim, ended, list(options["joint_loads"]))
        except Exception as exc:  # noqa: BLE001 - every end is the job's, the worker lives on
            if isinstance(exc, ChildError):
                log.error("worker %s: job %s raised: %s", self.id, claim.id, exc)
            elif not isinstance(exc, _EXPECTED):
                log.error("worker %s: job %s raised\n%s", self.id, claim.id, traceback.format_exc())
            ended = exc
        stop = Stop.lost if running.lost.is_set() else running.stop
        return self._end(ended, stop, limit)

    def _joint_loads(self, claim: Claim, result: api.Result, joints: list[str]) -> api.Result:
        """The result with OpenSim's joint loads from the job's uploads; a failure becomes a warning of the result
        (the solve stands)."""
        from .importing import joint_loads_from_uploads

        try:
            return api.with_joint_loads(result, joint_loads_from_uploads(claim.uploads or {}, result, joints))
        except Exception as exc:  # noqa: BLE001 - OpenSim missing, a joint unknown, the process died ...
            log.error("worker %s: job %s joint loads failed: %s", self.id, claim.id, exc)
            reason = f"{exc.field}: {exc.reason}" if isinstance(exc, api.ProblemError) else str(exc)
            return dataclasses.replace(result, warnings=(*result.warnings, f"joint loads failed: {reason}"))

    def _record(self, running: _Running, end: JobEnd) -> None:
        """Write the job's end to the queue (each write guarded by this worker's claim)."""
        claim = running.claim
        if end.action is Action.drop:
            log.warning("worker %s: lost the lease of job %s; dropping its result", self.id, claim.id)
        elif end.action is Action.release:
            self._with_retries(f"handing back job {claim.id}", lambda: self.queue.release(claim, self.id), 3)
            log.info("worker %s: handed job %s back to the queue", self.id, claim.id)
        elif end.action is Action.crash:
            log.error("worker %s: job %s: %s", self.id, claim.id, end.error)
            self._with_retries(f"recording job {claim.id}'s crash",
                               lambda: self.queue.crashed(claim, self.id, end.error or "") is not None)
        else:
            self._finish(running, end.status, end.result, end.error)

    def _import(self, running: _Running) -> dict[str, Any]:
        """An import job's problem from its uploads, stored on the job; raises ``ImportFailed``."""
        from .importing import import_uploads

        claim = running.claim
        try:
            problem = import_uploads(claim.uploads or {})
            data, _settings = api.validate(problem, claim.method, claim.options)
        except api.ProblemError as exc:
            raise outcomes.ImportFailed(f"{exc.field}: {exc.reason}") from exc
        except Exception as exc:  # noqa: BLE001 - OpenSim missing on this worker, the import process died, ...
            log.error("worker %s: job %s import raised\n%s", self.id, claim.id, traceback.format_exc())
            raise outcomes.ImportFailed(f"{type(exc).__name__}: {exc}") from exc
        self._with_retries(f"storing job {claim.id}'s imported problem",
                           lambda: self.queue.set_problem(claim, self.id, problem, submission.problem_summary(data)))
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

    def _finish(self, running: _Running, status: JobStatus, solution: api.Result | None, error: str | None) -> None:
        claim = running.claim
        # the JSON form (with its report), stored; orjson writes its arrays
        result = None if solution is None else solution.to_dict(arrays=True)
        if not self._with_retries(f"recording job {claim.id}", lambda: self.queue.finish(
                claim, self.id, status, result, error, running.last_progress)):
            log.warning("worker %s: job %s was not recorded as %s (taken from it, or the database is gone)",
                        self.id, claim.id, status)

    # --- the loop ------------------------------------------------------------------------------------------

    def run(self, max_jobs: int | None = None) -> int:
        """Work until stopped; returns the number of jobs handled."""
        self._heartbeat_stop = threading.Event()
        beat = threading.Thread(target=self._heartbeat_loop, name="mrs-heartbeat", daemon=True)
        beat.start()
        handled = 0
        self.solves.start()
        log.info("worker %s: started on %s", self.id, self.engine.dialect.name)
        claimed = False  # right after a job the queue is likely not empty: claim without asking first
        probe = ChangeProbe(self.engine)
        try:
            while not self._stop.is_set() and (max_jobs is None or handled < max_jobs):
                try:
                    probe.changed()  # before the look: a commit after it shows in the idle wait
                    self._sweep()
                    size = self._claim_size if max_jobs is None else min(self._claim_size, max_jobs - handled)
                    claims = (self.queue.claim_many(self.id, self.settings.lease_seconds, size)
                              if claimed or self.queue.has_queued() else [])
                    claimed = bool(claims)
                except Exception:  # noqa: BLE001 - database unavailable: wait and retry
                    log.exception("worker %s: cannot reach the database", self.id)
                    self._stop.wait(min(5.0, 10 * self.settings.poll_seconds))
                    continue
                if not claims:
                    self._idle_wait(probe)
                    continue
                if len(claims) == 1:
                    ended = self.run_job(claims[0])
                    log.info("worker %s: job %s %s", self.id, claims[0].id, ended)
                else:
                    self.run_bunch(claims)
                handled += len(claims)
        finally:
            probe.close()
            self._heartbeat_stop.set()
            beat.join(timeout=5)
            try:
                self.queue.worker_seen(self.id, socket.gethostname(), os.getpid(), None, stopped=True)
            except Exception:  # noqa: BLE001
                pass
            self.engine.dispose()
            self.solves.stop()
            log.info("worker %s: stopped after %d jobs", self.id, handled)
        return handled

    def _idle_wait(self, probe: ChangeProbe) -> None:
        """Wait before the next look at the queue: ``poll_seconds`` on PostgreSQL; on a SQLite file, until some commit
        (a job queued, a lease swept) shows in ``probe``, looked at every ``PROBE_SECONDS``, or until the next sweep
        is due (leases expire without a commit), at most ``IDLE_LOOK_SECONDS`` (or ``poll_seconds`` if longer)."""
        poll = self.settings.poll_seconds
        if not probe.watching:
            self._stop.wait(poll)
            return
        now = time.monotonic()
        deadline = max(now + poll, min(now + IDLE_LOOK_SECONDS, self._last_sweep + self.settings.sweep_seconds))
        while not self._stop.wait(min(PROBE_SECONDS, poll)):
            if probe.changed() or time.monotonic() >= deadline:
                return

    def _sweep(self) -> None:
        """Re-queue expired leases every ``sweep_seconds``; offer to run the retention delete once a minute."""
        now = time.monotonic()
        if now - self._last_sweep < self.settings.sweep_seconds:
            return
        self._last_sweep = now
        swept = self.queue.requeue_expired()
        if any(swept.values()):
            log.warning("worker %s: expired leases: %s", self.id, swept)
        if self.settings.retention_days is not None and now - self._last_retention >= RETENTION_EVERY_SECONDS:
            self._last_retention = now
            if deleted := self.queue.retention(self.settings.retention_days, RETENTION_EVERY_SECONDS):
                log.info("worker %s: deleted %d jobs past retention", self.id, deleted)
