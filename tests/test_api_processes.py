"""`mrs serve` with several API processes on one port: each answers, alike; a dead one is replaced; SIGTERM to
`mrs serve` stops every process it started, and an API process whose `mrs serve` was killed stops by itself."""

from __future__ import annotations

import os
import re
import signal
from pathlib import Path

import httpx
import pytest

from harness import SMALL_JOB, ServiceProcess, child_pids, finished_job, wait_for

pytestmark = pytest.mark.slow


def _descendants(pid: int) -> set[int]:
    found: set[int] = set()
    todo = [pid]
    while todo:
        for child in child_pids(todo.pop()):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def _alive(pid: int) -> bool:
    """Running (a zombie, dead but not yet reaped by its parent, is not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _answer(url: str, path: str) -> httpx.Response:
    """``path`` on a new connection (a kept-alive one stays with the process that accepted it)."""
    with httpx.Client(base_url=url, timeout=20) as client:
        return client.get(path)


def _claims(metrics: str) -> float:
    return float(re.search(r"^mrs_claims_total (\S+)$", metrics, re.M).group(1))


@pytest.fixture
def service(tmp_path: Path):
    service = ServiceProcess(f"sqlite:///{tmp_path / 'mrs.db'}", tmp_path / "serve.log", workers=1,
                             env={"MRS_API_PROCESSES": "2"}).start()
    yield service
    service.stop(timeout=30)


def test_each_api_process_answers_alike_and_sigterm_stops_every_process(service: ServiceProcess) -> None:
    pids = service.wait_api_processes(2)
    with service.client() as client:
        job = finished_job(client, client.post("/jobs", json=SMALL_JOB).json()["id"], 120)
    assert job["status"] == "succeeded"
    for frozen in pids:  # while one is stopped, the other accepts every new connection
        (serving,) = set(pids) - {frozen}
        os.kill(frozen, signal.SIGSTOP)
        try:
            health = _answer(service.url, "/health")
            metrics = _answer(service.url, "/metrics")
            result = _answer(service.url, f"/jobs/{job['id']}/result")
        finally:
            os.kill(frozen, signal.SIGCONT)
        assert health.status_code == 200 and health.json()["queue"]["succeeded"] == 1, serving
        assert health.json()["workers_active"] == 1
        assert metrics.status_code == 200 and _claims(metrics.text) == 1.0, serving  # counters live in the database
        assert result.status_code == 200 and result.json()["converged"], serving
    everyone = _descendants(service.pid)  # the extra API process, the worker, its solve process
    assert len(everyone) >= 3
    assert service.stop(signal.SIGTERM, timeout=30) == 0
    wait_for(lambda: not any(_alive(pid) for pid in everyone), 30, 0.1, "every process of `mrs serve` to stop")


def test_a_killed_api_process_is_replaced(service: ServiceProcess) -> None:
    (_, extra) = service.wait_api_processes(2)
    os.kill(extra, signal.SIGKILL)
    wait_for(lambda: extra not in service.api_pids(), 30, 0.1, "the killed API process to be reaped")
    (_, replacement) = service.wait_api_processes(2)
    os.kill(service.pid, signal.SIGSTOP)  # now only the replacement can answer
    try:
        assert _answer(service.url, "/health").status_code == 200
    finally:
        os.kill(service.pid, signal.SIGCONT)
    assert replacement != extra


def test_an_api_process_stops_when_its_serve_is_killed(service: ServiceProcess) -> None:
    (_, extra) = service.wait_api_processes(2)
    service.stop(signal.SIGKILL)
    wait_for(lambda: not _alive(extra), 30, 0.1, "the orphaned API process to stop")
