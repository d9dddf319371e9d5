"""GET /jobs/{id}/report, /problem and the /ui/ pages through the app on a real SQLite file.

The jobs are finished by the queue, as a worker would finish them.
"""

from __future__ import annotations

import csv
import html
import io
import re
from urllib.parse import parse_qs, urlsplit

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.http.main import create_app
from app.store.models import JobStatus
from solver import api

from shared_data import load_shared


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
    """The EMG channels mapped to muscles are sampled at the result's times and scaled by the result's scales;
    the ultrasound fiber lengths over lMopt; unmapped muscles get none."""
    from app.http.pages.plotdata import plot_data
    from solver import api

    problem = api.example()
    names = [m["name"] for m in problem["muscles"]]
    values = [0.5 * i / len(problem["time"]) for i in range(len(problem["time"]))]
    problem["emg"] = {"time": problem["time"], "channels": ["CH1"], "values": [[v] for v in values],
                      "muscles": {"CH1": names[1]}}
    problem["ultrasound"] = {"time": problem["time"], "muscles": [names[2]],
                             "fiber_lengths": [[0.1 + 0.001 * i] for i in range(len(problem["time"]))]}
    result = api.solve(problem, "static")
    plots = plot_data(result, api.validate(problem, "static")[0], None)
    emg, scale = plots["emg"], result.extra["emg_scales"][names[1]]
    assert emg[0] is None and plots["emg_scales"] == {names[1]: scale} and 0 < scale != 1
    expected = scale * np.interp(result.time, problem["time"], values)
    np.testing.assert_allclose(emg[1], expected, rtol=0, atol=1e-4 * expected.max())  # 5 digits of the peak
    lopt = problem["muscles"][2]["optimal_fiber_length"]
    measured = plots["ultrasound"]
    assert measured[0] is None and measured[1] is None
    np.testing.assert_allclose(measured[2], np.interp(result.time, problem["time"], 0.1 + 0.001 * np.arange(
        len(problem["time"]))) / lopt, rtol=1e-4)


def _links(page: str, section: str) -> list[str]:
    """The hrefs in the job page's download item ``section`` (its id)."""
    item = re.search(rf'<li id="{section}">(.*?)</li>', page, re.S)
    return [html.unescape(href) for href in re.findall(r'href="([^"]+)"', item.group(1))] if item else []


def _solved(method: str) -> tuple[dict, dict]:
    if method == "parameter-optimization":
        problem = load_shared("gait10dof18musc_legraise_r.json")
        return problem, api.solve(problem, method).to_dict()
    problem = api.example(n_frames=31)
    options = {} if method == "static" else {"mesh_intervals": 20}
    return problem, api.solve(problem, method, options).to_dict()


@pytest.mark.parametrize("method", ["static", "tendon-force-implicit",
                                    pytest.param("parameter-optimization", marks=pytest.mark.shared_data)])
def test_the_job_page_links_every_sto_table_of_its_result_and_each_answers(client: TestClient, method: str) -> None:
    problem, result = _solved(method)
    job = client.post("/jobs", json={"problem": problem, "method": method}).json()["id"]
    _finish(client, job, result, JobStatus.succeeded)
    page = client.get(f"/ui/jobs/{job}").text
    grid = _links(page, "sto-downloads")
    tables = api.result_tables(api.Result.from_dict(result), api.validate(problem, "static")[0])
    assert [parse_qs(urlsplit(h).query)["table"][0] for h in grid] == list(tables)
    frames = _links(page, "frames-downloads")
    dynamic = method in api.DYNAMIC_FORMULATIONS
    assert bool(frames) == dynamic
    assert len([h for h in frames if "format=sto" in h]) == (len(grid) if dynamic else 0)
    for href in grid + frames:
        response = client.get(href)
        assert response.status_code == 200, (href, response.text[:300])
        if "format=sto" in href:
            assert "endheader" in response.text and "attachment" in response.headers["content-disposition"]
    if dynamic:
        states = client.get(f"/jobs/{job}/result?format=sto&table=states&at=frames").text
        assert int(re.search(r"nRows=(\d+)", states).group(1)) == len(problem["time"])


def test_passive_forces_are_in_the_csv_and_the_plot_data(client: TestClient) -> None:
    problem = api.example(n_frames=31)
    result = api.solve(problem, "static").to_dict()
    passive = np.asarray(result["passive_forces"])
    assert passive.max() > 1.0  # the example's fibers are stretched enough to carry some passive force
    job = client.post("/jobs", json={"problem": problem, "method": "static"}).json()["id"]
    _finish(client, job, result, JobStatus.succeeded)
    rows = list(csv.DictReader(io.StringIO(client.get(f"/jobs/{job}/result?format=csv").text)))
    assert rows[0].keys() >= {"tendon_force", "passive_force"}
    by_cell = {(float(r["time"]), r["muscle"]): float(r["passive_force"]) for r in rows}
    for t, when in enumerate(result["time"]):
        for m, name in enumerate(result["muscles"]):
            assert by_cell[(when, name)] == passive[t, m]
    plots = client.get(f"/ui/jobs/{job}/plots.json").json()
    np.testing.assert_allclose(np.asarray(plots["passive_forces"]).T, passive, rtol=1e-4, atol=1e-4 * passive.max())
