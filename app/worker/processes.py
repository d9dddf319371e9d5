"""Worker processes started and watched by `mrs serve` and `mrs worker --concurrency N`.

Each worker is a separate Python process running `mrs worker` (the solver never runs in the
API process), in its own session so a terminal's Ctrl-C reaches only the supervisor, which then
stops each worker with one SIGTERM (warm shutdown). A worker that dies is restarted.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time

log = logging.getLogger("mrs.supervisor")

def worker_command(log_level: str = "info") -> list[str]:
    return [sys.executable, "-m", "app.cli", "worker", "--concurrency", "1", "--parent-pid", str(os.getpid()),
            "--log-level", log_level]


class WorkerPool:
    """``n`` worker subprocesses against ``database_url``, restarted when they die."""

    def __init__(self, n: int, database_url: str, grace_seconds: float = 10.0,
                 log_level: str = "info") -> None:
        self.n = n
        self.log_level = log_level
        self.database_url = database_url
        self.grace_seconds = grace_seconds
        # Inherited: the thread settings `mrs` made (app.cli.THREAD_ENV), which each worker's own `mrs` makes again.
        self.env = {**os.environ, "MRS_DATABASE_URL": database_url}
        if n > 1:  # several workers share the cores: each solves a job's groups one after the other
            self.env.setdefault("MRS_GROUP_PROCESSES", "1")
        self.procs: list[subprocess.Popen | None] = [None] * n
        self._stopping = threading.Event()
        self._watch: threading.Thread | None = None
        self._restarts = [0] * n

    def _spawn(self, slot: int) -> subprocess.Popen:
        proc = subprocess.Popen(worker_command(self.log_level), env=self.env, start_new_session=True)
        log.info("worker slot %d: started pid %d", slot, proc.pid)
        self.procs[slot] = proc
        return proc

    def start(self) -> "WorkerPool":
        for slot in range(self.n):
            self._spawn(slot)
        self._watch = threading.Thread(target=self._watch_loop, name="mrs-supervisor", daemon=True)
        self._watch.start()
        return self

    def _watch_loop(self) -> None:
        while not self._stopping.wait(1.0):
            for slot, proc in enumerate(self.procs):
                if proc is not None and proc.poll() is not None and not self._stopping.is_set():
                    self._restarts[slot] += 1
                    delay = min(30.0, 0.5 * 2 ** min(self._restarts[slot], 6))
                    log.warning("worker slot %d: pid %d exited with %s; restarting in %.1f s",
                                slot, proc.pid, proc.returncode, delay)
                    self.procs[slot] = None
                    if self._stopping.wait(delay):
                        return
                    self._spawn(slot)

    def request_stop(self) -> None:
        """Make wait() return (from a signal handler); stop() then stops the workers."""
        self._stopping.set()

    def stop(self) -> None:
        """SIGTERM every worker, wait for the grace period (plus a margin), then SIGKILL the rest."""
        self._stopping.set()
        live = [p for p in self.procs if p is not None and p.poll() is None]
        for proc in live:
            try:
                proc.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + self.grace_seconds + 10.0
        for proc in live:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("worker pid %d did not stop; killing it", proc.pid)
                proc.kill()
                proc.wait()
        if self._watch is not None:
            self._watch.join(timeout=2)

    def wait(self) -> None:
        """Block until stop() (used by `mrs worker --concurrency N`)."""
        while not self._stopping.wait(0.5):
            pass
