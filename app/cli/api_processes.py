"""The extra API processes of `mrs serve`, each serving on the listening socket of the `mrs serve` that started it.

One Python process runs its requests on one core at a time (the GIL), so under load they queue behind each other
while another core is free. `mrs serve` binds the socket, serves on it itself, and starts N-1 more API processes
that accept connections on the same socket (the kernel gives each new connection to one of them). They share
nothing but the database, which holds everything ``/health`` and ``/metrics`` report, so every process answers
alike. As the workers do, each runs in its own session (a terminal's Ctrl-C reaches only the parent, which stops
them with SIGTERM), is restarted when it dies, and stops by itself when its parent is gone.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time

log = logging.getLogger("mrs.supervisor")

#: Seconds an API process has to finish its requests after SIGTERM before it is killed.
STOP_SECONDS = 10.0


def default_count() -> int:
    """API processes when none is configured: one per core, at most 4 (requests are short; more would only
    multiply the database connections)."""
    return max(1, min(os.cpu_count() or 1, 4))


def api_command(fd: int, database_url: str, log_level: str, access_log: bool) -> list[str]:
    """The command of one extra API process: `mrs serve` on the inherited socket ``fd``, without workers."""
    command = [sys.executable, "-m", "app.cli", "serve", "--api-socket-fd", str(fd), "--parent-pid", str(os.getpid()),
               "--database-url", database_url, "--log-level", log_level, "--no-worker"]
    return command + (["--access-log"] if access_log else [])


class ApiProcesses:
    """``n`` API subprocesses accepting on ``sock``, restarted when they die."""

    def __init__(self, n: int, sock: socket.socket, database_url: str, log_level: str = "info",
                 access_log: bool = False) -> None:
        self.n = n
        self.sock = sock
        self.command = api_command(sock.fileno(), database_url, log_level, access_log)
        self.procs: list[subprocess.Popen | None] = [None] * n
        self._stopping = threading.Event()
        self._watch: threading.Thread | None = None
        self._restarts = [0] * n

    def _spawn(self, slot: int) -> None:
        proc = subprocess.Popen(self.command, pass_fds=(self.sock.fileno(),), start_new_session=True)
        log.info("API process slot %d: started pid %d", slot, proc.pid)
        self.procs[slot] = proc

    def start(self) -> "ApiProcesses":
        for slot in range(self.n):
            self._spawn(slot)
        self._watch = threading.Thread(target=self._watch_loop, name="mrs-api-supervisor", daemon=True)
        self._watch.start()
        return self

    def _watch_loop(self) -> None:
        while not self._stopping.wait(1.0):
            for slot, proc in enumerate(self.procs):
                if proc is not None and proc.poll() is not None and not self._stopping.is_set():
                    self._restarts[slot] += 1
                    delay = min(30.0, 0.5 * 2 ** min(self._restarts[slot], 6))
                    log.warning("API process slot %d: pid %d exited with %s; restarting in %.1f s",
                                slot, proc.pid, proc.returncode, delay)
                    self.procs[slot] = None
                    if self._stopping.wait(delay):
                        return
                    self._spawn(slot)

    def stop(self) -> None:
        """SIGTERM every API process (each finishes its requests), wait up to :data:`STOP_SECONDS`, kill the rest."""
        self._stopping.set()
        live = [p for p in self.procs if p is not None and p.poll() is None]
        for proc in live:
            try:
                proc.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + STOP_SECONDS
        for proc in live:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("API process pid %d did not stop; killing it", proc.pid)
                proc.kill()
                proc.wait()
        if self._watch is not None:
            self._watch.join(timeout=2)


def stop_with_parent(parent_pid: int, stop: threading.Event, request_exit) -> threading.Thread:  # noqa: ANN001
    """A daemon thread calling ``request_exit()`` once ``parent_pid`` is no longer this process's parent (it died,
    e.g. SIGKILLed, so nobody would stop this one), checking every second until ``stop`` is set."""

    def watch() -> None:
        while not stop.wait(1.0):
            if os.getppid() != parent_pid:
                log.warning("API process %d: parent %d is gone; stopping", os.getpid(), parent_pid)
                request_exit()
                return

    thread = threading.Thread(target=watch, name="mrs-parent-watch", daemon=True)
    thread.start()
    return thread
