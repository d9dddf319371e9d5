"""The Python client (``app.client.Client``) and `mrs submit` of several files against a real `mrs serve` with one
worker: submit, batch, wait with progress, typed results that hold the torque balance, the batch's zip, cancel,
delete, OpenSim uploads, and refusals as one-line ``Refused`` errors."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from app.client import Batch, Client, Job, Refused, Result
from solver import api

from harness import ServiceProcess, wait_for

pytestmark = pytest.mark.slow

PROBLEM = api.example(n_frames=21, muscles=3)


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServiceProcess]:
    folder = tmp_path_factory.mktemp("client")
    with ServiceProcess(f"sqlite:///{folder / 'mrs.db'}", folder / "serve.log", workers=1) as service:
        yield service


@pytest.fixture
def client(service: ServiceProcess) -> Iterator[Client]:
    with Client(service.url) as client:
        yield client


def _trial(i: int) -> dict:
    problem = json.loads(json.dumps(PROBLEM))
    problem["name"] = f"walk-{i}"
    problem["joint_torques"] = [[v * (1 + 0.1 * i) for v in row] for row in problem["joint_torques"]]
    return problem


def test_submit_wait_and_a_typed_result_that_balances_the_torques(client: Client) -> None:
    seen: list[Job] = []
    job = client.wait(client.submit(PROBLEM, "static"), timeout=120, poll=0.1, progress=seen.append)
    assert job.status == "succeeded" and job.has_result and seen[-1] is job and seen[0].status == "queued"
    result = client.result(job)
    assert isinstance(result, Result) and result.converged and result.job_id == job.id
    n_points, n_muscles = len(PROBLEM["time"]), len(PROBLEM["muscles"])
    assert result.activations.shape == (n_points, n_muscles) and result.muscles == [
        m["name"] for m in PROBLEM["muscles"]]
    # the redundancy equation, from the problem's own moment arms: sum_m r F + R = ID torque
    arms = np.array(PROBLEM["moment_arms"])
    torque = np.einsum("tdm,tm->td", arms, result.tendon_forces) + result.reserve_torques
    np.testing.assert_allclose(torque, np.array(PROBLEM["joint_torques"]), atol=1e-5)


def test_to_dataframe_is_tidy_when_pandas_is_installed(client: Client) -> None:
    pd = pytest.importorskip("pandas", reason="pandas is not installed (to_dataframe is optional)")
    job = client.wait(client.submit(PROBLEM, "static"), timeout=120, poll=0.1, progress=None)
    result = client.result(job)
    frame = result.to_dataframe()
    assert isinstance(frame, pd.DataFrame) and len(frame) == result.time.size * len(result.muscles)
    np.testing.assert_array_equal(frame["activation" + "s"].to_numpy().reshape(result.activations.shape),
                                  result.activations)


def test_to_dataframe_without_pandas_says_how_to_get_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pandas", None)
    result = Result.from_json("x", {"time": [0.0], "muscles": ["m"], "dofs": ["d"], "activations": [[0.1]]})
    with pytest.raises(ImportError, match="pip install pandas"):
        result.to_dataframe()


def test_batch_wait_results_cancel_and_delete(client: Client, tmp_path: Path) -> None:
    states: list[Batch] = []
    batch = client.batch([_trial(i) for i in range(3)], "static", names=["a", "b", "c"], name="study")
    assert isinstance(batch, Batch) and batch.total == 3 and [j.name for j in batch.jobs] == ["a", "b", "c"]
    batch = client.wait(batch, timeout=180, poll=0.1, progress=states.append)
    assert batch.status == "succeeded" and batch.progress == 1 and states[-1].done == 3
    archive = client.batch_results(batch, tmp_path / "out")
    assert "trials.csv" in archive.namelist() and (tmp_path / "out" / "001-a" / "result.json").is_file()
    rows = list(csv.DictReader((tmp_path / "out" / "trials.csv").open()))
    assert {r["trial"] for r in rows} == {"001-a", "002-b", "003-c"}
    client.delete(batch.jobs[0])
    with pytest.raises(Refused) as missing:
        client.job(batch.jobs[0])
    assert missing.value.status_code == 404
    queued = client.batch([_trial(i) for i in range(4)], "tendon-force-implicit", {"mesh_intervals": 200})
    cancelled = client.cancel(queued)
    assert isinstance(cancelled, Batch)
    final = client.wait(cancelled, timeout=120, poll=0.1, progress=False)
    assert final.status == "cancelled" and final.counts["cancelled"] >= 3


def test_cancel_a_single_job(client: Client) -> None:
    first = client.submit(_trial(0), "tendon-force-implicit", {"mesh_intervals": 300})
    # the one worker busy with the first before the second is queued: after the module's quick jobs it claims
    # bunches, and a second job queued at once could be held in the first one's bunch (running, not queued)
    wait_for(lambda: client.job(first).status == "running", 60, 0.02, "the first job's start")
    second = client.submit(_trial(1), "tendon-force-implicit", {"mesh_intervals": 300})
    assert client.cancel(second.id).status == "cancelled"
    client.cancel(first)
    assert client.wait(first, timeout=120, poll=0.1, progress=None).status == "cancelled"


def test_refusals_are_one_line_naming_the_field(client: Client) -> None:
    bad = _trial(0)
    bad["muscles"][1]["optimal_fiber_length"] = -0.1
    with pytest.raises(Refused) as refused:
        client.batch([_trial(1), bad])
    assert refused.value.status_code == 422
    assert str(refused.value) == "jobs[1].problem.muscles[1].optimal_fiber_length: must be positive, got -0.1"
    with pytest.raises(Refused, match="^method: "):
        client.submit(PROBLEM, "simplex")


def test_import_opensim_uploads_the_files(client: Client, tmp_path: Path) -> None:
    for name in ("m.osim", "ik.mot", "id.sto"):
        (tmp_path / name).write_text("not an OpenSim file\n")
    files = [tmp_path / "m.osim", tmp_path / "ik.mot", tmp_path / "id.sto"]
    if not client.http.get("/methods").json()["opensim_import"]:
        with pytest.raises(Refused) as refused:
            client.import_opensim(*files, side="r")
        assert refused.value.status_code == 501
        return
    job = client.import_opensim(*files, "static", side="r", name="upload")
    assert job.status == "queued" and job.problem["name"] == "upload"
    job = client.wait(job, timeout=180, poll=0.2, progress=None)
    assert job.status == "failed" and job.error.startswith("import failed: ")


def _mrs(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    base = {k: v for k, v in os.environ.items() if k not in ("MRS_SERVER", "MRS_API_KEY")}
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=300,
                          env={**base, **(env or {})})


def test_mrs_submit_of_several_files_is_one_batch_with_its_results_in_a_directory(service: ServiceProcess,
                                                                                  tmp_path: Path) -> None:
    paths = []
    for i in range(3):
        path = tmp_path / f"trial{i}.json"
        path.write_text(json.dumps(_trial(i)))
        paths.append(str(path))
    out = tmp_path / "results"
    done = _mrs("submit", *paths, "--method", "static", "--wait", "-o", f"{out}/", "--server", service.url,
                "--poll", "0.1")
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert lines[0].startswith("batch ") and lines[0].endswith("queued: static on 3 problems")
    assert any(line.endswith("succeeded: succeeded 3") for line in lines), done.stderr
    assert sorted(p.name for p in out.iterdir()) == ["001-trial0", "002-trial1", "003-trial2", "batch.json",
                                                     "trials.csv"]
    assert (out / "002-trial1" / "states.sto").is_file()
    queued = _mrs("submit", *paths[:2], "--method", "static", "--server", service.url)
    assert queued.returncode == 0 and len(queued.stdout.split()) == 1  # the batch id, to follow later
    with Client(service.url) as client:
        assert client.get_batch(queued.stdout.strip()).total == 2
    stdout = _mrs("submit", *paths[:2], "--method", "static", "-o", "-", "--server", service.url)
    assert stdout.returncode == 2 and stdout.stderr.startswith("error: output: a batch's results are files")


def test_the_tqdm_bar_counts_a_batchs_finished_jobs(capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("tqdm", reason="tqdm is not installed (the bar is optional)")
    from app.client import default_progress

    bar = default_progress()
    job = {"id": "j", "status": "queued", "method": "static", "problem": {}}
    for done, status in ((0, "queued"), (1, "running"), (3, "succeeded")):
        counts = {"queued": 3 - done if status != "succeeded" else 0, "running": 0, "succeeded": done,
                  "failed": 0, "cancelled": 0}
        bar(Batch.from_json({"id": "b" * 32, "status": status, "counts": counts, "total": 3,
                             "progress": done / 3, "jobs": [job]}))
    assert bar.bar.n == 3 and bar.bar.total == 3
    assert "3/3" in capsys.readouterr().err
    import threading

    from tqdm import TMonitor

    # no monitor thread left behind: a local solve in the same process can still fork its groups
    assert not [t for t in threading.enumerate() if isinstance(t, TMonitor)]


def test_a_calibration_jobs_result_is_one_trial_at_a_time(client: Client) -> None:
    from app.http.schemas import CALIBRATION_EXAMPLE

    posted = client.http.post("/calibrations", json=CALIBRATION_EXAMPLE)
    assert posted.status_code == 202, posted.text
    job = client.wait(Job.from_json(posted.json()), timeout=300, poll=0.2, progress=None)
    assert job.status == "succeeded", job.error
    with pytest.raises(ValueError, match="trial=0..1"):
        client.result(job)
    trial = client.result(job, trial=1)
    assert trial.muscles == ["vasti"] and trial.activations.shape[1] == 1
    assert "parameters" in client.result_json(job) or "results" in client.result_json(job)
