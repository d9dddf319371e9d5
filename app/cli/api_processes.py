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
import socket
import subprocess
import sys
import threading

from ..supervisor import Supervisor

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


class ApiProcesses(Supervisor):
    """``n`` API subprocesses accepting on ``sock``, restarted when they die."""

    label = "API process"

    def __init__(self, n: int, sock: socket.socket, database_url: str, log_level: str = "info",
                 access_log: bool = False) -> None:
        super().__init__(n, STOP_SECONDS)
        self.sock = sock
        self.command = api_command(sock.fileno(), database_url, log_level, access_log)

    def popen(self) -> subprocess.Popen:
        return subprocess.Popen(self.command, pass_fds=(self.sock.fileno(),), start_new_session=True)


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
