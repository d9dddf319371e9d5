"""GET /jobs/{id}/report, /problem and the /ui/ pages through the app on a real SQLite file (jobs finished by the queue)."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.http.main import create_app
from app.store.models import JobStatus
from solver import api


@pytest.fixture
def client(sqlite_url: str) -> TestClient:
    with TestClient(create_app(Settings(database_url=sqlite_url))) as test_client:
        yield test_client


def _finish(client: TestClient, job_id: str, result: dict | None, status: JobStatus, error: str | None = None) -> None:
    """Finish the queued job as a worker would (claim, then the guarded finish)."""
    queue = client.app.state.queue
    claim = queue.claim_next("test-worker", 30.0)
    assert claim is not None and claim.id == job_id
    assert queue.finish(claim, "test-worker", status, result, error)


def test_report_problem_and_pages_of_a_finished_job(client: TestClient) -> None:
    problem = api.example()
    job = client.post("/jobs", json={"problem": problem, "method": "static"}).json()
    assert client.get(f"/jobs/{job['id']}/report").status_code == 409  # queued: no report yet
    assert client.get(f"/ui/jobs/{job['id']}").status_code == 200  # the page shows the queued job
    _finish(client, job["id"], api.solve(problem, "static").to_dict(), JobStatus.succeeded)

    report = client.get(f"/jobs/{job['id']}/report").json()
    assert report["verdict"] in ("ok", "warn") and report["checks"][0]["name"] == "convergence"
    assert client.get(f"/jobs/{job['id']}/problem").json() == problem
    page = client.get(f"/ui/jobs/{job['id']}").text
    assert f'id="report-verdict">{report["verdict"]}<' in page and "torque balance" in page
    plots = client.get(f"/ui/jobs/{job['id']}/plots.json").json()
    assert [g["dof"] for g in plots["groups"]] == problem["dofs"] and plots["emg"] is None
    listing = client.get("/ui/jobs?status=succeeded").text
    assert job["id"][:8] in listing and f'verdict {report["verdict"]}' in listing


def test_a_failed_job_without_a_result_still_has_a_report(client: TestClient) -> None:
    job = client.post("/jobs", json={"problem": api.example(), "method": "static"}).json()
    _finish(client, job["id"], None, JobStatus.failed, "solver error: out of memory")
    report = client.get(f"/jobs/{job['id']}/report").json()
    assert report["verdict"] == "fail" and "out of memory" in report["checks"][0]["sentence"]


def test_unknown_jobs_are_404_and_docs_use_the_package_assets(client: TestClient) -> None:
    for path in ("/jobs/nope/report", "/jobs/nope/problem", "/ui/jobs/nope"):
        assert client.get(path).status_code == 404, path
    docs, redoc = client.get("/docs").text, client.get("/redoc").text
    assert "/static/vendor/swagger-ui/swagger-ui-bundle.js" in docs and "cdn.jsdelivr" not in docs
    assert "/static/vendor/redoc/redoc.standalone.js" in redoc and "fonts.googleapis" not in redoc
    assert client.get("/static/vendor/uplot/uPlot.iife.min.js").status_code == 200


def test_plot_data_overlays_emg_from_the_problems_emg_block() -> None:
    """The EMG channels mapped to muscles are sampled at the result's times; unmapped muscles get none."""
    from app.http.pages.plotdata import plot_data
    from solver import api

    problem = api.example()
    result = api.solve(problem, "static")
    names = result.muscles
    problem["emg"] = {"time": problem["time"], "channels": ["CH1"],
                      "values": [[0.5 * i / len(problem["time"])] for i in range(len(problem["time"]))],
                      "muscles": {"CH1": names[1]}}
    emg = plot_data(result, api.validate(problem, "static")[0], None)["emg"]
    assert emg[0] is None and emg[1] is not None and len(emg[1]) == len(result.time)
