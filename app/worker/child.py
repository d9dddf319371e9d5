"""Each solve runs in a child process the worker can stop at any moment, whatever the solver is doing.

The child (a fresh interpreter, multiprocessing's ``spawn``) receives a job over a pipe, then sends
each IPOPT iteration and the job's ``Result`` (or its error). Importing the solver takes a fresh
interpreter about 0.5 s, so a child that ended its job normally (a result, or a problem error) serves
the worker's next jobs too, up to ``JOBS_PER_CHILD``; one that was killed, ran out of memory or
raised is replaced, and the replacement starts at once so it is warm when the next job comes.
The worker asks a child to stop by a message (the next iteration callback returns True, so a
cancel keeps the last iterate) and kills it when it has not returned within ``STOP_GRACE_SECONDS``
(problem set-up, a long factorization, native code that hangs).
``RLIMIT_AS`` bounds the child's memory; the child dies with its worker (``PR_SET_PDEATHSIG``, which is
why it is the worker's direct child: a forkserver would outlive a SIGKILLed worker, and its children too).
"""

from __future__ import annotations

import ctypes
import logging
import multiprocessing
import os
import resource
import signal
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any, Callable

from solver import api

#: After asking the child to stop, wait this long for it to answer before killing it.
STOP_GRACE_SECONDS = 1.0
#: A child that answered (IPOPT stopped at an iteration) gets this long to send its last iterate.
STOPPING_GRACE_SECONDS = 10.0
#: A child serves at most this many jobs, then a fresh one takes over (bounds what a job can leave behind).
JOBS_PER_CHILD = 50
#: How often the worker looks at the pipe and asks ``check`` whether to stop.
TICK_SECONDS = 0.1
_PR_SET_PDEATHSIG = 1

log = logging.getLogger("mrs.worker")

class Killed(Exception):
    """The child was killed before it returned (the caller knows why: it asked)."""


class MemoryLimitExceeded(Exception):
    """The child ran out of its address-space limit."""


class ChildError(Exception):
    """The solver raised in the child (type name and message)."""


def _die_with_parent(parent: int) -> None:
    """SIGKILL this process when the worker dies (also if it died while this one was starting)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # not Linux: the worker still kills the child on its own exit paths
        pass
    if os.getppid() != parent:
        os._exit(1)


def _is_memory_error(exc: BaseException) -> bool:
    return isinstance(exc, MemoryError) or "bad_alloc" in str(exc)


def _child(conn: Connection, parent: int) -> None:
    """The child's body: for each job sent, limit memory, solve, send iterations and the outcome."""
    _die_with_parent(parent)
    api.preload()  # every numerical library mapped now: under the job's memory limit that could fail
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the worker decides when the solve stops
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):  # the worker is done with this child
            return
        if not isinstance(job, tuple):  # a stop that crossed the previous job's result in the pipe
            continue
        problem, method, options, memory_limit = job
        # the soft limit only, so that the next job can have its own
        soft = hard if not memory_limit else memory_limit if hard == resource.RLIM_INFINITY else min(memory_limit, hard)
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
        _solve_one(conn, problem, method, options)


def _solve_one(conn: Connection, problem: Any, method: str, options: dict[str, Any]) -> None:
    def on_iteration(info: api.IterationInfo) -> bool:
        conn.send(("iteration", info.to_dict()))
        if conn.poll():  # any message from the worker means stop
            conn.send(("stopping",))
            return True
        return False

    try:
        conn.send(("result", api.solve(problem, method, options, on_iteration=on_iteration)))
    except api.ProblemError as exc:
        conn.send(("problem_error", exc.field, exc.reason))
    except BaseException as exc:  # noqa: BLE001 - reported to the worker, which fails the job
        conn.send(("memory", str(exc)) if _is_memory_error(exc) else ("error", type(exc).__name__, str(exc)))


def solve(problem: Any, method: str, options: dict[str, Any], on_iteration: Callable[[api.IterationInfo], Any],
          check: Callable[[], bool], memory_limit: int | None = None) -> api.Result:
    """Solve in a child; ``check`` is asked every tick whether to stop (then: stop message, kill after a grace).

    Raises :class:`Killed`, :class:`MemoryLimitExceeded`, :class:`ChildError` or ``api.ProblemError``.
    """
    child = _take_spare()
    try:
        child.conn.send((problem, method, options, memory_limit))
    except (BrokenPipeError, OSError):  # the spare died while idle: start one for this job
        child.discard()
        child = _start_child()
        child.conn.send((problem, method, options, memory_limit))
    proc, ours = child.proc, child.conn
    log.info("job sent to solve process %d", proc.pid)
    stop_sent_at: float | None = None
    grace = STOP_GRACE_SECONDS
    healthy = False
    try:
        while True:
            if ours.poll(TICK_SECONDS):
                try:
                    message = ours.recv()
                except (EOFError, OSError):
                    message = None
                if message is not None:
                    kind, *payload = message
                    if kind == "iteration":
                        on_iteration(api.IterationInfo(**payload[0]))
                        continue
                    if kind == "stopping":
                        grace = STOPPING_GRACE_SECONDS
                        continue
                    healthy = kind in ("result", "problem_error")
                    return _outcome(kind, payload)
            if not proc.is_alive() and not ours.poll():
                proc.join()
                if stop_sent_at is not None:
                    raise Killed()
                code = proc.exitcode
                if memory_limit and code in (-signal.SIGSEGV, -signal.SIGABRT, -signal.SIGKILL, -signal.SIGBUS):
                    raise MemoryLimitExceeded(f"the solve process died ({_signal_name(code)})")
                raise ChildError(f"the solve process died ({_signal_name(code)})")
            now = time.monotonic()
            if stop_sent_at is None and check():
                stop_sent_at = now
                try:
                    ours.send("stop")
                except (BrokenPipeError, OSError):
                    pass
            elif stop_sent_at is not None and now - stop_sent_at >= grace:
                proc.kill()
                proc.join()
                raise Killed()
    finally:
        _give_back(child, healthy)


@dataclass
class _SolveProcess:
    """A child, the worker's end of its pipe, and how many jobs it has served."""

    proc: multiprocessing.process.BaseProcess
    conn: Connection
    served: int = 0

    def discard(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join()
        self.conn.close()


_spare: _SolveProcess | None = None


def _start_child() -> _SolveProcess:
    """A new child that imports the solver and waits for jobs."""
    ctx = multiprocessing.get_context("spawn")  # not fork: the worker has threads and open connections
    ours, theirs = ctx.Pipe()
    proc = ctx.Process(target=_child, args=(theirs, os.getpid()), daemon=True, name="mrs-solve")
    proc.start()
    theirs.close()
    return _SolveProcess(proc, ours)


def _take_spare() -> _SolveProcess:
    """The idle child (warm), or a new one."""
    global _spare
    taken, _spare = _spare, None
    if taken is not None and taken.proc.is_alive():
        return taken
    if taken is not None:
        taken.discard()
    return _start_child()


def _give_back(child: _SolveProcess, healthy: bool) -> None:
    """Keep a child that ended its job normally for the next one; replace any other at once."""
    global _spare
    child.served += 1
    if healthy and child.proc.is_alive() and child.served < JOBS_PER_CHILD:
        _spare = child
        return
    child.discard()
    _spare = _start_child()


def warm_up() -> None:
    """Start the idle child now, so the worker's first job does not wait for its imports."""
    global _spare
    if _spare is None:
        _spare = _start_child()


def stop_spare() -> None:
    """Stop the idle child (the worker calls this when it stops)."""
    global _spare
    if _spare is not None:
        child, _spare = _spare, None
        child.conn.close()  # the child's recv() ends and it returns
        child.proc.join(timeout=2.0)
        child.discard()


def _outcome(kind: str, payload: list[Any]) -> api.Result:
    if kind == "result":
        return payload[0]
    if kind == "problem_error":
        raise api.ProblemError(*payload)
    if kind == "memory":
        raise MemoryLimitExceeded(payload[0])
    raise ChildError(f"{payload[0]}: {payload[1]}")


def _signal_name(code: int | None) -> str:
    if code is not None and code < 0:
        return f"signal {signal.Signals(-code).name}"
    return f"exit code {code}"
