"""Child processes of one command that `mrs serve` and `mrs worker --concurrency N` start and watch: each runs in its
own session (a terminal's Ctrl-C reaches only the supervisor, which stops them with one SIGTERM each), and one that
dies is restarted after a backoff (0.5 s doubling to 30 s). Subclasses say how to start one (:meth:`popen`) and how
long one may take to stop (:attr:`stop_seconds`)."""

from __future__ import annotations

import logging
import signal
import subprocess
import threading
import time

log = logging.getLogger("mrs.supervisor")


class Supervisor:
    """``n`` subprocesses, restarted when they die; ``start()``, then ``stop()``."""

    #: What one child is, for the log ("worker", "API process").
    label = "process"

    def __init__(self, n: int, stop_seconds: float) -> None:
        self.n = n
        #: Seconds a child has after SIGTERM before it is killed.
        self.stop_seconds = stop_seconds
        self.procs: list[subprocess.Popen | None] = [None] * n
        self._stopping = threading.Event()
        self._watch: threading.Thread | None = None
        self._restarts = [0] * n

    def popen(self) -> subprocess.Popen:
        """Start one child (in its own session)."""
        raise NotImplementedError

    def _spawn(self, slot: int) -> subprocess.Popen:
        proc = self.popen()
        log.info("%s slot %d: started pid %d", self.label, slot, proc.pid)
        self.procs[slot] = proc
        return proc

    def start(self) -> "Supervisor":
        for slot in range(self.n):
            self._spawn(slot)
        self._watch = threading.Thread(target=self._watch_loop, name=f"mrs-{self.label}-supervisor", daemon=True)
        self._watch.start()
        return self

    def _watch_loop(self) -> None:
        while not self._stopping.wait(1.0):
            for slot, proc in enumerate(self.procs):
                if proc is not None and proc.poll() is not None and not self._stopping.is_set():
                    self._restarts[slot] += 1
                    delay = min(30.0, 0.5 * 2 ** min(self._restarts[slot], 6))
                    log.warning("%s slot %d: pid %d exited with %s; restarting in %.1f s",
                                self.label, slot, proc.pid, proc.returncode, delay)
                    self.procs[slot] = None
                    if self._stopping.wait(delay):
                        return
                    self._spawn(slot)

    def request_stop(self) -> None:
        """Make wait() return (from a signal handler); stop() then stops the children."""
        self._stopping.set()

    def stop(self) -> None:
        """SIGTERM every child, wait up to :attr:`stop_seconds`, then SIGKILL the rest."""
        self._stopping.set()
        live = [p for p in self.procs if p is not None and p.poll() is None]
        for proc in live:
            try:
                proc.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + self.stop_seconds
        for proc in live:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s pid %d did not stop; killing it", self.label, proc.pid)
                proc.kill()
                proc.wait()
        if self._watch is not None:
            self._watch.join(timeout=2)

    def wait(self) -> None:
        """Block until stop() or request_stop()."""
        while not self._stopping.wait(0.5):
            pass
