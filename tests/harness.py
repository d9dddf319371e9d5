"""Real service and worker processes for the tests and the benchmark (no mocks: subprocesses on loopback)."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator

import httpx

from app.store.models import FINISHED
from solver import api

#: Short leases and quick polling so failure tests finish in seconds.
FAST_ENV = {
    "MRS_LEASE_SECONDS": "2.0",
    "MRS_HEARTBEAT_SECONDS": "0.3",
    "MRS_SWEEP_SECONDS": "0.3",
    "MRS_POLL_SECONDS": "0.05",
    "MRS_PROGRESS_SECONDS": "0.2",
    "MRS_SHUTDOWN_GRACE_SECONDS": "1.0",
}


#: A few muscles at a few frames, solved statically: the job that should simply succeed, quickly.
SMALL_JOB = {"problem": api.example(n_frames=21, muscles=3), "method": "static", "options": {}}
#: A dynamic solve of a few seconds over a couple of dozen iterations: long enough to be caught running, killed
#: or timed out, short enough to be the retry that succeeds. Cancels use the longer CANCELLABLE_JOB.
MEDIUM_JOB = {"problem": api.example(n_frames=401, muscles=6), "method": "fiber-length-implicit",
              "options": {"mesh_intervals": 2400, "transcription": "trapezoidal"}}
#: A job that needs several times MEDIUM_JOB's iterations (a constant initial guess on the same fine mesh), so a
#: cancel sent once it shows progress lands well before it converges.
CANCELLABLE_JOB = {"problem": api.example(n_frames=401, muscles=6), "method": "fiber-length-explicit",
                   "options": {"mesh_intervals": 2400, "transcription": "trapezoidal", "initial_guess": "constant"}}
#: A job whose IPOPT set-up alone lasts longer than any of the tests' waits (a Hermite-Simpson mesh twice as fine
#: as MEDIUM_JOB's): a stop while it shows no progress lands in set-up, before any iteration or callback.
SETUP_BOUND_JOB = {"problem": api.example(n_frames=401, muscles=6), "method": "fiber-length-implicit",
                   "options": {"mesh_intervals": 5000, "transcription": "hermite-simpson"}}


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate: Callable[[], Any], timeout: float, interval: float = 0.05, what: str = "condition") -> Any:
    """Poll ``predicate`` until it returns something truthy; raise TimeoutError after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(interval)


class _Process:
    """A child process with its output in a log file, stopped on exit."""

    def __init__(self, args: list[str], log_path: Path, env: dict[str, str]) -> None:
        self.args, self.log_path = args, Path(log_path)
        self.env = {**os.environ, **env}
        self.proc: subprocess.Popen | None = None

    def start(self) -> "_Process":
        self._log = open(self.log_path, "ab")
        self.proc = subprocess.Popen(self.args, env=self.env, stdout=self._log, stderr=subprocess.STDOUT)
        return self

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def send(self, signum: int) -> None:
        if self.alive():
            self.proc.send_signal(signum)

    def stop(self, signum: int = signal.SIGTERM, timeout: float = 30.0) -> int | None:
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signum)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def __enter__(self) -> "_Process":
        # ``with X(...).start() as x`` has started it already: a second start would leave the first
        # process running after the block (its port taken, nobody to stop it)
        return self if self.proc is not None else self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()


class ServiceProcess(_Process):
    """`mrs serve` on a free loopback port."""

    def __init__(self, database_url: str, log_path: Path, workers: int = 1, port: int | None = None,
                 env: dict[str, str] | None = None) -> None:
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        args = [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port", str(self.port),
                "--database-url", database_url, "--log-level", "warning"]
        args += ["--workers", str(workers)] if workers else ["--no-worker"]
        super().__init__(args, log_path, {**FAST_ENV, **(env or {})})

    def start(self, timeout: float = 60.0) -> "ServiceProcess":
        super().start()

        def ready() -> bool:
            if not self.alive():
                raise RuntimeError(f"mrs serve exited early:\n{self.log()}")
            try:
                return httpx.get(f"{self.url}/health", timeout=2).status_code == 200
            except httpx.HTTPError:
                return False

        wait_for(ready, timeout, 0.1, "the service to answer /health")
        return self

    def client(self, **kwargs: Any) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=30, **kwargs)

    def api_pids(self) -> list[int]:
        """The processes serving the API now: `mrs serve` itself and the extra API processes it started."""
        return [self.pid, *(pid for pid in child_pids(self.pid) if "--api-socket-fd" in command_line(pid))]

    def wait_api_processes(self, n: int, timeout: float = 60.0) -> list[int]:
        """Wait until ``n`` processes serve the API, each accepting connections (its event loop watches the
        listening socket: Linux's epoll fdinfo); their pids."""

        def accepting(pid: int) -> bool:
            if pid == self.pid:
                return True  # /health answered
            fd = re.search(r"--api-socket-fd (\d+)", command_line(pid))
            return fd is not None and int(fd.group(1)) in epoll_watched(pid)

        return wait_for(lambda: len(pids := self.api_pids()) == n and all(map(accepting, pids)) and pids,
                        timeout, 0.1, f"{n} API processes")


class WorkerProcess(_Process):
    """A standalone `mrs worker`."""

    def __init__(self, database_url: str, log_path: Path, env: dict[str, str] | None = None,
                 concurrency: int = 1) -> None:
        args = [sys.executable, "-m", "app.cli", "worker", "--concurrency", str(concurrency),
                "--database-url", database_url]
        super().__init__(args, log_path, {**FAST_ENV, **(env or {})})

    def solve_pids(self) -> list[int]:
        """The pids of the solve processes this worker sent its jobs to so far, in order (from its log)."""
        return [int(pid) for pid in re.findall(r"job sent to solve process (\d+)", self.log())]

    def solve_pid(self, nth: int = 1) -> int:
        """The pid of the solve process this worker sent its ``nth`` job to, waiting up to 60 s for that job."""
        return wait_for(lambda: len(pids := self.solve_pids()) >= nth and pids[nth - 1], 60, 0.02,
                        "the solve process")


def child_pids(pid: int) -> list[int]:
    """The pids of the processes whose parent is ``pid`` (Linux /proc)."""
    children = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    children.append(int(entry.name))
            except (OSError, IndexError, ValueError):
                pass  # gone meanwhile
    return children


def epoll_watched(pid: int) -> set[int]:
    """The file descriptors process ``pid``'s epoll instances watch (Linux /proc fdinfo)."""
    watched: set[int] = set()
    try:
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            try:
                if os.readlink(fd) == "anon_inode:[eventpoll]":
                    text = Path(f"/proc/{pid}/fdinfo/{fd.name}").read_text()
                    watched.update(int(n) for n in re.findall(r"tfd:\s*(\d+)", text))
            except OSError:
                pass
    except OSError:
        pass
    return watched


def command_line(pid: int) -> str:
    """Process ``pid``'s arguments joined by spaces ("" once it is gone)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def cpu_seconds(pid: int) -> float:
    """User plus system CPU time of process ``pid``, not of its children (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def finished_job(client: httpx.Client, job_id: str, timeout: float, interval: float = 0.1) -> dict:
    """Poll ``GET /jobs/{job_id}`` until the job has finished; its row."""
    return wait_for(lambda: (job := client.get(f"/jobs/{job_id}").json())["status"] in FINISHED and job,
                    timeout, interval, f"job {job_id}")


def long_polled_job(client: httpx.Client, job_id: str, timeout: float) -> dict:
    """Long-poll ``GET /jobs/{job_id}?wait=`` until the job has finished (as the Python client waits); its row."""
    deadline = time.monotonic() + timeout
    while (job := client.get(f"/jobs/{job_id}", params={"wait": 20}).json())["status"] not in FINISHED:
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:g} s waiting for job {job_id}")
    return job


@contextmanager
def keyed_app(db_url: str, **settings: Any) -> Iterator[tuple[Any, Any]]:
    """An in-process API (a ``TestClient``) on ``db_url`` with ``settings``, and a key store to create and revoke
    keys with."""
    from fastapi.testclient import TestClient

    from app.config import Settings
    from app.http.main import create_app
    from app.store.db import make_engine
    from app.store.keys import KeyStore

    engine = make_engine(db_url, pool_size=1)
    try:
        with TestClient(create_app(Settings(database_url=db_url, **settings))) as client:
            yield client, KeyStore(engine)
    finally:
        engine.dispose()


def bearer(token: str) -> dict[str, str]:
    """The Authorization header of an API key."""
    return {"Authorization": f"Bearer {token}"}
