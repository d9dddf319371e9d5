"""End to end: a real `mrs serve` process (API + worker subprocess) on a free port with a fresh SQLite file."""

from __future__ import annotations

import csv
import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from solver import api

from harness import CANCELLABLE_JOB, MEDIUM_JOB, SMALL_JOB, ServiceProcess, finished_job, wait_for

pytestmark = pytest.mark.slow

#: A dynamic solve of a few seconds (long enough to be caught running).
def _torque_balance(problem: dict, result: dict) -> float:
    """Largest |sum_m r F + reserve - tau| over the result's time points, with the data interpolated there."""
    t_data = np.asarray(problem["time"])
    t = np.asarray(result["time"])
    r = np.asarray(problem["moment_arms"])  # [N, D, M]
    tau = np.asarray(problem["joint_torques"])  # [N, D]
    force = np.asarray(result["tendon_forces"])  # [T, M]
    reserve = np.asarray(result["reserve_torques"])  # [T, D]
    r_t = np.stack([[np.interp(t, t_data, r[:, d, m]) for m in range(r.shape[2])] for d in range(r.shape[1])])
    tau_t = np.stack([np.interp(t, t_data, tau[:, d]) for d in range(tau.shape[1])], axis=1)
    muscle_torque = np.einsum("dmt,tm->td", r_t, force)
    assert np.allclose(muscle_torque, result["muscle_torques"], atol=1e-3 * np.abs(tau).max())
    return float(np.max(np.abs(muscle_torque + reserve - tau_t)) / np.abs(tau).max())


def _check_physics(problem: dict, result: dict, frames: int | None) -> None:
    muscles = len(problem["muscles"])
    t = np.asarray(result["time"])
    assert result["muscles"] == [m["name"] for m in problem["muscles"]] and result["dofs"] == problem["dofs"]
    if frames is not None:
        assert t.shape == (frames,)
    for key in ("activations", "tendon_forces"):
        assert np.asarray(result[key]).shape == (t.size, muscles), key
    a = np.asarray(result["activations"])
    assert a.min() >= -1e-6 and a.max() <= 1 + 1e-6
    if result.get("excitations") is not None:
        e = np.asarray(result["excitations"])
        assert e.shape == (t.size, muscles) and e.min() >= -1e-6 and e.max() <= 1 + 1e-6
    fmax = np.array([m["max_isometric_force"] for m in problem["muscles"]])
    force = np.asarray(result["tendon_forces"])
    # The De Groote 2016 passive curve dips slightly below zero under the optimal fiber length.
    assert np.all(force.min(axis=0) >= -0.02 * fmax) and np.all(force.max(axis=0) <= 2.0 * fmax)
    assert _torque_balance(problem, result) < 0.02


@pytest.fixture
def service(tmp_path: Path):
    service = ServiceProcess(f"sqlite:///{tmp_path / 'fresh.db'}", tmp_path / "serve.log", workers=1).start()
    yield service
    service.stop(timeout=30)


def test_served_static_and_dynamic_jobs_succeed_with_consistent_muscle_states(service: ServiceProcess) -> None:
    problem = api.example(n_frames=61, muscles=6)
    with service.client() as client:
        static = client.post("/jobs", json={"problem": problem, "method": "static"})
        dynamic = client.post("/jobs", json={"problem": problem, "method": "fiber-length-implicit",
                                             "options": {"mesh_intervals": 40}})
        assert static.status_code == dynamic.status_code == 202
        for response, frames in ((static, 61), (dynamic, None)):
            job = finished_job(client, response.json()["id"], 120)
            assert job["status"] == "succeeded", job["error"]
            assert job["attempts"] == 1 and job["started_at"] and job["finished_at"] and job["progress"]
            result = client.get(f"/jobs/{job['id']}/result").json()
            assert result["converged"] and result["method"] == job["method"]
            _check_physics(problem, result, frames)
        dyn = client.get(f"/jobs/{dynamic.json()['id']}/result").json()
        # the worker stores the trust report with the result, so static optimization never runs in the API
        stored = {check["name"]: check for check in dyn["report"]["checks"]}
        assert stored["static_agreement"]["value"] is not None
        assert client.get(f"/jobs/{dynamic.json()['id']}/report").json()["verdict"] == dyn["report"]["verdict"]
        assert np.asarray(dyn["excitations"]).shape == np.asarray(dyn["activations"]).shape
        rows = list(csv.DictReader(io.StringIO(
            client.get(f"/jobs/{static.json()['id']}/result", params={"format": "csv"}).text)))
        assert len(rows) == 61 * 6
        health = client.get("/health").json()
        assert health["workers_active"] == 1 and health["queue"]["succeeded"] == 2


def test_serve_on_postgresql_runs_a_job(postgres_url: str, tmp_path: Path) -> None:
    problem = api.example(n_frames=21, muscles=3)
    with ServiceProcess(postgres_url, tmp_path / "serve-pg.log", workers=1) as service, service.client() as client:
        assert client.get("/health").json()["database"] == "postgresql"
        job_id = client.post("/jobs", json={"problem": problem, "method": "static"}).json()["id"]
        job = finished_job(client, job_id, 120)
        assert job["status"] == "succeeded"
        _check_physics(problem, client.get(f"/jobs/{job['id']}/result").json(), 21)


def test_cancel_through_the_api_stops_a_running_job(service: ServiceProcess) -> None:
    with service.client() as client:
        job_id = client.post("/jobs", json=CANCELLABLE_JOB).json()["id"]
        wait_for(lambda: client.get(f"/jobs/{job_id}").json()["progress"], 60, 0.05, "IPOPT iterations")
        assert client.post(f"/jobs/{job_id}/cancel").json()["cancel_requested"]
        job = finished_job(client, job_id, 120)
        assert job["status"] == "cancelled" and job["error"] == "cancelled while running"
        result = client.get(f"/jobs/{job_id}/result").json()
        assert result["status"] == "stopped" and result["solver_status"] == "User_Requested_Stop"


def test_serve_restarts_a_killed_worker_and_its_job_is_retried(service: ServiceProcess) -> None:
    with service.client() as client:
        job_id = client.post("/jobs", json=MEDIUM_JOB).json()["id"]
        wait_for(lambda: client.get(f"/jobs/{job_id}").json()["progress"], 60, 0.02, "IPOPT iterations")
        (worker,) = client.get("/health").json()["workers"]
        assert worker["current_job_id"] == job_id and worker["pid"] != service.pid
        assert b"OPENBLAS_NUM_THREADS=1" in Path(f"/proc/{worker['pid']}/environ").read_bytes().split(b"\0")
        os.kill(worker["pid"], signal.SIGKILL)  # the solver runs in that process, not in the API
        job = finished_job(client, job_id, 120)
        assert job["status"] == "succeeded" and job["attempts"] == 2
        pids = {w["pid"] for w in client.get("/health").json()["workers"]}
        assert len(pids - {worker["pid"]}) == 1  # the supervisor started a replacement


def test_demo_command_prints_a_summary_of_a_real_result(service: ServiceProcess) -> None:
    done = subprocess.run([sys.executable, "-m", "app.cli", "demo", "--server", service.url, "--timeout", "120"],
                          capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "succeeded" in done.stdout and "peak activation" in done.stdout and "vasti_r" in done.stdout  # the leg


def test_restart_of_the_service_loses_no_job(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'restart.db'}"
    log = tmp_path / "serve.log"
    ids: list[str] = []
    for stop_signal in (signal.SIGTERM, signal.SIGKILL):  # a clean stop, then a crash
        service = ServiceProcess(url, log, workers=1).start()
        with service.client() as client:
            long_id = client.post("/jobs", json=MEDIUM_JOB).json()["id"]
            ids.append(long_id)
            ids += [client.post("/jobs", json=SMALL_JOB).json()["id"]
                    for _ in range(4)]
            wait_for(lambda long_id=long_id: client.get(f"/jobs/{long_id}").json()["status"] == "running",
                     60, 0.05, "running")
        service.stop(stop_signal, timeout=60)
        assert not service.alive()
    service = ServiceProcess(url, log, workers=1).start()
    try:
        with service.client() as client:
            listed = client.get("/jobs", params={"limit": 100}).json()
            assert listed["total"] == len(ids) and {j["id"] for j in listed["items"]} == set(ids)
            jobs = [finished_job(client, job_id, 180) for job_id in ids]
        assert [j["status"] for j in jobs] == ["succeeded"] * len(ids), [j["error"] for j in jobs]
    finally:
        service.stop(timeout=30)
        time.sleep(0)  # the crashed service's orphaned worker stops by itself (parent gone)
