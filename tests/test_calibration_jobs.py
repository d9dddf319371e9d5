"""Calibration jobs end to end: POST /calibrations to a real `mrs serve` (API + worker) on SQLite, then the
job's progress, result, per-trial views and report."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from solver import api
from solver.examples import subject

from harness import ServiceProcess, finished_job

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("calibration-service")
    with ServiceProcess(f"sqlite:///{folder / 'jobs.db'}", folder / "serve.log").start() as running:
        yield running


@pytest.fixture(scope="module")
def finished(service: ServiceProcess) -> tuple[dict, dict, dict]:
    """A synthetic-subject calibration, queued and solved: (request, job row, result)."""
    request = subject.make_request(n_frames=41)
    with service.client() as client:
        response = client.post("/calibrations", json=request)
        assert response.status_code == 202, response.text
        job = response.json()
        assert job["kind"] == "calibration" and job["problem"]["trials"] == 2
        assert response.headers["location"] == f"/jobs/{job['id']}"
        row = finished_job(client, job["id"], timeout=300)
        result = client.get(f"/jobs/{job['id']}/result").json()
    return request, row, result


def test_a_calibration_job_recovers_the_subject_and_is_listed_as_one(service, finished) -> None:
    _request, row, result = finished
    assert row["status"] == "succeeded" and row["kind"] == "calibration", row
    assert result["kind"] == "calibration" and result["converged"]
    for muscle, parameters in subject.TRUE_SCALES.items():
        for name, true in parameters.items():
            assert result["parameters"][muscle][name]["scale"] == pytest.approx(true, rel=0.02)
    with service.client() as client:
        listed = client.get("/jobs").json()["items"]
    assert [j["kind"] for j in listed if j["id"] == row["id"]] == ["calibration"]


def test_a_trial_is_served_in_every_format_with_its_calibrated_muscles(service, finished) -> None:
    request, row, result = finished
    with service.client() as client:
        url = f"/jobs/{row['id']}/result"
        one = client.get(url, params={"trial": 1}).json()
        assert one["time"] == result["results"][1]["time"] and one["method"] == "tendon-force-implicit"
        frames = client.get(url, params={"trial": 1, "at": "frames"}).json()
        assert np.allclose(frames["time"], request["trials"][1]["time"])
        csv = client.get(url, params={"trial": 0, "format": "csv"})
        assert csv.status_code == 200 and "trial0" in csv.headers["content-disposition"]
        sto = client.get(url, params={"trial": 0, "format": "sto", "table": "states"})
        assert sto.status_code == 200 and "soleus_r/tendon_force" in sto.text or "soleus_r" in sto.text
        for params, words in (({"format": "csv"}, "give trial=0..1"), ({"trial": 2}, "has 2 trials")):
            refused = client.get(url, params=params)
            assert refused.status_code == 422, refused.text
            detail = refused.json()["detail"][0]
            assert detail["field"] == "trial" and words in detail["msg"], detail


def test_a_trial_is_drawn_as_a_figure_with_its_ultrasound(service, finished) -> None:
    import xml.etree.ElementTree as ET

    _request, row, _result = finished
    with service.client() as client:
        url = f"/jobs/{row['id']}/figure.svg"
        figure = client.get(url, params={"trial": 1, "kind": "fiber-lengths"})
        assert figure.status_code == 200 and figure.headers["content-type"].startswith("image/svg+xml"), figure.text
        ids = {g.get("id") for g in ET.fromstring(figure.content).iter("{http://www.w3.org/2000/svg}g")}
        assert {"ultrasound-gastroc_r", "ultrasound-soleus_r"} <= ids
        for params, words in (({}, "give trial=0..1"), ({"trial": 2}, "has 2 trials")):
            refused = client.get(url, params=params)
            assert refused.status_code == 422 and refused.json()["detail"][0]["field"] == "trial", refused.text
            assert words in refused.json()["detail"][0]["msg"]


def test_the_report_has_every_trial_with_the_measurement_rows(service, finished) -> None:
    _request, row, _result = finished
    with service.client() as client:
        report = client.get(f"/jobs/{row['id']}/report").json()
    assert report["kind"] == "calibration" and len(report["trials"]) == 2
    assert report["checks"][0]["name"] == "calibration_converged" and report["checks"][0]["verdict"] == "ok"
    for trial in report["trials"]:
        names = {c["name"]: c for c in trial["checks"]}
        assert names["torque_balance"]["verdict"] == "ok"
        assert names["emg_agreement"]["value"] > 0.99  # EMG-driven
        ultrasound = [c for c in trial["checks"] if c["name"] == "ultrasound_agreement"]
        assert {c["subject"] for c in ultrasound} == set(subject.TRUE_SCALES)
        assert all(c["verdict"] == "ok" and c["value"] < 1.0 for c in ultrasound)


def test_a_bad_calibration_is_refused_with_the_field_and_nothing_is_queued(service) -> None:
    request = subject.make_request(n_frames=11)
    bad = copy.deepcopy(request)
    bad["trials"][1]["muscles"][2]["optimal_fiber_length"] = -1.0
    with service.client() as client:
        before = client.get("/jobs").json()["total"]
        for body, field in ((bad, "trials[1].muscles[2].optimal_fiber_length"),
                            ({**request, "method": "static"}, "method"),
                            ({**request, "estimate": {"tendon_stiffness": {"muscles": ["x"]}}},
                             "estimate.tendon_stiffness.muscles[0]")):
            refused = client.post("/calibrations", json=body)
            assert refused.status_code == 422, refused.text
            assert refused.json()["detail"][0]["field"] == field, refused.json()
        assert client.get("/jobs").json()["total"] == before


def test_the_example_of_the_docs_is_a_valid_request() -> None:
    from app.http.schemas import CALIBRATION_EXAMPLE

    checked = api.parse_calibration(CALIBRATION_EXAMPLE)
    assert len(checked.trials) == 2 and not checked.warnings
