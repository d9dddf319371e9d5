"""OpenSim in and out through a real `mrs serve`: .sto export, results on the frames, the problem route,
multipart import jobs (OpenSim in the worker's fresh interpreter) one at a time or as a batch of trials, and
`mrs submit` end to end."""

from __future__ import annotations

import csv
import importlib.util
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.client import Client
from solver import api
from solver.io.opensim import run_fresh_python

from harness import ServiceProcess, finished_job
from shared_data import SHARED_DATA, load_shared

pytestmark = pytest.mark.slow
needs_opensim = pytest.mark.skipif(importlib.util.find_spec("opensim") is None,
                                   reason="OpenSim's Python package is not installed (pip install '.[opensim]')")
OPENSIM = SHARED_DATA.parent / "opensim"
GAIT10 = {"model": OPENSIM / "Models/Gait10dof18musc/subject01.osim",
          "ik": OPENSIM / "Pipelines/Gait10dof18musc/OutputReference/IK/subject01_walk_IK.mot",
          "id": OPENSIM / "Pipelines/Gait10dof18musc/OutputReference/ID/Results/subject01_walk_ID.sto"}
_G2392 = OPENSIM / "Pipelines/Gait2392_Simbody"
GAIT2392 = {"model": _G2392 / "OutputReference/subject01_simbody.osim",
            "ik": _G2392 / "OutputReference/subject01_walk1_ik.mot",
            "id": _G2392 / "OutputReference/ResultsInverseDynamics/InverseDynamicsOutput.sto",
            "grf": _G2392 / "subject01_walk1_grf.mot", "external_loads": _G2392 / "subject01_walk1_grf.xml"}
LEG = api.example("synthetic-leg")


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("opensim-io")
    with ServiceProcess(f"sqlite:///{folder / 'mrs.db'}", folder / "serve.log", workers=1).start() as running:
        yield running


@pytest.fixture(scope="module")
def dynamic_job(service) -> str:
    with service.client() as client:
        job = client.post("/jobs", json={"problem": LEG, "method": "tendon-force-implicit",
                                         "options": {"mesh_intervals": 60}}).json()
        assert finished_job(client, job["id"], 300)["status"] == "succeeded"
    return job["id"]


def test_methods_say_whether_import_is_available(service):
    with service.client() as client:
        assert client.get("/methods").json()["opensim_import"] is api.opensim_available()


def test_result_at_frames_is_on_the_problem_frames_and_balances_the_torques(service, dynamic_job):
    with service.client() as client:
        grid = client.get(f"/jobs/{dynamic_job}/result").json()
        frames = client.get(f"/jobs/{dynamic_job}/result", params={"at": "frames"}).json()
        problem = client.get(f"/jobs/{dynamic_job}/problem").json()
    assert len(grid["time"]) == 2 * 60 + 1 and problem == LEG
    assert frames["time"] == LEG["time"] and frames["sampled_at"] == "frames"
    forces, reserves = np.array(frames["tendon_forces"]), np.array(frames["reserve_torques"])
    torque = np.einsum("tdm,tm->td", np.array(LEG["moment_arms"]), forces) + reserves
    tau = np.array(LEG["joint_torques"])
    # the resampled forces still balance the data's torques (to the mesh accuracy of 60 intervals)
    assert np.max(np.abs(torque - tau)) < 0.02 * np.max(np.abs(tau))
    # the grid and the frames share t = 0 and t = end: the same values there
    assert np.allclose(np.array(frames["activations"])[[0, -1]], np.array(grid["activations"])[[0, -1]])


def _opensim_table(path: Path) -> dict:
    """The file as OpenSim's own TimeSeriesTable reads it (in a fresh interpreter: no casadi there)."""
    code = ("import json, sys, opensim; t = opensim.TimeSeriesTable(sys.argv[1]); "
            "print(json.dumps({'labels': list(t.getColumnLabels()), 'rows': t.getNumRows(), "
            "'first': [t.getDependentColumnAtIndex(i)[0] for i in range(t.getNumColumns())]}))")
    done = run_fresh_python(["-c", code, str(path)], timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("table", ["states", "activations", "reserves"])
def test_sto_export_is_a_storage_file_of_the_result(service, dynamic_job, table, tmp_path):
    with service.client() as client:
        response = client.get(f"/jobs/{dynamic_job}/result", params={"format": "sto", "table": table,
                                                                     "at": "frames"})
        frames = client.get(f"/jobs/{dynamic_job}/result", params={"at": "frames"}).json()
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/plain")
    assert f'filename="{dynamic_job}-{table}-frames.sto"' in response.headers["content-disposition"]
    path = tmp_path / f"{table}.sto"
    path.write_text(response.text)
    labels, time, matrix, _header = api.read_sto(path)
    np.testing.assert_allclose(time, LEG["time"], rtol=5e-12, atol=0)  # times to 12 significant digits
    assert "\n0.011\t" in response.text and repr(LEG["time"][1]) == "0.011000000000000001"
    if table == "activations":
        assert labels == frames["muscles"] and np.array_equal(matrix, np.array(frames["activations"]))
    if table == "states":
        assert labels[:2] == ["/forceset/hamstrings_r/activation", "/forceset/hamstrings_r/normalized_tendon_force"]
    if api.opensim_available():
        read = _opensim_table(path)
        assert read["labels"] == labels and read["rows"] == len(time)
        assert np.allclose(read["first"], matrix[0])


def test_export_refusals_name_the_parameter(service, dynamic_job):
    with service.client() as client:
        wrong = client.get(f"/jobs/{dynamic_job}/result", params={"format": "sto", "table": "dofs"})
        unknown = client.get(f"/jobs/{dynamic_job}/result", params={"format": "sto", "table": "nope"})
        missing = client.get("/jobs/0123/problem")
    assert wrong.status_code == 422 and wrong.json()["detail"][0]["field"] == "table"
    assert unknown.status_code == 422 and missing.status_code == 404


def _mrs(*args: str, env: dict | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    """`mrs ARGS` against the open test service (no API key from the environment)."""
    base = {k: v for k, v in os.environ.items() if k != "MRS_API_KEY"}
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env={**base, **(env or {})})


def test_mrs_submit_waits_shows_progress_and_writes_the_result(service, tmp_path):
    problem = tmp_path / "leg.json"
    assert _mrs("example", "synthetic-leg", "-o", str(problem)).returncode == 0
    out = tmp_path / "result.json"
    done = _mrs("submit", str(problem), "--method", "fiber-length-implicit", "--option", "mesh_intervals=50",
                "--server", service.url, "--wait", "--at-frames", "-o", str(out))
    assert done.returncode == 0, done.stderr
    assert "succeeded" in done.stderr and "iteration" in done.stderr and "objective" in done.stderr
    result = json.loads(out.read_text())
    assert result["converged"] and result["time"] == LEG["time"]
    assert np.max(np.abs(result["reserve_torques"])) < 0.05


def test_mrs_submit_prints_the_services_refusal(service, tmp_path):
    problem = tmp_path / "bad.json"
    problem.write_text(json.dumps({**LEG, "muscles": [{**LEG["muscles"][0], "optimal_fiber_length": -1}]
                                   + LEG["muscles"][1:]}))
    done = _mrs("submit", str(problem), "--method", "static", "--server", service.url)
    assert done.returncode == 2
    assert "error: problem.muscles[0].optimal_fiber_length: must be positive" in done.stderr


def _upload(paths: dict[str, Path]) -> dict:
    return {role: (Path(path).name, Path(path).read_bytes()) for role, path in paths.items()}


@needs_opensim
@pytest.mark.shared_data
def test_import_job_imports_in_the_worker_then_solves(service):
    if not OPENSIM.is_dir():
        pytest.skip(f"the shared OpenSim files are not at {OPENSIM}")
    reference = load_shared("gait10dof18musc_walk_r.json")
    start, end = reference["gait_events"]["right_heel_strike"]
    with service.client() as client:
        response = client.post("/jobs/import", files=_upload(GAIT10),
                               data={"method": "static", "side": "r", "options": "{}", "start": start, "end": end})
        assert response.status_code == 202, response.text
        job = finished_job(client, response.json()["id"], 300)
        assert job["status"] == "succeeded", job["error"]
        assert job["problem"] == {"name": "subject01_walk_IK", "frames": len(reference["time"]), "dofs": 3,
                                  "muscles": len(reference["muscles"])}
        problem = client.get(f"/jobs/{job['id']}/problem").json()
    assert problem["dofs"] == reference["dofs"]
    assert np.allclose(problem["moment_arms"], reference["moment_arms"], rtol=1e-6, atol=1e-9)
    assert np.allclose(problem["joint_torques"], reference["joint_torques"], rtol=1e-6, atol=1e-6)


@needs_opensim
@pytest.mark.shared_data
def test_import_job_with_ground_reactions_gets_joint_loads_and_metabolics(service):
    if not OPENSIM.is_dir():
        pytest.skip(f"the shared OpenSim files are not at {OPENSIM}")
    options = {"passive_fiber_forces": False, "joint_loads": ["knee_r"], "metabolics": ["bhargava2004"]}
    with service.client() as client:
        response = client.post("/jobs/import", files=_upload(GAIT2392),
                               data={"method": "static", "side": "both", "options": json.dumps(options)})
        assert response.status_code == 202, response.text
        job = finished_job(client, response.json()["id"], 600)
        assert job["status"] == "succeeded", job["error"]
        result = client.get(f"/jobs/{job['id']}/result").json()
        report = client.get(f"/jobs/{job['id']}/report").json()
        csv_text = client.get(f"/jobs/{job['id']}/result", params={"format": "csv", "table": "metabolics"}).text
        loads_csv = client.get(f"/jobs/{job['id']}/result", params={"format": "csv", "table": "joint_loads"}).text
        loads_sto = client.get(f"/jobs/{job['id']}/result", params={"format": "sto", "table": "joint_loads"}).text
        plots = client.get(f"/ui/jobs/{job['id']}/plots.json").json()
        page = client.get(f"/ui/jobs/{job['id']}").text
    assert result["metabolics"]["body_mass"] == pytest.approx(72.6, abs=0.05)
    assert 2.0 <= result["metabolics"]["bhargava2004"]["mean_rate_per_kg"] <= 4.5
    knee = result["joint_loads"]["joints"]["knee_r"]
    assert 2.0 <= knee["peak_force_bw"] <= 5.0
    assert any(c["name"] == "knee_contact" and c["verdict"] == "ok" for c in report["checks"])
    assert any(c["name"] == "metabolic_rate" for c in report["checks"])
    assert csv_text.splitlines()[0] == "time,muscle,bhargava2004_rate"
    assert loads_csv.splitlines()[0].startswith("time,joint,fx,fy,fz,mx,my,mz")
    assert "knee_r_fx" in loads_sto and "endheader" in loads_sto
    assert plots["joint_loads"]["joints"]["knee_r"]["peak_force_bw"] == knee["peak_force_bw"]
    assert plots["metabolics"]["models"]["bhargava2004"]["mean_rate_per_kg"] > 0
    assert "table=joint_loads" in page and "table=metabolics_bhargava2004" in page


@needs_opensim
@pytest.mark.shared_data
def test_import_errors_fail_the_job_with_the_importers_reason(service, tmp_path):
    if not OPENSIM.is_dir():
        pytest.skip(f"the shared OpenSim files are not at {OPENSIM}")
    with service.client() as client:
        response = client.post("/jobs/import", files=_upload(GAIT10),
                               data={"method": "static", "dofs": "hip_flexion_r,knee_angel_r"})
        job = finished_job(client, response.json()["id"], 300)
        problem = client.get(f"/jobs/{job['id']}/problem")
    assert job["status"] == "failed" and job["error"].startswith("import failed: dofs: ")
    assert "knee_angel_r" in job["error"] and "/tmp" not in job["error"]
    assert problem.status_code == 409 and "not imported" in problem.json()["detail"]


def test_import_form_is_checked_before_queueing(service, tmp_path):
    model = tmp_path / "m.osim"
    model.write_text("<OpenSimDocument/>")
    files = _upload({"model": model, "ik": model, "id": model})
    with service.client() as client:
        bad_options = client.post("/jobs/import", files=files, data={"method": "static", "options": "{oops"})
        bad_method = client.post("/jobs/import", files=files, data={"method": "simplex"})
        no_emg = client.post("/jobs/import", files=files, data={"method": "static", "emg_map": "EMG1=soleus_r"})
    if not api.opensim_available():
        assert bad_options.status_code == 501 and "opensim" in bad_options.json()["detail"]
        return
    assert bad_options.status_code == 422 and bad_options.json()["detail"][0]["field"] == "options"
    assert bad_method.status_code == 422 and bad_method.json()["detail"][0]["field"] == "method"
    assert no_emg.status_code == 422 and no_emg.json()["detail"][0]["field"] == "emg_map"


@needs_opensim
@pytest.mark.shared_data
def test_a_batch_of_two_imported_trials_succeeds_and_its_zip_holds_both(service, tmp_path):
    if not OPENSIM.is_dir():
        pytest.skip(f"the shared OpenSim files are not at {OPENSIM}")
    reference = load_shared("gait10dof18musc_walk_r.json")
    start, end = reference["gait_events"]["right_heel_strike"]
    trials = [{"ik": GAIT10["ik"], "id": GAIT10["id"], "name": "walk-r", "side": "r", "start": start, "end": end},
              {"ik": GAIT10["ik"], "id": GAIT10["id"], "name": "walk-l", "side": "l"}]
    with Client(service.url) as client:
        batch = client.import_opensim_batch(GAIT10["model"], trials, "static", name="subject01")
        assert batch.total == 2 and [job.name for job in batch.jobs] == ["walk-r", "walk-l"]
        batch = client.wait(batch, timeout=600, poll=0.2, progress=None)
        assert batch.status == "succeeded", [job.error for job in batch.jobs]
        right, left = (client.http.get(f"/jobs/{job.id}/problem").json() for job in batch.jobs)
        archive = client.batch_results(batch, tmp_path / "study")
    assert right["dofs"] == reference["dofs"] and len(right["time"]) == len(reference["time"])
    assert np.allclose(right["moment_arms"], reference["moment_arms"], rtol=1e-6, atol=1e-9)
    assert left["dofs"] == ["hip_flexion_l", "knee_angle_l", "ankle_angle_l"] and left["name"] == "walk-l"
    assert {"001-walk-r/result.json", "002-walk-l/result.json", "002-walk-l/activations.sto"} <= set(
        archive.namelist())
    rows = list(csv.DictReader(io.StringIO(archive.read("trials.csv").decode())))
    assert {row["trial"] for row in rows} == {"001-walk-r", "002-walk-l"}
    assert (tmp_path / "study" / "001-walk-r" / "muscles.csv").is_file()


@needs_opensim
@pytest.mark.shared_data
def test_mrs_submit_with_ik_and_id_repeated_is_one_batch_of_imports(service, tmp_path):
    if not OPENSIM.is_dir():
        pytest.skip(f"the shared OpenSim files are not at {OPENSIM}")
    model, ik, id_file = (str(GAIT10[role]) for role in ("model", "ik", "id"))
    out = tmp_path / "study"
    done = _mrs("submit", "--model", model, "--ik", ik, "--id", id_file, "--ik", ik, "--id", id_file,
                "--method", "static", "--start", "0.6", "--end", "1.0", "--server", service.url, "--poll", "0.2",
                "-o", f"{out}/")
    assert done.returncode == 0, done.stderr
    assert done.stderr.splitlines()[0].endswith("queued: static on 2 trials")
    assert sorted(p.name for p in out.iterdir()) == ["001-subject01_walk_IK", "002-subject01_walk_IK", "batch.json",
                                                     "trials.csv"]
    uneven = _mrs("submit", "--model", model, "--ik", ik, "--id", id_file, "--ik", ik, "--method", "static",
                  "--server", service.url)
    assert uneven.returncode == 2 and uneven.stderr.strip() == "error: id: give one --id per trial (2 --ik), got 1"
