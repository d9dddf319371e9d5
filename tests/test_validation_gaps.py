"""Inputs that were accepted and then failed in the solver are refused in validation, naming the field and why:
implausible time vectors, per-muscle tendon stiffness and max contraction velocity, a planar leg's gravity,
non-finite import windows; unknown options read reason first; measurement-file errors name the upload, not a path."""

from __future__ import annotations

import copy
import importlib.util
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.http.main import create_app
from solver import api

from shared_data import SHARED_DATA, load_shared, needs_shared_data

PROBLEM = api.example(n_frames=21, muscles=3)
needs_opensim = pytest.mark.skipif(importlib.util.find_spec("opensim") is None,
                                   reason="OpenSim's Python package is not installed (pip install '.[opensim]')")


def needs_shared(test):
    """The shared data's marks (the ``shared_data`` marker and a skip when the folder is absent) on one test."""
    for mark in needs_shared_data:
        test = mark(test)
    return test


def _refusal(problem: dict, method: str = "static", options: dict | None = None) -> api.ProblemError:
    with pytest.raises(api.ProblemError) as info:
        api.validate(problem, method, options or {})
    return info.value


def _with_time(step: float, start: float = 0.0) -> dict:
    problem = copy.deepcopy(PROBLEM)
    problem["time"] = [start + i * step for i in range(len(problem["time"]))]
    return problem


@pytest.mark.parametrize("problem, words", [
    (_with_time(1e-300), "closer than 1e-06 s (1 us"),
    (_with_time(1e-7), "closer than 1e-06 s (1 us"),
    (_with_time(1e300), "ms read as s"),
    (_with_time(0.01, start=1e7), "ms read as s"),
])
def test_an_implausible_time_vector_is_refused_naming_time(problem: dict, words: str) -> None:
    error = _refusal(problem)
    assert error.field == "time" and words in error.reason, error


def test_frames_far_apart_warn_of_ms_read_as_s() -> None:
    data, _settings = api.validate(_with_time(10.0), "static", {})
    assert any(w.startswith("time:") and "ms read as s" in w for w in data.warnings), data.warnings


@pytest.mark.parametrize("value", [1e308, 1e-6, 0.5, 2000.0])
def test_a_muscles_tendon_stiffness_is_bounded_as_the_option_is(value: float) -> None:
    bad = copy.deepcopy(PROBLEM)
    bad["muscles"][1]["tendon_stiffness"] = value
    error = _refusal(bad, "tendon-force-implicit")
    assert error.field == "muscles[1].tendon_stiffness" and "1 to 1000" in error.reason, error
    assert bad["muscles"][1]["name"] in error.reason


@pytest.mark.parametrize("value", [1.0, 35.0, 1000.0])
def test_a_tendon_stiffness_the_option_accepts_is_accepted_per_muscle(value: float) -> None:
    problem = copy.deepcopy(PROBLEM)
    problem["muscles"][1]["tendon_stiffness"] = value
    api.validate(problem, "tendon-force-implicit", {})


@pytest.mark.parametrize("value", [1e-308, 0.5])
def test_a_tiny_max_contraction_velocity_is_refused(value: float) -> None:
    bad = copy.deepcopy(PROBLEM)
    bad["muscles"][0]["max_contraction_velocity"] = value
    error = _refusal(bad)
    assert error.field == "muscles[0].max_contraction_velocity" and "below 1" in error.reason, error


@needs_shared
@pytest.mark.parametrize("gravity", [[0, 0], [0, -1e-300], [0, -1.0], [0, -981.0]])
def test_a_zero_or_implausible_planar_leg_gravity_is_refused(gravity: list) -> None:
    problem = load_shared("gait10dof18musc_legraise_r.json")
    problem["planar_leg"]["gravity"] = gravity
    error = _refusal(problem, "parameter-optimization")
    assert error.field == "planar_leg.gravity" and "1.5 to 30 m/s^2" in error.reason, error


def test_an_unknown_option_reads_reason_first_then_the_suggestion() -> None:
    error = _refusal(PROBLEM, "static", {"mesh_interval": 5})
    assert error.field == "options.mesh_interval"
    assert error.reason.startswith("is not an option of 'static' (did you mean 'mesh_intervals'?); known options: ")


def test_an_unknown_option_with_nothing_close_lists_the_known_ones() -> None:
    error = _refusal(PROBLEM, "static", {"zzzz": 5})
    assert error.reason.startswith("is not an option of 'static'; known options: "), error


def test_an_unknown_problem_key_reads_reason_first_then_the_suggestion() -> None:
    bad = copy.deepcopy(PROBLEM)
    bad["tme"] = bad["time"]
    error = _refusal(bad)
    assert error.field == "tme" and error.reason == "'tme' is not a key of gait data; did you mean 'time'?", error


@pytest.fixture
def client(db_url: str) -> TestClient:
    with TestClient(create_app(Settings(database_url=db_url))) as test_client:
        yield test_client


@needs_opensim
@pytest.mark.parametrize("field, value", [("start", "nan"), ("start", "-inf"), ("end", "inf"), ("end", "NaN")])
def test_a_non_finite_import_window_is_a_422_on_its_field(client: TestClient, field: str, value: str) -> None:
    files = {role: (f"{role}.txt", b"x") for role in ("model", "ik", "id")}
    response = client.post("/jobs/import", files=files, data={"method": "static", field: value})
    assert response.status_code == 422, response.text
    detail = response.json()["detail"][0]
    assert detail["field"] == field and "finite" in detail["msg"], detail


@needs_opensim
def test_an_import_window_that_ends_before_it_starts_is_a_422_on_end(client: TestClient) -> None:
    files = {role: (f"{role}.txt", b"x") for role in ("model", "ik", "id")}
    response = client.post("/jobs/import", files=files, data={"method": "static", "start": "1.5", "end": "1.0"})
    assert response.status_code == 422 and response.json()["detail"][0]["field"] == "end", response.text


def test_a_non_finite_import_window_is_refused_by_the_importer_too() -> None:
    with pytest.raises(api.ProblemError) as info:
        api.import_opensim("model.osim", "ik.mot", "id.sto", start=float("nan"))
    assert info.value.field == "start" and "finite" in info.value.reason


@pytest.mark.parametrize("role, flag", [("emg", "emg"), ("ultrasound", "us")])
def test_a_junk_measurement_file_names_its_flag_and_its_own_name(tmp_path: Path, role: str, flag: str) -> None:
    path = tmp_path / "deep" / "us.mot"
    path.parent.mkdir()
    path.write_text("not a storage file\n1 2 3\n")
    names = [m["name"] for m in PROBLEM["muscles"]]
    with pytest.raises(api.ProblemError) as info:
        api.attach_measurements(copy.deepcopy(PROBLEM), **{role: path}, us_map=[f"a={names[0]}"] if flag == "us"
                                else [])
    assert info.value.field == flag and info.value.reason == "us.mot: has no 'endheader' line: not an OpenSim " \
                                                             "Storage file", info.value
    assert str(tmp_path) not in str(info.value)


GAIT10 = {"model": "Models/Gait10dof18musc/subject01.osim",
          "ik": "Pipelines/Gait10dof18musc/OutputReference/IK/subject01_walk_IK.mot",
          "id": "Pipelines/Gait10dof18musc/OutputReference/ID/Results/subject01_walk_ID.sto"}


@needs_opensim
@needs_shared
@pytest.mark.parametrize("role", ["ultrasound", "emg"])
def test_an_imports_junk_measurement_upload_names_the_form_field_and_no_server_path(role: str) -> None:
    from app.worker.importing import import_uploads

    opensim = SHARED_DATA.parent / "opensim"
    files = {key: (opensim / path).read_text() for key, path in GAIT10.items()}
    files[role] = "junk\n"
    names = {key: Path(path).name for key, path in GAIT10.items()} | {role: "us.mot"}
    with pytest.raises(api.ProblemError) as info:
        import_uploads({"files": files, "names": names, "choices": {"side": "r"}})
    assert info.value.field == role and info.value.reason.startswith("us.mot: has no 'endheader' line"), info.value
    assert "mrs-import-" not in str(info.value) and "/" not in str(info.value)
