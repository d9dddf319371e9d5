"""Each solve runs in a child process the worker can stop at any moment, and that may die at any moment.

The child (a fresh interpreter, multiprocessing's ``spawn``) receives a job over a pipe, then sends
each IPOPT iteration and the job's ``Result`` (or its error). Importing the solver takes a fresh
interpreter about 0.5 s, so the worker's :class:`SolveProcesses` keeps one warm child: a child that ended its
job normally (a result, or a problem error) serves the worker's next jobs too, up to ``JOBS_PER_CHILD``; one that
was killed, died, ran out of memory or raised is replaced at once, so that a warm one waits for the next job.
The worker asks a child to stop by a message (the next iteration callback returns True, so a
cancel keeps the last iterate) and kills it when it has not answered within ``STOP_GRACE_SECONDS``
(problem set-up, native code that hangs), or ``ITERATING_GRACE_SECONDS`` once it has reported an
iteration (it answers at its next one, which a loaded machine can delay beyond a second).
A child that dies on its own (the out-of-memory killer's SIGKILL, a segfault in MUMPS, ``os._exit`` in a native
library) is noticed within a tick, by the end of file on its pipe or by its exit, and raises :class:`Crashed`.
``RLIMIT_AS`` bounds the child's memory; an allocation that fails in Python or C++ reports itself, and a death by
a signal or an exit code counts as a memory failure when the child's address space, sampled every tick from
``/proc``, was last seen within ``NEAR_LIMIT`` of the limit (a SIGKILL never is: ``RLIMIT_AS`` does not send it).
The child dies with its worker (``PR_SET_PDEATHSIG``, which is why it is the worker's direct child: a forkserver
would outlive a SIGKILLed worker, and its children too). It runs ``MRS_SOLVE_NICE`` steps of niceness below its
worker, in a session of its own whose autogroup has that niceness too, so that on a machine shared with the API the
scheduler serves requests before solves.
"""

from __future__ import annotations

import ctypes
import dataclasses
import logging
import multiprocessing
import os
import resource
import signal
import time
import traceback
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any, Callable, Iterable, Iterator

import orjson

from solver import api

#: After asking the child to stop, wait this long for it to answer before killing it.
STOP_GRACE_SECONDS = 1.0
#: The same, once the child has reported an IPOPT iteration: it answers at its next iteration callback.
ITERATING_GRACE_SECONDS = 3.0
#: A child that answered (IPOPT stopped at an iteration) gets this long to send its last iterate.
STOPPING_GRACE_SECONDS = 10.0
#: A child serves at most this many jobs, then a fresh one takes over (bounds what a job can leave behind; a fresh
#: child costs about a second of CPU for its imports, which must stay small beside the jobs it serves).
JOBS_PER_CHILD = 1000
#: The child passes on at most one IPOPT iteration per this many seconds (and the last one before its answer): the
#: worker writes progress every ``MRS_PROGRESS_SECONDS`` anyway, and a message per iteration of a 10 ms job costs more
#: than the job.
ITERATION_MESSAGE_SECONDS = 0.05
#: How often the worker looks at the pipe, samples the child's address space and asks ``check`` whether to stop.
TICK_SECONDS = 0.1
#: A child that dies with its address space last seen above this share of the memory limit ran out of memory.
NEAR_LIMIT = 0.8
#: What a signal that ends a solve process most likely means (shown in the job's error).
SIGNAL_CAUSES = {
    signal.SIGKILL: "out of memory?",
    signal.SIGSEGV: "a crash in native code",
    signal.SIGABRT: "an abort in native code",
    signal.SIGBUS: "a bad memory access in native code",
}
_PR_SET_PDEATHSIG = 1

log = logging.getLogger("mrs.worker")


class Killed(Exception):
    """The child was stopped by the worker before it returned (the caller knows why: it asked)."""


class Crashed(Exception):
    """The child died on its own before it returned; the message says how (signal or exit code)."""

    def __init__(self, exitcode: int | None) -> None:
        super().__init__(describe_exit(exitcode))
        self.exitcode = exitcode


class MemoryLimitExceeded(Exception):
    """The child ran out of its address-space limit."""


class ChildError(Exception):
    """The solver raised in the child (type name and message)."""


class NotStarted(Exception):
    """A job of a bunch that its solve process did not start (the worker asked it to skip the job, or the process
    died, was stopped or failed before): the job goes back to the queue."""


@dataclass(frozen=True)
class Job:
    """What a solve process needs of a job."""

    #: the problem (or calibration request), or its JSON text, which the solve process parses
    problem: Any
    method: str
    options: dict[str, Any]
    kind: str = "solve"


def describe_exit(exitcode: int | None, guess: bool = True) -> str:
    """How a solve process ended, for a job's error: "... was killed by signal 9 (SIGKILL: out of memory?)".

    ``guess``: add what the signal most likely means (:data:`SIGNAL_CAUSES`)."""
    if exitcode is None:
        return "the solve process vanished"
    if exitcode >= 0:
        return f"the solve process exited with code {exitcode}"
    number = -exitcode
    try:
        sig: signal.Signals | None = signal.Signals(number)
    except ValueError:
        sig = None
    verb = "was killed by" if sig in (signal.SIGKILL, signal.SIGTERM) else "died of"
    name = sig.name if sig else "an unnamed signal"
    cause = SIGNAL_CAUSES.get(sig) if sig and guess else None
    return f"the solve process {verb} signal {number} ({name}{': ' + cause if cause else ''})"


def died_of_memory(exitcode: int | None, address_space: int | None, memory_limit: int | None) -> bool:
    """Whether a solve process that died before it answered ran out of its memory limit.

    ``address_space`` is the child's last sampled size: near the limit, a death by SIGSEGV, SIGABRT or SIGBUS (native
    code that did not check an allocation) or an exit (a Fortran runtime's) is a memory failure; a SIGKILL never is,
    as ``RLIMIT_AS`` does not send one."""
    if not memory_limit or not address_space or exitcode == -signal.SIGKILL:
        return False
    return address_space >= NEAR_LIMIT * memory_limit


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


def lower_priority(increment: int) -> int:
    """Add ``increment`` to this process's niceness (so that a solve leaves the CPU to the API); the new niceness.

    With Linux's autogroups (``/proc/sys/kernel/sched_autogroup_enabled``) niceness orders only the processes of
    one session, and sessions share the CPU equally: the worker's session would get as much as the API's,
    whatever the solve's niceness. So the child takes a session of its own and gives it the same niceness."""
    if increment <= 0:
        return os.nice(0)
    try:
        niceness = os.nice(increment)
    except OSError:  # a sandbox that refuses it: solve at the worker's priority
        return os.nice(0)
    _nice_own_autogroup(niceness)
    return niceness


def _nice_own_autogroup(niceness: int) -> None:
    """Put this process in a new session, whose autogroup then gets ``niceness`` (nothing without autogroups)."""
    try:
        os.setsid()
    except OSError:  # a session leader already
        pass
    try:
        with open("/proc/self/autogroup", "w") as autogroup:
            autogroup.write(str(niceness))
    except OSError:  # not Linux, autogroups off, or refused
        pass


def _child(conn: Connection, parent: int, nice: int = 0, group_processes: int = 1) -> None:
    """The child's body: for each bunch of jobs sent, solve them one after the other, each under its memory limit,
    sending iterations and each job's outcome."""
    _die_with_parent(parent)
    lower_priority(nice)  # before the imports: they take a core for half a second too
    api.preload()  # every numerical library mapped now: under the job's memory limit that could fail
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the worker decides when the solve stops
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    pending: list[tuple] = []  # a bunch that arrived while the one before was ending (read by its _Stops)
    while True:
        try:
            message = pending.pop() if pending else conn.recv()
        except (EOFError, OSError):  # the worker is done with this child
            return
        if not _is_bunch(message):  # a stop that crossed its bunch's end
            continue
        _, bunch, jobs = message
        stops = _Stops(conn, bunch, pending)
        for index, (problem, method, options, memory_limit, kind) in enumerate(jobs):
            stops.current = index
            # the first job starts as it arrives (a stop reaches it in its callback, or the worker kills it after
            # the grace), as a single job always has; a later one not started yet is skipped
            if index and stops.read():  # the worker asked to skip it
                if index not in stops.answered:
                    conn.send(("skipped", index))
                continue
            # the stored JSON text is parsed here, before the job's memory limit (a problem sent parsed was
            # unpickled before it too): the limit is for the solve
            if isinstance(problem, bytes):
                try:
                    problem = orjson.loads(problem)
                except Exception as exc:  # noqa: BLE001 - reported to the worker, which fails the job
                    conn.send(("error", index, type(exc).__name__, str(exc)))
                    continue
            # the soft limit only, so that the next job can have its own
            soft = (hard if not memory_limit else memory_limit if hard == resource.RLIM_INFINITY
                    else min(memory_limit, hard))
            resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
            _solve_one(conn, stops, index, problem, method, options, kind, group_processes)


def _is_bunch(message: Any) -> bool:
    """Whether a message from the worker is a bunch of jobs to solve (any other one is a stop)."""
    return isinstance(message, tuple) and bool(message) and message[0] == "bunch"


class _Stops:
    """The child's view of the worker's stop messages for one bunch: ``("stop", bunch, index)`` stops job ``index``
    if it is running, or skips it if it has not started (answered ``("skipped", index)`` at once, so that the worker
    can hand it back while the current job goes on).

    Once every job of the bunch is answered the worker may send the next bunch while this one is still stepping
    over its skipped jobs: that message goes to ``pending`` for the child's loop, and nothing after it is read
    here (it belongs to the next bunch)."""

    def __init__(self, conn: Connection, bunch: int, pending: list[tuple] | None = None) -> None:
        self.conn = conn
        self.bunch = bunch
        self.pending = [] if pending is None else pending
        self.current = 0
        self.asked: set[int] = set()
        self.answered: set[int] = set()

    def read(self) -> bool:
        """Read the worker's waiting messages (up to a next bunch); whether the current job is to stop."""
        while not self.pending and self.conn.poll():
            try:
                message = self.conn.recv()
            except (EOFError, OSError):  # the worker is gone: stop
                return True
            if _is_bunch(message):
                self.pending.append(message)
                break
            if not (isinstance(message, tuple) and message[:2] == ("stop", self.bunch)):
                continue  # a stop of an earlier bunch
            index = message[2]
            self.asked.add(index)
            if index > self.current and index not in self.answered:
                self.answered.add(index)
                self.conn.send(("skipped", index))
        return self.current in self.asked


def _solve_one(conn: Connection, stops: _Stops, index: int, problem: Any, method: str, options: dict[str, Any],
               kind: str = "solve", group_processes: int = 1) -> None:
    """Solve job ``index`` of a bunch; its messages: iterations (at most one per ``ITERATION_MESSAGE_SECONDS``, the
    first after as long, so that a quick job sends only its answer), phases the solver announces before its first
    iteration (a compile), ``stopping`` and one answer that carries the last iteration."""
    newest: list[api.IterationInfo] = []  # the newest iteration (not passed on yet when ``unsent``)
    unsent = [False]
    sent_at = [time.monotonic()]

    def on_iteration(info: api.IterationInfo) -> bool:
        now = time.monotonic()
        newest[:] = [info]
        unsent[0] = True
        if now - sent_at[0] >= ITERATION_MESSAGE_SECONDS:
            conn.send(("iteration", index, info.to_dict()))
            unsent[0] = False
            sent_at[0] = now
        if stops.read():
            conn.send(("stopping", index))
            return True
        return False

    def last() -> dict[str, Any] | None:
        return newest[0].to_dict() if newest and unsent[0] else None

    def on_phase(text: str) -> None:
        conn.send(("phase", index, text))

    try:
        with api.listening_to_phases(on_phase):
            _solve_kind(conn, index, problem, method, options, kind, group_processes, on_iteration, last)
    except api.ProblemError as exc:
        conn.send(("problem_error", index, exc.field, exc.reason))
    except BaseException as exc:  # noqa: BLE001 - reported to the worker, which fails the job
        conn.send(("memory", index, str(exc)) if _is_memory_error(exc)
                  else ("error", index, type(exc).__name__, str(exc)))


def _solve_kind(conn: Connection, index: int, problem: Any, method: str, options: dict[str, Any], kind: str,
                group_processes: int, on_iteration: Callable[[api.IterationInfo], bool],
                last: Callable[[], dict[str, Any] | None]) -> None:
    """Solve job ``index`` as its kind asks (a calibration, or a solve with its trust report) and send the answer
    with the last iteration not passed on yet."""
    if kind == "calibration":  # the stored request, with the job's time limit
        limit = {"max_wall_time": options.get("max_wall_time")} if options.get("max_wall_time") else {}
        request = api.parse_calibration({**problem, "options": {**(problem.get("options") or {}), **limit}})
        calibration = with_reports(api.calibrate(request, on_iteration=on_iteration))
        conn.send(("result", index, calibration, last()))
        return
    data, settings = api.validate(problem, method, options)
    # every iteration of a small NLP is not needed: at most one per ITERATION_MESSAGE_SECONDS is passed on
    result = with_report(api.solve_checked(data, settings, on_iteration=api.SparseProgress(on_iteration),
                                           group_processes=group_processes), data)
    conn.send(("result", index, result, last()))


def with_report(result: api.Result, data: api.GaitData) -> api.Result:
    """The result with its trust report in ``extra`` (made here, beside the solve, from the same checked problem:
    it never runs in the API process, and a dynamic result's own static solution spares it a second solve)."""
    try:
        report = api.trust_report(result, data)
    except Exception:  # noqa: BLE001 - a report failure must not lose the result; the API makes one later
        log.error("trust report failed\n%s", traceback.format_exc())
        return result
    return dataclasses.replace(result, extra={**result.extra, "report": report})


def with_reports(calibration: api.Calibration) -> api.Calibration:
    """The calibration with every trial's trust report, made with the calibrated muscles."""
    results = tuple(with_report(result, data) for result, data in zip(calibration.results,
                                                                       calibration.calibrated_trials()))
    return dataclasses.replace(calibration, results=results)


#: What :meth:`_SolveProcess.receive` returns once the pipe is at its end or the child has exited.
_GONE = object()


@dataclass
class _SolveProcess:
    """A child, the worker's end of its pipe, and how many jobs it has served."""

    proc: multiprocessing.process.BaseProcess
    conn: Connection
    served: int = 0

    @classmethod
    def start(cls, nice: int = 0, group_processes: int = 1) -> "_SolveProcess":
        """A new child that imports the solver and waits for jobs, ``nice`` steps below the worker's priority,
        solving up to ``group_processes`` independent groups of a job at once."""
        ctx = multiprocessing.get_context("spawn")  # not fork: the worker has threads and open connections
        ours, theirs = ctx.Pipe()
        proc = ctx.Process(target=_child, args=(theirs, os.getpid(), nice, group_processes), daemon=True,
                           name="mrs-solve")
        proc.start()
        theirs.close()
        return cls(proc, ours)

    def receive(self, timeout: float) -> Any:
        """The child's next message; None when none came within ``timeout``; ``_GONE`` once the child is gone.

        At end of file ``poll()`` answers True for ever and ``recv()`` raises, so both mean gone; so does an exited
        child whose pipe stays empty (a process it started may hold the pipe open)."""
        if not self.conn.poll(timeout):
            return None if self.proc.is_alive() or self.conn.poll(0) else _GONE
        try:
            return self.conn.recv()
        except (EOFError, OSError):
            return _GONE

    def ask_to_stop(self, bunch: int, index: int) -> None:
        """Ask the child to stop job ``index`` of bunch ``bunch`` (or to skip it if it has not started)."""
        try:
            self.conn.send(("stop", bunch, index))
        except (BrokenPipeError, OSError):  # gone already: the next receive() says so
            pass

    def exitcode(self) -> int | None:
        """The exit code of a child whose pipe ended (killed if it lingers on without its pipe)."""
        self.proc.join(timeout=STOP_GRACE_SECONDS)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        return self.proc.exitcode

    def address_space(self) -> int | None:
        """The child's virtual memory size in bytes (what ``RLIMIT_AS`` limits); None if it cannot be read."""
        try:
            with open(f"/proc/{self.proc.pid}/status", "rb") as status:
                for line in status:
                    if line.startswith(b"VmSize:"):
                        return int(line.split()[1]) * 1024
        except (OSError, ValueError, IndexError):
            pass
        return None

    def discard(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join()
        self.conn.close()


@dataclass
class _Watch:
    """What the worker knows about the job a child is solving (the current one of its bunch) while it waits."""

    child: _SolveProcess
    memory_limit: int | None
    stop_sent_at: float | None = None
    iterating: bool = False
    stopping: bool = False
    sampled_at: float = 0.0
    address_space: int | None = None

    def next_job(self) -> None:
        """The child has moved on to the bunch's next job."""
        self.stop_sent_at, self.iterating, self.stopping = None, False, False

    @property
    def grace(self) -> float:
        """How long after the stop message the child may take to answer and then to return."""
        if self.stopping:
            return STOPPING_GRACE_SECONDS
        return ITERATING_GRACE_SECONDS if self.iterating else STOP_GRACE_SECONDS

    def sample(self, now: float) -> None:
        if self.memory_limit and now - self.sampled_at >= TICK_SECONDS:
            self.sampled_at = now
            self.address_space = self.child.address_space() or self.address_space

    def death(self) -> Exception:
        """The exception for a child that is gone before it answered."""
        code = self.child.exitcode()
        if self.stop_sent_at is not None:
            return Killed()
        if died_of_memory(code, self.address_space, self.memory_limit):
            in_use = f"{self.address_space / 2**20:.0f} MiB"
            return MemoryLimitExceeded(f"{describe_exit(code, guess=False)} with {in_use} of address space in use")
        return Crashed(code)


class SolveProcesses:
    """A worker's solve processes: one warm child at a time, reused for jobs that ended normally, else replaced.

    ``start()`` it when the worker starts (the first job then does not wait for the solver's imports) and
    ``stop()`` it when the worker stops; :meth:`solve` runs one job in the warm child.
    """

    def __init__(self, jobs_per_child: int = JOBS_PER_CHILD, nice: int = 0, group_processes: int = 1) -> None:
        self.jobs_per_child = jobs_per_child
        #: Niceness the children add to the worker's (``MRS_SOLVE_NICE``): the API stays responsive under load.
        self.nice = nice
        #: Independent groups of a job a child solves at once (``MRS_GROUP_PROCESSES``).
        self.group_processes = group_processes
        self._spare: _SolveProcess | None = None
        self._bunches = 0  # the number of the last bunch sent (stop messages name it)

    def start(self) -> None:
        """Start the warm child now, if there is none."""
        if self._spare is None:
            self._spare = _SolveProcess.start(self.nice, self.group_processes)

    def stop(self) -> None:
        """Stop the warm child: its ``recv()`` ends and it returns; killed if it has not within 2 s."""
        child, self._spare = self._spare, None
        if child is not None:
            child.conn.close()
            child.proc.join(timeout=2.0)
            child.discard()

    def solve(self, problem: Any, method: str, options: dict[str, Any],
              on_iteration: Callable[[api.IterationInfo], Any], check: Callable[[], bool],
              memory_limit: int | None = None, kind: str = "solve",
              on_phase: Callable[[str], Any] = lambda text: None) -> api.Result:
        """Solve in a child; ``check`` is asked every tick whether to stop (then: stop message, kill after a grace).

        Raises :class:`Killed`, :class:`Crashed`, :class:`MemoryLimitExceeded`, :class:`ChildError` or
        ``api.ProblemError``.
        """
        ((_, ended),) = self.solve_many([Job(problem, method, options, kind)], on_iteration, check,
                                        memory_limit=memory_limit, on_phase=on_phase)
        if isinstance(ended, BaseException):
            raise ended
        return ended

    def solve_many(self, jobs: list[Job], on_iteration: Callable[[api.IterationInfo], Any],
                   check: Callable[[], bool], on_start: Callable[[int], Any] = lambda index: None,
                   skips: Callable[[], Iterable[int]] = tuple, memory_limit: int | None = None,
                   on_phase: Callable[[str], Any] = lambda text: None) -> Iterator[tuple[int, Any]]:
        """Solve ``jobs`` one after the other in one child, sent in one message (a bunch); yields each job's index and
        its result, or the exception it ended with, as each ends (all of them, once each).

        ``on_start(index)`` is called as a job becomes the current one (its iterations go to ``on_iteration``, the
        phases its solver announces to ``on_phase``, and ``check`` is asked about it); ``skips()``, asked every
        tick, names jobs not to start (they end :class:`NotStarted` unless the child had started them: then they
        are stopped). After the child died, was killed or a job raised in it, the jobs it had not started end
        :class:`NotStarted`."""
        self._bunches += 1
        bunch = self._bunches
        child = self._send(("bunch", bunch, [(j.problem, j.method, j.options, memory_limit, j.kind) for j in jobs]))
        if len(jobs) == 1:
            log.info("job sent to solve process %d", child.proc.pid)
        else:
            log.info("%d jobs sent to solve process %d", len(jobs), child.proc.pid)
        watch = _Watch(child, memory_limit)
        ended: set[int] = set()
        asked: set[int] = set()
        current = 0
        healthy = True
        try:
            on_start(0)
            while len(ended) < len(jobs):
                message = child.receive(TICK_SECONDS)
                if message is _GONE:
                    healthy = False
                    death = watch.death()
                    for index in range(len(jobs)):
                        if index not in ended:
                            ended.add(index)
                            yield index, death if index == current else NotStarted()
                    return
                if message is not None:
                    kind, index, *payload = message
                    if kind == "iteration":
                        watch.iterating = True
                        on_iteration(api.IterationInfo(**payload[0]))
                    elif kind == "phase":
                        on_phase(payload[0])
                    elif kind == "stopping":
                        watch.stopping = True
                    else:
                        if kind == "result" and payload[1] is not None:
                            on_iteration(api.IterationInfo(**payload[1]))
                        healthy = healthy and kind in ("result", "problem_error", "skipped")
                        ended.add(index)
                        yield index, _outcome(kind, payload)
                        if index == current:
                            while current in ended and current < len(jobs) - 1:
                                current += 1
                            if current not in ended:
                                watch.next_job()
                                on_start(current)
                        if not healthy:  # a job raised in the child: the ones it has not started go elsewhere
                            for other in range(current + 1, len(jobs)):
                                if other not in asked:
                                    asked.add(other)
                                    child.ask_to_stop(bunch, other)
                        continue
                now = time.monotonic()
                watch.sample(now)
                for other in skips():
                    if other not in asked and other not in ended and other != current:
                        asked.add(other)
                        child.ask_to_stop(bunch, other)
                if watch.stop_sent_at is None:
                    if check():
                        watch.stop_sent_at = now
                        asked.add(current)
                        child.ask_to_stop(bunch, current)
                elif now - watch.stop_sent_at >= watch.grace:
                    log.info("solve process %d did not stop within %g s of being asked; killed", child.proc.pid,
                             watch.grace)
                    healthy = False
                    child.discard()
                    for index in range(len(jobs)):
                        if index not in ended:
                            ended.add(index)
                            yield index, Killed() if index == current else NotStarted()
                    return
        finally:
            self._give_back(child, healthy)

    def _send(self, job: tuple) -> _SolveProcess:
        """The warm child (or a new one) with ``job`` sent to it."""
        child, self._spare = self._spare, None
        if child is not None and child.proc.is_alive():
            try:
                child.conn.send(job)
                return child
            except (BrokenPipeError, OSError):  # it died while idle
                pass
        if child is not None:
            child.discard()
        child = _SolveProcess.start(self.nice, self.group_processes)
        child.conn.send(job)
        return child

    def _give_back(self, child: _SolveProcess, healthy: bool) -> None:
        """Keep a child that ended its job normally for the next one; replace any other at once."""
        child.served += 1
        if healthy and child.proc.is_alive() and child.served < self.jobs_per_child:
            self._spare = child
            return
        child.discard()
        self._spare = _SolveProcess.start(self.nice, self.group_processes)


def _outcome(kind: str, payload: list[Any]) -> Any:
    """A job's result, or the exception it ended with, from the child's answer."""
    if kind == "result":
        return payload[0]
    if kind == "skipped":
        return NotStarted()
    if kind == "problem_error":
        return api.ProblemError(*payload)
    if kind == "memory":
        return MemoryLimitExceeded(payload[0])
    return ChildError(f"{payload[0]}: {payload[1]}")
