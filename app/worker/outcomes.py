"""How a solve's end becomes its job's end: the one place that decides a job's final status and ``error`` text.

A solve returns a ``Result`` or raises (the solve process was stopped, crashed, ran out of memory, the solver
raised, the problem or its import was refused); the worker may have stopped it for a reason (:class:`Stop`).
:func:`job_end` maps the two to a :class:`JobEnd`: record a status, an error and the result; report a crash
(re-queued while attempts remain, else failed, and the attempt counts); hand the job back (the worker is
stopping; the attempt does not count); or drop it (another worker owns it now).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from solver import api

from ..store.models import JobStatus
from .child import ChildError, Crashed, Killed, MemoryLimitExceeded, NotStarted


class Stop(enum.Enum):
    """Why the worker itself stopped a solve (from the iteration callback or the solve process's tick)."""

    #: The user asked: the job ends ``cancelled`` with its last iterate.
    cancel = "cancel"
    #: The job's time limit passed (enforced here too, as IPOPT checks its own only between iterations).
    time_limit = "time limit"
    #: Another worker owns the job now: the result is dropped.
    lost = "lost"
    #: This worker is stopping: the job goes back to the queue.
    shutdown = "shutdown"
    #: A job of a bunch waits behind a slow one: it goes back to the queue for another worker.
    handback = "hand back"


class Action(enum.Enum):
    """What the worker does with the job."""

    #: Record ``status``, ``error`` and the result (if any).
    finish = "finish"
    #: The solve process died: re-queue the job while attempts remain, else fail it (``Queue.crashed``).
    crash = "crashed"
    #: Hand the job back to the queue without using up its attempt (``Queue.release``).
    release = "released"
    #: Write nothing: the job's lease was lost and another worker owns it.
    drop = "lost"


@dataclass(frozen=True)
class JobEnd:
    """How one job ends."""

    action: Action
    status: JobStatus | None = None
    error: str | None = None
    result: api.Result | None = None

    @property
    def label(self) -> str:
        """One word for logs and tests: the status recorded, or the action."""
        return self.status.value if self.status is not None else self.action.value


class ImportFailed(Exception):
    """An import job's files did not make a problem (the message says why)."""


#: A solve that returned: the solver's status -> the job's status and ``error`` (``{solver_status}`` is
#: IPOPT's own word, ``{message}`` the solver's one-sentence reason, ``{limit}`` the time limit in seconds).
OUTCOMES: dict[api.SolveStatus, tuple[JobStatus, str | None]] = {
    api.SolveStatus.CONVERGED: (JobStatus.succeeded, None),
    api.SolveStatus.NOT_CONVERGED: (JobStatus.failed, "solver did not converge: {solver_status}"),
    api.SolveStatus.INFEASIBLE: (JobStatus.failed, "solver did not converge: {solver_status}: {message}"),
    api.SolveStatus.TIME_LIMIT: (JobStatus.failed, "time limit of {limit:g} s exceeded"),
    api.SolveStatus.STOPPED: (JobStatus.failed, "solver did not converge: {solver_status}"),
    api.SolveStatus.ERROR: (JobStatus.failed, "solver error: {message}"),
}
#: A job whose cancel was requested before its solve started.
CANCELLED_BEFORE_START = JobEnd(Action.finish, JobStatus.cancelled, "cancelled before the solve started")
CANCELLED_WHILE_RUNNING = "cancelled while running"


def job_end(ended: api.Result | Exception, stop: Stop | None, limit: float | None, memory: str) -> JobEnd:
    """The end of a job whose solve returned or raised ``ended``, after the worker's ``stop`` (None: none).

    In this order: a lost job is dropped; a job of a bunch that was not started goes back to the queue (or ends
    cancelled if that was the stop); a refused problem, a failed import, the memory limit (``memory`` names
    it) and a solver that raised fail the job; a converged solve succeeds whatever stop crossed it; a stopping
    worker (or one handing back the rest of a bunch) hands the job back;
    a cancel ends it ``cancelled`` and the time limit ``failed``, both keeping the last
    iterate if the solver returned one; a crash is reported as such; any other returned solve ends by
    :data:`OUTCOMES`.
    """
    if stop is Stop.lost:
        return JobEnd(Action.drop)
    if isinstance(ended, NotStarted):
        return CANCELLED_BEFORE_START if stop is Stop.cancel else JobEnd(Action.release)
    failure = _failure(ended, memory)
    if failure is not None:
        return JobEnd(Action.finish, JobStatus.failed, failure)
    result = ended if api.is_solution(ended) else None
    if result is not None and result.status is api.SolveStatus.CONVERGED:
        return JobEnd(Action.finish, JobStatus.succeeded, None, result)
    if stop in (Stop.shutdown, Stop.handback):
        return JobEnd(Action.release)
    if stop is Stop.cancel:
        return JobEnd(Action.finish, JobStatus.cancelled, CANCELLED_WHILE_RUNNING, result)
    if stop is Stop.time_limit:
        status, error = OUTCOMES[api.SolveStatus.TIME_LIMIT]
        return JobEnd(Action.finish, status, error.format(limit=limit), result)
    if isinstance(ended, Crashed):
        return JobEnd(Action.crash, error=str(ended))
    if result is None:  # Killed without a stop: the worker kills a solve only after deciding why
        return JobEnd(Action.finish, JobStatus.failed, "solver error: the solve process was stopped without a reason")
    status, error = OUTCOMES[result.status]
    return JobEnd(Action.finish, status, None if error is None else error.format(
        solver_status=result.solver_status, message=result.message, limit=limit), result)


def _failure(ended: api.Result | Exception, memory: str) -> str | None:
    """The error of an end that fails the job whatever the worker's stop was; None for any other end."""
    if api.is_solution(ended) or isinstance(ended, (Killed, Crashed)):
        return None
    if isinstance(ended, api.ProblemError):
        return f"invalid problem: {ended.field}: {ended.reason}"
    if isinstance(ended, ImportFailed):
        return f"import failed: {ended}"
    if isinstance(ended, MemoryLimitExceeded):
        return f"memory limit of {memory} exceeded (MRS_MAX_JOB_MEMORY): {ended}"
    if isinstance(ended, ChildError):
        return f"solver error: {ended}"
    return f"solver error: {type(ended).__name__}: {ended}"
