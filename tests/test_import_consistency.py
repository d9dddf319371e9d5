"""The import form and files are refused alike on every route: an unknown part, a GRF file without its
ExternalLoads (or the reverse), a file name with a control character (as clients percent-encode it), a dof name
over 200 characters, and a Storage value that is not a finite number (named by upload, column, row and time)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app import request_checks
from app.config import Settings
from app.http.main import create_app
from app.worker.importing import import_uploads
from solver import api
from solver.io.sto import read_sto, write_sto

SHARED = Path(__file__).resolve().parents[2] / "shared" / "opensim"
MODEL = SHARED / "Models/Gait10dof18musc/subject01.osim"
IK = SHARED / "Pipelines/Gait10dof18musc/OutputReference/IK/subject01_walk_IK.mot"
ID = SHARED / "Pipelines/Gait10dof18musc/OutputReference/ID/Results/subject01_walk_ID.sto"
needs_files = pytest.mark.skipif(not MODEL.is_file() or not IK.is_file() or not ID.is_file(),
                                 reason=f"the upstream OpenSim files are not at {SHARED}")
needs_opensim = pytest.mark.skipif(importlib.util.find_spec("opensim") is None,
                                   reason="OpenSim's Python package is not installed (pip install '.[opensim]')")
PLACEHOLDER = b"<OpenSimDocument/>\n"
FILES = {role: (f"{role}.txt", PLACEHOLDER) for role in ("model", "ik", "id")}
KNOWN = ("model, ik, id, method, options, emg, grf, external_loads, ultrasound, side, dofs, start, end, muscles, "
         "emg_map, us_map, us_unit, name, max_attempts")
#: Row 12 of the IK file: its knee_angle_r value replaced.
ROW, TIME = 12, "0.183333"


@pytest.fixture
def client(db_url: str, monkeypatch: pytest.MonkeyPatch) -> TestClient:
    monkeypatch.setattr(api, "opensim_available", lambda: True)  # the form is checked before any OpenSim
    with TestClient(create_app(Settings(database_url=db_url))) as test_client:
        yield test_client


def _detail(response) -> tuple[str, str]:
    assert response.status_code == 422, response.text
    detail = response.json()["detail"][0]
    return detail["field"], detail["msg"]


def test_an_unknown_part_of_the_import_form_is_refused_naming_it(client: TestClient) -> None:
    files = {**FILES, "bogus": ("bogus.txt", b"x")}
    assert _detail(client.post("/jobs/import", files=files, data={"method": "static"})) == (
        "bogus", f"unknown field; the form takes {KNOWN}")
    text = client.post("/jobs/import", files=FILES, data={"method": "static", "sid": "r"})
    assert _detail(text)[0] == "sid"
    assert client.get("/jobs").json()["total"] == 0


@pytest.mark.parametrize("route, role", [("/jobs/import", "grf"), ("/batches/import", "trials[0].grf")])
def test_ground_reactions_without_their_external_loads_are_refused(client: TestClient, route: str,
                                                                   role: str) -> None:
    files = ({**FILES} if route == "/jobs/import"
             else {"model": FILES["model"], "trials[0].ik": FILES["ik"], "trials[0].id": FILES["id"]})
    response = client.post(route, files={**files, role: ("walk_grf.mot", b"x")}, data={"method": "static"})
    assert _detail(response) == (role, "needs external_loads, the OpenSim ExternalLoads file (.xml) that says how "
                                       "the GRF file's columns apply to the model's bodies")
    alone = client.post(route, files={**files, "external_loads": ("loads.xml", b"x")}, data={"method": "static"})
    assert _detail(alone) == ("external_loads", "needs grf, the ground reaction file (.mot) it applies")


@pytest.mark.parametrize("route", ["/jobs/import", "/batches/import"])
def test_a_file_name_with_a_nul_is_refused_as_clients_encode_it(client: TestClient, route: str) -> None:
    model = "model" if route == "/jobs/import" else "trials[0].model"
    files = {"trials[0].ik": FILES["ik"], "trials[0].id": FILES["id"]} if route != "/jobs/import" else FILES
    response = client.post(route, files={**files, model: ("le\x00g.osim", b"x")}, data={"method": "static"})
    assert _detail(response) == (model, "the file name 'le%00g.osim' holds the control character U+0000 (sent as "
                                        "%00) at position 2; PostgreSQL text cannot hold it")
    assert client.get("/jobs").json()["total"] == 0


def test_a_dof_name_is_capped_as_muscle_names_are(client: TestClient) -> None:
    problem = api.example(n_frames=21, muscles=3)
    problem["dofs"][0] = "k" * 300
    response = client.post("/jobs", json={"problem": problem, "method": "static"})
    assert _detail(response) == ("problem.dofs[0]", "text has 300 characters; the limit is 200")
    with pytest.raises(api.ProblemError) as info:
        request_checks.check_problem({"dofs": ["hip", "knee\tr"]})
    assert info.value.field == "dofs[1]" and "a name is one line of text" in info.value.reason
    form = client.post("/jobs/import", files=FILES, data={"method": "static", "dofs": "hip_flexion_r," + "k" * 300})
    assert _detail(form) == ("dofs", "text has 300 characters; the limit is 200")


@pytest.mark.parametrize("text", ["abc", "nan", "inf", "1e999"])
def test_a_storage_value_that_is_not_finite_is_named_by_column_row_and_time(tmp_path: Path, text: str) -> None:
    path = tmp_path / "emg.mot"
    write_sto(path, [0.0, 0.1], {"soleus_r": [0.1, 0.2], "gasmed_r": [0.3, 0.4]})
    path.write_text(path.read_text().replace("0.4", text))
    with pytest.raises(api.ProblemError) as info:
        read_sto(path, "emg")
    assert (info.value.field, info.value.reason) == (
        "emg", f"emg.mot: column gasmed_r, row 2 (t = 0.1 s): {text!r} is not a finite number")


def _bad_ik(text: str) -> str:
    """The IK file's text with row 12's knee_angle_r (column 5) replaced by ``text``."""
    lines = IK.read_text().splitlines()
    index = lines.index("endheader") + 1 + ROW
    fields = lines[index].split("\t")
    fields[5] = text
    lines[index] = "\t".join(fields)
    return "\n".join(lines) + "\n"


@needs_files
@needs_opensim
@pytest.mark.parametrize("text", ["abc", "nan"])
def test_an_ik_value_that_is_not_finite_fails_the_import_naming_it(text: str) -> None:
    uploads = {"files": {"model": MODEL.read_text(), "ik": _bad_ik(text), "id": ID.read_text()},
               "names": {"model": "subject01.osim", "ik": "walk.mot", "id": "walk_id.sto"}, "choices": {}}
    with pytest.raises(api.ProblemError) as info:
        import_uploads(uploads)
    assert (info.value.field, info.value.reason) == (
        "ik", f"walk.mot: column knee_angle_r, row {ROW} (t = {TIME} s): {text!r} is not a finite number")


@needs_files
@needs_opensim
@pytest.mark.parametrize("role", ["id", "grf"])
def test_an_id_or_grf_value_that_is_not_finite_fails_the_import_naming_it(role: str) -> None:
    files = {"model": MODEL.read_text(), "ik": IK.read_text(), "id": ID.read_text()}
    names = {"model": "subject01.osim", "ik": "walk.mot", "id": "walk_id.sto"}
    if role == "id":
        files["id"] = files["id"].replace("-43.84569114", "nan", 1)  # row 1's knee_angle_r_moment
    else:  # the GRF file is read by OpenSim only after the solve: the import reads it first
        files.update(grf=_bad_ik("abc"), external_loads="<OpenSimDocument/>")
        names["grf"] = "walk_grf.mot"
    with pytest.raises(api.ProblemError) as info:
        import_uploads({"files": files, "names": names, "choices": {}})
    if role == "id":
        assert (info.value.field, info.value.reason) == (
            "id", "walk_id.sto: column knee_angle_r_moment, row 1 (t = -5e-07 s): 'nan' is not a finite number")
        return
    assert (info.value.field, info.value.reason) == (
        "grf", f"walk_grf.mot: column knee_angle_r, row {ROW} (t = {TIME} s): 'abc' is not a finite number")
