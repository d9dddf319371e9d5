"""POST /batches/import in-process on SQLite and PostgreSQL: one multipart request of a shared model and each trial's
files queues one import job per trial as one batch, or none when a field is refused (named as the client sent it:
``trials[i].<field>``, or the shared field); quotas count its jobs; a real `mrs worker` imports and solves every
trial, and the batch's status, zip and cancel work as for any batch."""

from __future__ import annotations

import csv
import importlib.util
import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.http.main import create_app
from app.store.models import FINISHED
from solver import api
from solver.io.opensim import run_fresh_python
from solver.io.sto import write_sto

from harness import bearer, keyed_app, wait_for

needs_opensim = pytest.mark.skipif(importlib.util.find_spec("opensim") is None,
                                   reason="OpenSim's Python package is not installed (pip install '.[opensim]'): "
                                          "the worker cannot import the trials")
#: Stand-ins for OpenSim files: the API stores uploads and checks the form; only the worker reads them.
PLACEHOLDER = b"<OpenSimDocument/>\n"
BUILD_MODEL = Path(__file__).with_name("test_opensim_import_model.py")


@pytest.fixture
def setup(db_url: str, monkeypatch: pytest.MonkeyPatch):
    # the form is checked in the API whether or not this machine has OpenSim (the 501 has its own test)
    monkeypatch.setattr(api, "opensim_available", lambda: True)
    with keyed_app(db_url, max_active_jobs_per_key=5, max_batch_jobs=4) as client_and_store:
        yield client_and_store


def _files(n: int) -> list[tuple[str, tuple[str, bytes]]]:
    """A shared model and n trials' IK and ID uploads (placeholders), as a multipart list."""
    files = [("model", ("subject01.osim", PLACEHOLDER))]
    for i in range(n):
        files += [(f"trials[{i}].ik", (f"walk{i}_ik.mot", PLACEHOLDER)),
                  (f"trials[{i}].id", (f"walk{i}_id.sto", PLACEHOLDER))]
    return files


def _field(response) -> str:
    assert response.status_code == 422, response.text
    return response.json()["detail"][0]["field"]


def test_one_request_queues_one_import_job_per_trial_as_one_batch(setup) -> None:
    client, _keys = setup
    data = {"method": "static", "options": json.dumps({"reserve_weight": 10.0}), "side": "r", "name": "subject01",
            "trials[1].name": "walk-fast", "trials[1].start": "0.5", "trials[2].method": "tendon-force-implicit",
            "trials[2].options": json.dumps({"mesh_intervals": 20})}
    response = client.post("/batches/import", files=_files(3), data=data)
    assert response.status_code == 202, response.text
    batch = response.json()
    assert response.headers["location"] == f"/batches/{batch['id']}"
    assert batch["name"] == "subject01" and batch["total"] == 3 and batch["counts"]["queued"] == 3
    assert [job["name"] for job in batch["jobs"]] == ["walk0_ik", "walk-fast", "walk2_ik"]
    assert [job["problem"]["name"] for job in batch["jobs"]] == ["walk0_ik", "walk-fast", "walk2_ik"]
    assert [job["method"] for job in batch["jobs"]] == ["static", "static", "tendon-force-implicit"]
    assert batch["jobs"][0]["options"]["reserve_weight"] == 10.0 and batch["jobs"][2]["options"]["mesh_intervals"] == 20
    first = batch["jobs"][0]["id"]
    assert client.get(f"/jobs/{first}").json()["batch_id"] == batch["id"]
    assert client.get(f"/jobs/{first}/problem").status_code == 409  # imported when a worker starts it
    # what the worker gets: the shared model and side with each trial's own files and fields
    queue = client.app.state.queue
    claims = [queue.claim_next("w", 60) for _ in range(3)]
    assert [c.id for c in claims] == [job["id"] for job in batch["jobs"]]
    assert all(c.uploads["names"]["model"] == "subject01.osim" for c in claims)
    assert [c.uploads["names"]["ik"] for c in claims] == ["walk0_ik.mot", "walk1_ik.mot", "walk2_ik.mot"]
    assert claims[1].uploads["choices"] == {"side": "r", "start": 0.5, "us_unit": "m", "name": "walk-fast"}
    assert claims[0].uploads["choices"] == {"side": "r", "us_unit": "m"}


REFUSALS = {
    "a trial without its IK": ([f for f in _files(2) if f[0] != "trials[1].ik"], {}, "trials[1].ik"),
    "no model": (_files(2)[1:], {}, "model"),
    "a trial's file sent as text": ([f for f in _files(1) if f[0] != "trials[0].id"], {"trials[0].id": "x"},
                                    "trials[0].id"),
    "an unknown field": (_files(1), {"speed": "fast"}, "speed"),
    "an unknown trial field": (_files(1), {"trials[0].speed": "fast"}, "trials[0].speed"),
    "an IK for every trial": (_files(1) + [("ik", ("walk_ik.mot", PLACEHOLDER))], {}, "ik"),
    "too many trials": (_files(5), {}, "trials"),
    "a field given twice": (_files(1) + [("trials[0].ik", ("again.mot", PLACEHOLDER))], {}, "trials[0].ik"),
    "a trial's window not a number": (_files(2), {"trials[1].start": "early"}, "trials[1].start"),
    "an unknown shared method": (_files(2), {"method": "simplex"}, "method"),
    "a trial's options not JSON": (_files(3), {"trials[2].options": "{oops"}, "trials[2].options"),
    "a trial's option out of range": (_files(2), {"trials[1].options": '{"tolerance": -1}'},
                                      "trials[1].options.tolerance"),
    "an EMG map without the trial's EMG file": (_files(1), {"trials[0].emg_map": "EMG1=soleus_r"},
                                                "trials[0].emg_map"),
    "a priority that is not a number": (_files(1), {"priority": "high"}, "priority"),
    "a batch name of two lines": (_files(1), {"name": "a\nb"}, "name"),
}


@pytest.mark.parametrize("files, data, field", REFUSALS.values(), ids=REFUSALS.keys())
def test_a_refused_field_refuses_the_whole_batch_and_is_named_as_sent(setup, files, data, field) -> None:
    client, _keys = setup
    response = client.post("/batches/import", files=files, data={"method": "static", **data})
    assert _field(response) == field
    assert client.get("/jobs").json()["total"] == 0  # nothing was queued


def test_a_shared_field_refused_for_one_trial_says_which(setup) -> None:
    client, _keys = setup
    files = _files(2) + [("trials[0].emg", ("walk0_emg.mot", PLACEHOLDER))]
    response = client.post("/batches/import", files=files, data={"method": "static", "emg_map": "EMG1=soleus_r"})
    assert _field(response) == "emg_map" and response.json()["detail"][0]["msg"].endswith("(in trials[1])")
    json_body = client.post("/batches/import", json={"trials": []})
    assert _field(json_body) == "body" and "multipart/form-data" in json_body.json()["detail"][0]["msg"]


def test_quotas_count_the_trials_and_priority_above_zero_needs_an_admin(setup) -> None:
    client, keys = setup
    _a, alice = keys.create("alice")
    _b, bob = keys.create("bob")
    refused = client.post("/batches/import", files=_files(1), data={"method": "static", "priority": "2"},
                          headers=bearer(alice))
    assert _field(refused) == "priority"
    first = client.post("/batches/import", files=_files(4), data={"method": "static", "priority": "-1"},
                        headers=bearer(alice))
    assert first.status_code == 202 and {job["priority"] for job in first.json()["jobs"]} == {-1}
    second = client.post("/batches/import", files=_files(4), data={"method": "static"}, headers=bearer(alice))
    assert second.status_code == 202  # 4 active < cap 5 when submitted; the batch takes the key past it
    third = client.post("/batches/import", files=_files(1), data={"method": "static"}, headers=bearer(alice))
    assert third.status_code == 429 and "8 queued or running jobs" in third.json()["detail"][0]["msg"]
    assert client.get(f"/batches/{first.json()['id']}", headers=bearer(bob)).status_code == 404


def test_delete_cancels_a_queued_import_batch(setup) -> None:
    client, _keys = setup
    batch = client.post("/batches/import", files=_files(2), data={"method": "static"}).json()
    cancelled = client.delete(f"/batches/{batch['id']}").json()
    assert cancelled["status"] == "cancelled" and cancelled["counts"]["cancelled"] == 2
    archive = zipfile.ZipFile(io.BytesIO(client.get(f"/batches/{batch['id']}/results").content))
    assert sorted(archive.namelist()) == ["batch.json", "trials.csv"]


def test_the_whole_request_is_held_to_the_body_limit_as_a_single_import_is(db_url: str,
                                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(api, "opensim_available", lambda: True)
    settings = Settings(database_url=db_url, max_body_bytes=4096)
    files = _files(2)
    files[1] = ("trials[0].ik", ("walk0_ik.mot", b"x" * 5000))
    with TestClient(create_app(settings)) as client:
        response = client.post("/batches/import", files=files, data={"method": "static"})
        single = client.post("/jobs/import", files=[(k.split(".")[-1], v) for k, v in files[:3]],
                             data={"method": "static"})
    assert response.status_code == 413 and response.json()["detail"][0]["field"] == "body"
    assert "MRS_MAX_BODY_BYTES" in response.json()["detail"][0]["msg"]
    assert single.status_code == 413 and single.json()["detail"][0]["type"] == "body_too_large"


def test_without_the_opensim_extra_the_route_answers_501(setup, monkeypatch: pytest.MonkeyPatch) -> None:
    client, _keys = setup
    monkeypatch.setattr(api, "opensim_available", lambda: False)
    response = client.post("/batches/import", files=_files(1), data={"method": "static"})
    assert response.status_code == 501 and "opensim" in response.json()["detail"]


def _leg_trials(folder: Path) -> dict[str, Path]:
    """The two-segment leg model built by OpenSim (test_opensim_import_model.py, in a fresh interpreter) and two
    trials of it: the same motion, the second with 1.5 times the torques."""
    done = run_fresh_python([str(BUILD_MODEL), str(folder)], timeout=180)
    assert done.returncode == 0, done.stderr[-3000:]
    time = np.arange(12) / 60.0
    phase = 2 * np.pi * time / time[-1]
    ik = {"hip_q": np.degrees(0.3 * np.sin(phase)), "knee_q": np.degrees(-0.7 + 0.3 * np.cos(phase)),
          "slide_x": np.zeros_like(time)}
    paths = {"model": folder / "leg.osim"}
    for i, scale in enumerate((1.0, 1.5)):
        paths[f"ik{i}"] = folder / f"walk{i}_ik.mot"
        paths[f"id{i}"] = folder / f"walk{i}_id.sto"
        write_sto(paths[f"ik{i}"], time, ik, name="Coordinates", in_degrees=True)
        write_sto(paths[f"id{i}"], time, {"hip_q_moment": scale * (2.0 + 3.0 * np.sin(phase)),
                                          "knee_q_moment": scale * (-4.0 + 2.0 * np.cos(phase)),
                                          "slide_x_force": np.zeros_like(time)},
                  name="Inverse Dynamics Generalized Forces")
    return paths


@pytest.mark.slow
@needs_opensim
def test_a_worker_imports_and_solves_every_trial_and_the_zip_holds_both(setup, worker, tmp_path) -> None:
    client, _keys = setup
    paths = _leg_trials(tmp_path)
    files = [("model", ("leg.osim", paths["model"].read_bytes()))]
    for i in range(2):
        files += [(f"trials[{i}].ik", (paths[f"ik{i}"].name, paths[f"ik{i}"].read_bytes())),
                  (f"trials[{i}].id", (paths[f"id{i}"].name, paths[f"id{i}"].read_bytes()))]
    response = client.post("/batches/import", files=files,
                           data={"method": "static", "dofs": "hip_q,knee_q", "muscles": "uni_hip,uni_knee,bi"})
    assert response.status_code == 202, response.text
    batch_id = response.json()["id"]
    worker()
    batch = wait_for(lambda: (b := client.get(f"/batches/{batch_id}").json())["status"] in
                     [s.value for s in FINISHED] and b, 300, 0.2, "the batch")
    assert batch["status"] == "succeeded", [job["error"] for job in batch["jobs"]]
    assert [job["problem"] for job in batch["jobs"]] == [
        {"name": f"walk{i}_ik", "frames": 12, "dofs": 2, "muscles": 3} for i in range(2)]
    problems = [client.get(f"/jobs/{job['id']}/problem").json() for job in batch["jobs"]]
    np.testing.assert_allclose(np.array(problems[1]["joint_torques"]), 1.5 * np.array(problems[0]["joint_torques"]),
                               rtol=1e-9)
    response = client.get(f"/batches/{batch_id}/results")
    assert response.status_code == 200
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    assert {"001-walk0_ik/result.json", "002-walk1_ik/result.json", "002-walk1_ik/states.sto"} <= set(
        archive.namelist())
    rows = list(csv.DictReader(io.StringIO(archive.read("trials.csv").decode())))
    assert {row["trial"] for row in rows} == {"001-walk0_ik", "002-walk1_ik"}
    assert len(rows) == 2 * 12 * 3  # static: a point per frame, for each of the 3 muscles
    assert [job["status"] for job in json.loads(archive.read("batch.json"))["jobs"]] == ["succeeded", "succeeded"]
