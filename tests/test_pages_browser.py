"""The /ui/ pages in a real browser (Debian's chromium driven by Playwright) against a real `mrs serve`."""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path
from typing import Iterator

import pytest

from solver import api
from tests.browser import NEEDS_BROWSER, checked_page, launched
from tests.harness import CANCELLABLE_JOB, ServiceProcess, wait_for
from tests.shared_data import shared_path

#: The one remote URL in ReDoc's bundle: the "API docs by Redocly" badge image (decoration; the docs render without it).
REDOC_BADGE = "https://cdn.redoc.ly/redoc/logo-mini.svg"

sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[test]')")
pytestmark = NEEDS_BROWSER


@pytest.fixture(scope="module")
def browser() -> Iterator["sync_api.Browser"]:
    with launched() as browser:
        yield browser


@pytest.fixture
def service(tmp_path: Path) -> Iterator[ServiceProcess]:
    service = ServiceProcess(f"sqlite:///{tmp_path / 'pages.db'}", tmp_path / "serve.log", workers=1).start()
    yield service
    service.stop(timeout=30)


@pytest.fixture
def page(browser: "sync_api.Browser") -> Iterator["sync_api.Page"]:
    with checked_page(browser, viewport={"width": 1280, "height": 900}) as page:
        yield page


def _plots_drawn(page: "sync_api.Page", timeout_ms: float = 60_000) -> list[dict]:
    """Wait until the job page has drawn its plots; each plot's title, points and whether its canvas has ink."""
    page.wait_for_selector("body[data-plots]", timeout=timeout_ms)
    return page.eval_on_selector_all("#plot-groups .plot", """divs => divs.map(d => {
        const c = d.querySelector('canvas');
        let ink = 0;
        if (c && c.width && c.height) {
            const px = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
            for (let i = 3; i < px.length; i += 4 * 7) if (px[i] > 0) { ink++; if (ink > 50) break; }
        }
        return {title: d.dataset.title, drawn: Number(d.dataset.drawn || 0), ink,
                group: d.closest('section.group').dataset.dof};
    })""")


def test_submit_through_the_form_then_the_job_page_shows_the_report_and_every_plot(
        service: ServiceProcess, page: "sync_api.Page", tmp_path: Path) -> None:
    problem = api.example()
    problem_file = tmp_path / "problem.json"
    problem_file.write_text(json.dumps(problem))
    page.goto(f"{service.url}/ui/submit")
    page.select_option("#method", "tendon-force-implicit")
    page.wait_for_selector("#opt-mesh_intervals")
    page.set_input_files("#problem-file", str(problem_file))

    # A refusal lands next to the field the 422 names.
    page.fill("#opt-mesh_intervals", "0")
    page.click("#submit-button")
    error = page.wait_for_selector('.field-error[data-field="options.mesh_intervals"]:not(:empty)')
    assert "mesh_intervals" in error.inner_text()

    page.fill("#opt-mesh_intervals", "30")
    page.click("#submit-button")
    page.wait_for_url("**/ui/jobs/*", timeout=30_000)
    job_id = page.url.rstrip("/").split("/")[-1]
    page.wait_for_function("document.getElementById('job-status').textContent === 'succeeded'", timeout=120_000)
    plots = _plots_drawn(page)

    groups = json.loads(page.evaluate(f"fetch('/ui/jobs/{job_id}/plots.json').then(r => r.text())"))["groups"]
    energy = [p for p in plots if p["group"] == "energy"]  # the default Bhargava 2004 rate, no joint loads
    assert [p["title"] for p in energy] == ["muscles' metabolic rate (W)"] and energy[0]["ink"] > 0
    plots = [p for p in plots if p["group"] != "energy"]
    assert {p["group"] for p in plots} == {g["dof"] or "other" for g in groups}
    small = [p for p in plots if p["title"] in problem_names(problem)]
    assert len(small) == sum(len(g["muscles"]) for g in groups)  # one small multiple per muscle in each group
    assert all(p["drawn"] > 0 and p["ink"] > 0 for p in plots), [p for p in plots if not p["ink"]]
    assert "no EMG in the problem" in page.inner_text("#plots-status")
    passive = [p for p in plots if p["title"] == "passive fiber force along the tendon (N)"]
    assert {p["group"] for p in passive} == {g["dof"] or "other" for g in groups}

    # every .sto table, on the collocation grid and at the problem's frames, downloads
    links = page.eval_on_selector_all("#sto-downloads a.sto, #frames-downloads a", "as => as.map(a => a.href)")
    # on the grid and at the frames (of the optional ones, the default metabolics_bhargava2004); JSON and both
    # CSVs at the frames too
    tables = len([t for t in api.RESULT_TABLES if not t.startswith("metabolics_") and t != "joint_loads"]) + 1
    assert len([h for h in links if "format=sto" in h]) == 2 * tables
    assert sum("at=frames" in h for h in links) == tables + 3
    statuses = page.evaluate("hrefs => Promise.all(hrefs.map(h => fetch(h).then(r => r.status)))", links)
    assert statuses == [200] * len(links)

    verdict = page.inner_text("#report-verdict")
    assert verdict in ("ok", "warn", "fail")
    assert page.locator("tr.check").count() >= 8
    page.screenshot(path=str(tmp_path / "job-page.png"), full_page=True)
    print(f"\nscreenshot: {tmp_path / 'job-page.png'}")

    page.click("a[href$='/report']")
    report = json.loads(page.evaluate(f"fetch('/jobs/{job_id}/report').then(r => r.text())"))
    assert report["verdict"] == verdict and report["static_compared"] is True

    page.goto(f"{service.url}/ui/jobs")
    row = page.locator(f"tr[data-job='{job_id}']")
    assert row.locator(".status").inner_text() == "succeeded"
    assert row.locator(".verdict").inner_text() == verdict


OPENSIM = Path(__file__).resolve().parents[2] / "shared" / "opensim"
GAIT10 = {"model": OPENSIM / "Models/Gait10dof18musc/subject01.osim",
          "ik": OPENSIM / "Pipelines/Gait10dof18musc/OutputReference/IK/subject01_walk_IK.mot",
          "id": OPENSIM / "Pipelines/Gait10dof18musc/OutputReference/ID/Results/subject01_walk_ID.sto"}


def _import_refusal(page: "sync_api.Page", field: str) -> str:
    """Submit the form, check it posted multipart to /jobs/import, and return the refusal shown next to ``field``."""
    with page.expect_request(lambda r: r.url.endswith("/jobs/import") and r.method == "POST") as sent:
        page.click("#submit-button")
    assert sent.value.headers["content-type"].startswith("multipart/form-data; boundary=")
    slot = page.wait_for_selector(f'.field-error[data-field="{field}"]:not(:empty)', timeout=30_000)
    return slot.inner_text()


def test_the_submit_page_uploads_opensim_files_and_shows_refusals_next_to_their_field(
        service: ServiceProcess, page: "sync_api.Page", tmp_path: Path) -> None:
    if not api.opensim_available():
        pytest.skip("the opensim extra is not installed: the page offers no OpenSim upload (tested below)")
    page.goto(f"{service.url}/ui/submit")
    assert page.is_hidden("#opensim-source")
    page.check("#source-opensim")
    assert page.is_visible("#import-model") and page.is_hidden("#json-source")
    text = tmp_path / "walk.mot"
    text.write_text("not a real motion\n")
    page.set_input_files("#import-ik", str(text))
    page.set_input_files("#import-id", str(text))
    assert "model: Field required" in _import_refusal(page, "model")  # FastAPI's own 422, before any import

    binary = tmp_path / "model.osim"
    binary.write_bytes(b"\xff\xfe\x00 not UTF-8")
    page.set_input_files("#import-model", str(binary))
    assert "model.osim is not a text file (UTF-8)" in _import_refusal(page, "model")

    page.set_input_files("#import-model", str(text))
    page.select_option("#method", "fiber-length-implicit")
    page.wait_for_selector("#opt-mesh_intervals")
    page.fill("#opt-mesh_intervals", "0")
    assert "options.mesh_intervals" in _import_refusal(page, "options.mesh_intervals")
    page.fill("#opt-mesh_intervals", "")
    page.fill("#import-emg_map", "EMG1=soleus_r")
    assert "needs the emg file" in _import_refusal(page, "emg_map")

    if not all(path.exists() for path in GAIT10.values()):
        pytest.skip(f"the shared OpenSim files are not at {OPENSIM} (the refusals above were checked)")
    page.fill("#import-emg_map", "")
    page.select_option("#method", "static")
    for role, path in GAIT10.items():
        page.set_input_files(f"#import-{role}", str(path))
    page.select_option("#import-side", "r")
    page.fill("#import-start", "0.6")
    page.fill("#import-end", "1.0")
    page.fill("#import-name", "walk from the page")
    page.click("#submit-button")
    page.wait_for_url("**/ui/jobs/*", timeout=30_000)
    job_id = page.url.rstrip("/").split("/")[-1]
    page.wait_for_function("document.getElementById('job-status').textContent === 'succeeded'", timeout=300_000)
    with service.client() as client:
        job = client.get(f"/jobs/{job_id}").json()
        problem = client.get(f"/jobs/{job_id}/problem").json()
    assert job["problem"]["name"] == "walk from the page" and job["problem"]["dofs"] == 3
    assert problem["dofs"] == ["hip_flexion_r", "knee_angle_r", "ankle_angle_r"]
    assert 0.6 - 1e-9 <= problem["time"][0] and problem["time"][-1] <= 1.0 + 1e-9


def test_the_submit_page_says_when_the_service_cannot_import_opensim_files(
        page: "sync_api.Page", tmp_path: Path) -> None:
    hidden = tmp_path / "no-opensim"
    hidden.mkdir()
    # imported at start-up by every interpreter of this service: opensim cannot be found, as without the extra
    (hidden / "sitecustomize.py").write_text("import sys\nsys.modules['opensim'] = None\n")
    path = os.pathsep.join(p for p in (str(hidden), os.environ.get("PYTHONPATH")) if p)
    with ServiceProcess(f"sqlite:///{tmp_path / 'mrs.db'}", tmp_path / "serve.log", workers=0,
                        env={"PYTHONPATH": path}) as service:
        with service.client() as client:
            assert client.get("/methods").json()["opensim_import"] is False
        page.goto(f"{service.url}/ui/submit")
        message = page.inner_text("#opensim-unavailable")
        assert "cannot be imported here" in message and "opensim_import: false" in message
        assert page.locator("#import-model").count() == 0 and page.locator("#source-opensim").count() == 0
        assert page.is_visible("#problem-file")


def problem_names(problem: dict) -> set[str]:
    return {m["name"] for m in problem["muscles"]}


def test_a_running_job_shows_live_progress_and_is_cancelled_from_its_page(
        service: ServiceProcess, page: "sync_api.Page", tmp_path: Path) -> None:
    with service.client() as client:
        job = client.post("/jobs", json=CANCELLABLE_JOB).json()
    page.goto(f"{service.url}/ui/jobs/{job['id']}")
    page.wait_for_function("Number(document.getElementById('progress-plot').dataset.drawn) >= 2", timeout=120_000)
    assert int(page.inner_text("#iteration")) >= 1
    page.screenshot(path=str(tmp_path / "running.png"))
    page.click("#cancel")
    page.wait_for_function("document.getElementById('job-status').textContent === 'cancelled'", timeout=60_000)
    assert page.locator("#report").count() == 1  # its last iterate gets a report too
    assert "did not converge" in page.inner_text("tr[data-check='convergence']")


def test_offline_docs_load_their_assets_from_the_package(service: ServiceProcess, page: "sync_api.Page") -> None:
    external: list[str] = []
    local = (service.url, "blob:", "data:", REDOC_BADGE)
    page.on("request", lambda r: external.append(r.url) if not r.url.startswith(local) else None)
    page.goto(f"{service.url}/docs")
    page.wait_for_selector(".swagger-ui .opblock", timeout=30_000)
    page.goto(f"{service.url}/redoc")
    page.wait_for_selector("redoc .api-content, [role=navigation]", timeout=30_000)
    assert not external, f"requests left the service: {external}"


def _big_problem() -> tuple[dict, str]:
    """86 muscles: gait2392's both legs when the shared data is there, else the synthetic muscles repeated."""
    path = shared_path("gait2392_walk_both.json")
    if path.exists():
        return json.loads(path.read_text()), "gait2392_walk_both"
    base = api.example()
    problem = copy.deepcopy(base)
    n = len(base["muscles"])
    problem["muscles"] = [dict(base["muscles"][i % n], name=f"{base['muscles'][i % n]['name']}_{i}",
                               max_isometric_force=base["muscles"][i % n]["max_isometric_force"] * n / 86)
                          for i in range(86)]
    pick = [i % n for i in range(86)]
    problem["muscle_tendon_lengths"] = [[row[i] for i in pick] for row in base["muscle_tendon_lengths"]]
    problem["moment_arms"] = [[[arm[i] for i in pick] for arm in frame] for frame in base["moment_arms"]]
    return problem, "synthetic x86"


def test_page_load_of_86_muscles_by_400_points(service: ServiceProcess, page: "sync_api.Page") -> None:
    problem, label = _big_problem()
    with service.client() as client:
        job = client.post("/jobs", json={"problem": problem, "method": "static",
                                         "options": {"mesh_intervals": 399, "passive_fiber_forces": False}}).json()
        wait_for(lambda: client.get(f"/jobs/{job['id']}").json()["status"] not in ("queued", "running"), 300, 0.2,
                 "the 86-muscle job")
        assert len(client.get(f"/jobs/{job['id']}/result").json()["time"]) == 400
    figures = []
    for attempt in ("first (report computed)", "again (report cached)"):
        page.goto(f"{service.url}/ui/jobs/{job['id']}")
        plots = _plots_drawn(page)
        assert plots and all(p["ink"] > 0 for p in plots)
        timing = page.evaluate("({drawn: window.plotsDrawnAt, "
                               "html: performance.getEntriesByType('navigation')[0].responseEnd})")
        figures.append((attempt, timing["drawn"], timing["html"], len(plots)))
    for attempt, drawn, html, count in figures:
        print(f"\npage load, {label}, 86 muscles x 400 points, {attempt}: {count} plots drawn {drawn:.0f} ms after "
              f"navigation start (HTML and report in {html:.0f} ms)")


def test_a_calibration_job_page_shows_the_parameters_the_validation_and_a_trial_with_its_overlays(
        service: ServiceProcess, page: "sync_api.Page") -> None:
    from solver.examples import subject

    request = {**subject.make_request(n_frames=31), "validate": True}
    with service.client() as client:
        job = client.post("/calibrations", json=request).json()
    page.goto(f"{service.url}/ui/jobs/{job['id']}?trial=1")
    page.wait_for_function("document.getElementById('job-status').textContent === 'succeeded'", timeout=240_000)
    page.wait_for_selector("#parameters")
    rows = page.eval_on_selector_all("#parameters tbody tr", "rs => rs.map(r => r.innerText.split('\\t'))")
    assert len(rows) == 6 and {r[0] for r in rows} == set(subject.TRUE_SCALES)
    assert len(page.query_selector_all("#validation tbody tr")) == 2
    assert "mm RMS" in page.inner_text("#validation")
    assert page.inner_text("#trial-verdict") in ("ok", "warn")
    plots = _plots_drawn(page)
    assert all(p["drawn"] > 0 and p["ink"] > 0 for p in plots)
    status = page.inner_text("#plots-status")
    assert "s·EMG overlaid" in status and "ultrasound overlaid" in status
    assert any("ultrasound" in p["title"] for p in plots)
    links = page.eval_on_selector_all("#sto-downloads a.sto", "as => as.map(a => a.href)")
    assert links and all("trial=1" in h for h in links)
    statuses = page.evaluate("hrefs => Promise.all(hrefs.map(h => fetch(h).then(r => r.status)))", links)
    assert statuses == [200] * len(links)


def test_submit_form_sends_list_and_map_options_as_json(service: ServiceProcess, page: "sync_api.Page",
                                                        tmp_path: Path) -> None:
    problem = api.example()
    problem_file = tmp_path / "problem.json"
    problem_file.write_text(json.dumps(problem))
    page.goto(f"{service.url}/ui/submit")
    page.select_option("#method", "static")
    page.wait_for_selector("#opt-metabolics")
    page.set_input_files("#problem-file", str(problem_file))
    page.fill("#opt-metabolics", "bhargava2004, uchida2016")
    muscle = problem["muscles"][0]["name"]
    page.fill("#opt-slow_twitch_fraction", f"{muscle}=0.8")
    page.click("#submit-button")
    page.wait_for_url("**/ui/jobs/*", timeout=30_000)
    job_id = page.url.rstrip("/").split("/")[-1]
    job = json.loads(page.evaluate(f"fetch('/jobs/{job_id}').then(r => r.text())"))
    assert job["options"]["metabolics"] == ["bhargava2004", "uchida2016"]
    assert job["options"]["slow_twitch_fraction"] == {muscle: 0.8}
