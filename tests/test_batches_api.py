"""/batches in-process on SQLite and PostgreSQL: one POST queues every job (or none when one is refused), the batch
shows its status, counts and progress, DELETE cancels what has not finished, /results is one zip (per job JSON,
CSV and .sto, plus one tidy CSV of every trial); keys see only their own batches; quotas count jobs."""

from __future__ import annotations

import csv
import io
import json
import zipfile

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.store.models import JobStatus
from solver import api

from harness import bearer, keyed_app

PROBLEM = api.example(n_frames=11, muscles=3)


def _trial(i: int) -> dict:
    problem = json.loads(json.dumps(PROBLEM))
    problem["name"] = f"walk {i}"
    problem["joint_torques"] = [[v * (1 + 0.05 * i) for v in row] for row in problem["joint_torques"]]
    return problem


def _body(n: int, **extra) -> dict:
    return {"jobs": [{"problem": _trial(i), "method": "static", "name": f"trial {i}"} for i in range(n)], **extra}


@pytest.fixture
def setup(db_url: str):
    with keyed_app(db_url, max_active_jobs_per_key=5, max_batch_jobs=20) as client_and_store:
        yield client_and_store


def _solve_all(client: TestClient, fail: set[int] = frozenset()) -> None:
    """Play the worker in-process: solve every queued job (fail those whose position is in ``fail``)."""
    queue = client.app.state.queue
    i = 0
    while (claim := queue.claim_next("test-worker", 60)) is not None:
        if i in fail:
            assert queue.finish(claim, "test-worker", JobStatus.failed, None, "solver error: test")
        else:
            result = api.solve(claim.problem, claim.method, claim.options).to_dict()
            assert queue.finish(claim, "test-worker", JobStatus.succeeded, result, None)
        i += 1


def test_post_queues_every_job_and_the_batch_reports_their_progress(setup) -> None:
    client, _keys = setup
    response = client.post("/batches", json=_body(3, name="study"))
    assert response.status_code == 202, response.text
    batch = response.json()
    assert response.headers["location"] == f"/batches/{batch['id']}"
    assert batch["status"] == "queued" and batch["total"] == 3 and batch["progress"] == 0
    assert batch["counts"]["queued"] == 3 and batch["name"] == "study"
    assert [job["name"] for job in batch["jobs"]] == ["trial 0", "trial 1", "trial 2"]
    assert all(job["batch_id"] == batch["id"] and job["status"] == "queued" for job in batch["jobs"])
    assert client.get(f"/jobs/{batch['jobs'][1]['id']}").json()["name"] == "trial 1"
    queue = client.app.state.queue
    claim = queue.claim_next("w", 60)
    queue.finish(claim, "w", JobStatus.succeeded, api.solve(claim.problem, "static").to_dict(), None)
    now = client.get(f"/batches/{batch['id']}").json()
    assert now["status"] == "running" and now["counts"]["succeeded"] == 1 and now["progress"] == pytest.approx(1 / 3)
    assert client.get(f"/batches/{batch['id']}/results").status_code == 409


def test_one_refused_job_refuses_the_batch_naming_its_field(setup) -> None:
    client, _keys = setup
    body = _body(3)
    body["jobs"][2]["problem"]["muscles"][1]["optimal_fiber_length"] = -0.1
    response = client.post("/batches", json=body)
    assert response.status_code == 422
    assert response.json()["detail"][0]["field"] == "jobs[2].problem.muscles[1].optimal_fiber_length"
    body = _body(2)
    body["jobs"][1]["method"] = "statik"
    assert client.post("/batches", json=body).json()["detail"][0]["field"] == "jobs[1].method"
    assert client.get("/jobs").json()["total"] == 0  # nothing was queued
    too_many = client.post("/batches", json=_body(21))
    assert too_many.status_code == 422 and too_many.json()["detail"][0]["field"] == "jobs"
    assert client.post("/batches", json={"jobs": []}).status_code == 422
    body = _body(2)
    body["jobs"][1]["name"] = "trial\x00two"
    assert client.post("/batches", json=body).json()["detail"][0]["field"] == "jobs[1].name"
    assert client.post("/batches", json=_body(1, name="a\nb")).json()["detail"][0]["field"] == "name"
    assert client.post("/batches", json=_body(1, priority=False)).json()["detail"][0]["field"] == "priority"


def test_delete_cancels_what_has_not_finished(setup) -> None:
    client, _keys = setup
    batch = client.post("/batches", json=_body(3)).json()
    queue = client.app.state.queue
    done = queue.claim_next("w", 60)
    queue.finish(done, "w", JobStatus.succeeded, api.solve(done.problem, "static").to_dict(), None)
    running = queue.claim_next("w", 60)
    cancelled = client.delete(f"/batches/{batch['id']}")
    assert cancelled.status_code == 200
    counts = cancelled.json()["counts"]
    assert counts == {"queued": 0, "running": 1, "succeeded": 1, "failed": 0, "cancelled": 1}
    assert queue.touch(running, "w", 60) is True  # the running job's worker is asked to stop
    queue.finish(running, "w", JobStatus.cancelled, None, "cancelled")
    final = client.get(f"/batches/{batch['id']}").json()
    assert final["status"] == "cancelled" and final["progress"] == 1
    assert client.get(f"/batches/{batch['id']}/results").status_code == 200
    assert client.delete("/batches/nope").status_code == 404


def test_results_are_one_zip_with_every_jobs_files_and_a_tidy_csv_of_all_trials(setup, tmp_path) -> None:
    client, _keys = setup
    batch = client.post("/batches", json=_body(3)).json()
    _solve_all(client, fail={1})
    state = client.get(f"/batches/{batch['id']}").json()
    assert state["status"] == "failed" and state["counts"]["failed"] == 1
    response = client.get(f"/batches/{batch['id']}/results")
    assert response.status_code == 200 and response.headers["content-type"] == "application/zip"
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    names = set(archive.namelist())
    for folder in ("001-trial_0", "003-trial_2"):
        assert {f"{folder}/result.json", f"{folder}/muscles.csv", f"{folder}/dofs.csv",
                f"{folder}/activations.sto", f"{folder}/states.sto"} <= names
    assert not any(name.startswith("002-") for name in names)  # the failed job has no result
    listed = json.loads(archive.read("batch.json"))
    assert [job["status"] for job in listed["jobs"]] == ["succeeded", "failed", "succeeded"]
    rows = list(csv.DictReader(io.StringIO(archive.read("trials.csv").decode())))
    assert list(rows[0]) == ["trial", "time", "muscle", "excitation", "activation", "force"]
    assert {row["trial"] for row in rows} == {"001-trial_0", "003-trial_2"}
    third = json.loads(archive.read("003-trial_2/result.json"))
    mine = [row for row in rows if row["trial"] == "003-trial_2"]
    assert len(mine) == len(third["time"]) * len(third["muscles"])
    forces = np.array([float(row["force"]) for row in mine]).reshape(len(third["time"]), -1)
    np.testing.assert_allclose(forces, np.array(third["tendon_forces"]), rtol=1e-12)
    sto = tmp_path / "activations.sto"
    sto.write_bytes(archive.read("003-trial_2/activations.sto"))
    labels, time, values, _header = api.read_sto(sto)
    assert labels == third["muscles"]
    np.testing.assert_allclose(time, third["time"], rtol=1e-11)
    np.testing.assert_allclose(values, np.array(third["activations"]), rtol=1e-11, atol=1e-15)


def test_each_key_sees_only_its_own_batches(setup) -> None:
    client, keys = setup
    _a, alice = keys.create("alice")
    _b, bob = keys.create("bob")
    _c, root = keys.create("root", admin=True)
    batch = client.post("/batches", json=_body(2), headers=bearer(alice)).json()
    assert client.post("/batches", json=_body(2)).status_code == 401
    for method, path in (("GET", f"/batches/{batch['id']}"), ("DELETE", f"/batches/{batch['id']}"),
                         ("GET", f"/batches/{batch['id']}/results")):
        assert client.request(method, path, headers=bearer(bob)).status_code == 404, (method, path)
    assert client.get(f"/batches/{batch['id']}", headers=bearer(alice)).json()["counts"]["queued"] == 2
    assert client.get(f"/batches/{batch['id']}", headers=bearer(root)).status_code == 200
    assert client.get(f"/jobs/{batch['jobs'][0]['id']}", headers=bearer(bob)).status_code == 404


def test_quotas_count_jobs_and_a_batch_may_pass_the_active_cap_by_queueing(setup) -> None:
    client, keys = setup
    _a, alice = keys.create("alice")
    big = client.post("/batches", json=_body(8), headers=bearer(alice))  # cap 5: accepted whole, all queued
    assert big.status_code == 202 and big.json()["counts"]["queued"] == 8
    again = client.post("/batches", json=_body(1), headers=bearer(alice))
    assert again.status_code == 429 and "8 queued or running jobs" in again.json()["detail"][0]["msg"]
    single = client.post("/jobs", json={"problem": PROBLEM, "method": "static"}, headers=bearer(alice))
    assert single.status_code == 429 and single.headers["retry-after"] == "30"


def test_priority_above_zero_needs_an_admin_key(setup) -> None:
    client, keys = setup
    _a, alice = keys.create("alice")
    _c, root = keys.create("root", admin=True)
    refused = client.post("/batches", json=_body(1, priority=2), headers=bearer(alice))
    assert refused.status_code == 422 and refused.json()["detail"][0]["field"] == "priority"
    job = client.post("/jobs", json={"problem": PROBLEM, "method": "static", "priority": 1}, headers=bearer(alice))
    assert job.status_code == 422 and job.json()["detail"][0]["field"] == "priority"
    assert client.post("/batches", json=_body(1, priority=-3), headers=bearer(alice)).json()["priority"] == -3
    assert client.post("/batches", json=_body(1, priority=5), headers=bearer(root)).json()["jobs"][0]["priority"] == 5
    assert client.post("/batches", json=_body(1, priority=11), headers=bearer(root)).status_code == 422


def test_over_http_a_keys_single_job_waits_behind_one_job_of_another_keys_50_job_batch(setup) -> None:
    client, keys = setup
    _a, alice = keys.create("alice")
    _b, bob = keys.create("bob")
    client.app.state.settings.max_batch_jobs = 50
    batch = client.post("/batches", json=_body(50), headers=bearer(alice)).json()
    queue = client.app.state.queue
    first = queue.claim_next("w", 60)
    single = client.post("/jobs", json={"problem": PROBLEM, "method": "static"}, headers=bearer(bob)).json()
    order = [queue.claim_next("w", 60).id for _ in range(3)]
    ids = [job["id"] for job in batch["jobs"]]
    assert first.id == ids[0] and order == [ids[1], single["id"], ids[2]]
