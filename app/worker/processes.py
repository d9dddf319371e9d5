"""Worker processes started and watched by `mrs serve` and `mrs worker --concurrency N`.

Each worker is a separate Python process running `mrs worker` (the solver never runs in the
API process), in its own session so a terminal's Ctrl-C reaches only the supervisor, which then
stops each worker with one SIGTERM (warm shutdown). A worker that dies is restarted.
"""

from __future__ import annotations

import os
import subprocess
import sys

from ..supervisor import Supervisor


def worker_command(log_level: str = "info") -> list[str]:
    return [sys.executable, "-m", "app.cli", "worker", "--concurrency", "1", "--parent-pid", str(os.getpid()),
            "--log-level", log_level]


class WorkerPool(Supervisor):
    """``n`` worker subprocesses against ``database_url``, restarted when they die."""

    label = "worker"

    def __init__(self, n: int, database_url: str, grace_seconds: float = 10.0,
                 log_level: str = "info") -> None:
        super().__init__(n, grace_seconds + 10.0)
        self.log_level = log_level
        self.database_url = database_url
        self.grace_seconds = grace_seconds
        # Inherited: the thread settings `mrs` made (app.cli.THREAD_ENV), which each worker's own `mrs` makes again.
        self.env = {**os.environ, "MRS_DATABASE_URL": database_url}
        if n > 1:  # several workers share the cores: each solves a job's groups one after the other
            self.env.setdefault("MRS_GROUP_PROCESSES", "1")

    def popen(self) -> subprocess.Popen:
        return subprocess.Popen(worker_command(self.log_level), env=self.env, start_new_session=True)
