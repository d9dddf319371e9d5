"""Independent groups solved at once, one forked process each, when the machine has cores to spare.

CasADi holds the GIL while IPOPT runs, so threads would solve one group at a time; a forked child inherits the
loaded libraries and the checked problem and builds its own NLP, so it solves its group exactly as the parent
would (the same floats: the result comes back pickled). The parent relays the children's iterations to the
progress callback as one run (iterations summed, objectives summed, the largest infeasibility) and, when the
callback asks to stop, tells every child, which stops at its next iteration with its last iterate. A group that
ends stopped, at the time limit or in error stops the others, as the sequential run would not go on. Each child
dies with its parent (Linux ``PR_SET_PDEATHSIG``), so a killed solve leaves no orphan.

Forking is safe only from a process with a single thread; :func:`can_fork` says whether this one is.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import traceback
from multiprocessing.connection import Connection, wait
from typing import Any, Callable

from ..result import Result, SolveStatus
from .progress import IterationInfo, ProgressCallback

#: Statuses of a group after which the others are stopped (as the sequential run stops after it).
ENDING = (SolveStatus.STOPPED, SolveStatus.TIME_LIMIT, SolveStatus.ERROR)
_PR_SET_PDEATHSIG = 1

Solve = Callable[[Any, Any, ProgressCallback | None], Result]


def can_fork() -> bool:
    """Whether this process may fork children to solve groups: a POSIX fork and no other Python thread."""
    return hasattr(os, "fork") and sys.platform != "darwin" and threading.active_count() == 1


def usable_cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _die_with_parent(parent: int) -> None:
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:
        os._exit(1)


def _child(conn: Connection, parent: int, solve: Solve, part: Any, settings: Any) -> None:
    """A group's solve in a forked child: iterations and the result (or the exception) sent to the parent."""
    _die_with_parent(parent)

    def on_iteration(info: IterationInfo) -> bool:
        conn.send(("iteration", info))
        return conn.poll()  # any message from the parent means stop

    try:
        conn.send(("result", solve(part, settings, on_iteration)))
    except BaseException as exc:  # noqa: BLE001 - the parent re-raises it
        try:
            conn.send(("raise", exc))
        except Exception:  # noqa: BLE001 - an exception that does not pickle
            conn.send(("raise", RuntimeError(f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}")))
    finally:
        conn.close()


class _Running:
    """One child solving group ``index``, and its latest iteration."""

    def __init__(self, index: int, pid: int, conn: Connection) -> None:
        self.index, self.pid, self.conn = index, pid, conn
        self.latest: IterationInfo | None = None
        self.exitcode: int | None = None

    def join(self) -> int:
        """Reap the child; its exit code (negative: the signal that ended it)."""
        if self.exitcode is None:
            _, status = os.waitpid(self.pid, 0)
            self.exitcode = os.waitstatus_to_exitcode(status)
        return self.exitcode

    def kill(self) -> None:
        if self.exitcode is None:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.join()

    def stop(self) -> None:
        try:
            self.conn.send("stop")
        except (BrokenPipeError, OSError):
            pass


def solve_parallel(parts: list[tuple[Any, Any]], solve: Solve, processes: int,
                   on_iteration: ProgressCallback | None = None) -> list[Result | None]:
    """``solve(part, settings, callback)`` for every (part, settings) in ``parts``, at most ``processes`` at a
    time in forked children (call only when :func:`can_fork`); the results in the order of ``parts`` (None for a
    group not started because an earlier one ended the run). A child's exception is raised here; a child that
    dies raises RuntimeError."""
    results: list[Result | None] = [None] * len(parts)
    done_iterations, done_objective = 0, 0.0
    waiting = list(range(len(parts)))
    running: dict[Connection, _Running] = {}
    stopping = False

    def start(index: int) -> None:
        ours, theirs = multiprocessing.Pipe()
        part, settings = parts[index]
        parent = os.getpid()
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()  # not multiprocessing.Process: a worker's solve process is daemonic, which forbids it
        if pid == 0:
            code = 0
            try:
                ours.close()
                _child(theirs, parent, solve, part, settings)
            except BaseException:  # noqa: BLE001 - never return into the parent's code
                code = 1
            finally:
                os._exit(code)
        theirs.close()
        running[ours] = _Running(index, pid, ours)

    def stop_all() -> None:
        nonlocal stopping
        stopping = True
        waiting.clear()
        for child in running.values():
            child.stop()

    try:
        while waiting and len(running) < processes:
            start(waiting.pop(0))
        while running:
            for conn in wait(list(running)):
                child = running[conn]
                try:
                    kind, payload = conn.recv()
                except (EOFError, OSError):
                    del running[conn]
                    raise RuntimeError(f"the solve of group {child.index + 1} ended without an answer "
                                       f"(exit code {child.join()})") from None
                if kind == "iteration":
                    child.latest = payload
                    if on_iteration is not None and not stopping:
                        latest = [c.latest for c in running.values() if c.latest is not None]
                        info = IterationInfo(iteration=done_iterations + sum(i.iteration for i in latest),
                                             objective=done_objective + sum(i.objective for i in latest),
                                             infeasibility=max(i.infeasibility for i in latest))
                        if on_iteration(info):
                            stop_all()
                    continue
                del running[conn]
                conn.close()
                child.join()
                if kind == "raise":
                    raise payload
                results[child.index] = payload
                done_iterations += payload.stats.iterations
                done_objective += payload.objective
                if payload.status in ENDING and not stopping:
                    stop_all()
                if waiting and not stopping:
                    start(waiting.pop(0))
    finally:
        for child in running.values():
            child.kill()
            child.conn.close()
    return results
