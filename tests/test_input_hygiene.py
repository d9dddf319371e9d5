"""Malformed, non-finite, oversized and out-of-range inputs are a 422 naming the field, a 404 or a 429, never a
500 or a silent acceptance; on SQLite and PostgreSQL, in-process. Also admission control by size, quotas and
retention."""

from __future__ import annotations

import copy
import json
from datetime import timedelta

import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.http.main import create_app
from app.store.db import make_engine
from app.store.keys import KeyStore
from app.store.models import utcnow
from app.store.queue import Queue
from solver import api

PROBLEM = api.example(n_frames=21, muscles=3)


@pytest.fixture
def client(db_url: str) -> TestClient:
    settings = Settings(database_url=db_url, max_active_jobs_per_key=2, max_job_variables=200_000)
    with TestClient(create_app(settings)) as test_client:
        yield test_client


def _with(**changes) -> dict:
    problem = copy.deepcopy(PROBLEM)
    for key, value in changes.items():
        problem[key] = value
    return problem


def _raw(client: TestClient, problem_json: str, method: str = "static"):
    body = '{"problem": %s, "method": "%s"}' % (problem_json, method)
    return client.post("/jobs", content=body, headers={"content-type": "application/json"})


def _field(response) -> str:
    assert response.status_code == 422, response.text
    return response.json()["detail"][0]["field"]


def test_a_lone_surrogate_is_refused_and_nothing_is_stored(client: TestClient) -> None:
    text = json.dumps(PROBLEM).replace(json.dumps(PROBLEM["name"]), '"\\ud800"', 1)
    assert _field(_raw(client, text)) == "problem.name"
    muscle = json.dumps(PROBLEM).replace(json.dumps(PROBLEM["muscles"][0]["name"]), '"a\\udfff"', 1)
    assert _field(_raw(client, muscle)) == "problem.muscles[0].name"
    listed = client.get("/jobs")
    assert listed.status_code == 200 and listed.json()["total"] == 0


@pytest.mark.parametrize("key, literal", [("metadata", '{"x": NaN}'), ("source", '{"y": Infinity}'),
                                          ("metadata", '{"z": [1e309]}')])
def test_non_finite_numbers_in_free_form_parts_are_refused(client: TestClient, key: str, literal: str) -> None:
    text = json.dumps(PROBLEM)[:-1] + f', "{key}": {literal}}}'
    assert _field(_raw(client, text)).startswith(f"problem.{key}.")


def test_non_finite_and_huge_numbers_in_the_data_are_refused(client: TestClient) -> None:
    overflowing = json.dumps([[0.0, 0.0]] * 21).replace("0.0", "1e309", 1)
    angles = json.dumps(PROBLEM)[:-1] + ', "joint_angles": ' + overflowing + "}"
    assert _field(_raw(client, angles)) == "problem.joint_angles[0][0]"
    torques = json.dumps(PROBLEM).replace('"joint_torques": [[', '"joint_torques": [[' + "9" * 400 + ", ", 1)
    assert _field(_raw(client, torques)).startswith("problem.joint_torques[0]")


def test_list_offset_and_malformed_ids(client: TestClient) -> None:
    assert _field(client.get("/jobs", params={"offset": 2**63})) == "offset"
    assert client.get("/jobs/%00").status_code == 404
    assert client.get("/jobs/" + "z" * 300).status_code == 404
    assert client.post("/jobs/%00/cancel").status_code == 404


def test_a_jobs_page_out_of_range_redirects_to_the_nearest_page(client: TestClient) -> None:
    for _ in range(26):  # two pages of 25
        assert client.post("/jobs", json={"problem": PROBLEM, "method": "static"}).status_code == 202
    for page, nearest in ((922337203685477580, 2), (2**80, 2), (3, 2), (0, 1), (-5, 1)):
        response = client.get("/ui/jobs", params={"page": page}, follow_redirects=False)
        assert response.status_code == 303 and response.headers["location"] == f"/ui/jobs?page={nearest}", page
    last = client.get("/ui/jobs", params={"page": 922337203685477580})
    assert last.status_code == 200 and "page 2 of 2" in last.text and last.text.count("<tr data-job=") == 1
    filtered = client.get("/ui/jobs", params=[("page", 9), ("status", "queued"), ("status", "failed")],
                          follow_redirects=False)
    assert filtered.headers["location"] == "/ui/jobs?page=2&status=queued&status=failed"
    assert "page 1 of 1" in client.get("/ui/jobs", params={"page": 10**9, "status": "failed"}).text


def test_a_huge_unknown_key_is_not_echoed_back(client: TestClient) -> None:
    response = client.post("/jobs", json={"problem": _with(**{"x" * 1_000_000: 1}), "method": "static"})
    assert response.status_code == 422 and len(response.content) < 2000


def test_names_must_be_short_strings(client: TestClient) -> None:
    assert _field(client.post("/jobs", json={"problem": _with(name=42), "method": "static"})) == "problem.name"
    assert _field(client.post("/jobs", json={"problem": _with(name="n" * 5000), "method": "static"})) == "problem.name"
    big = {"blob": "x" * 9000, "more": ["y" * 9000] * 10}
    assert _field(client.post("/jobs", json={"problem": _with(metadata=big), "method": "static"})) == "problem.metadata"


def _with_muscle_name(name: str) -> dict:
    problem = copy.deepcopy(PROBLEM)
    problem["muscles"][1]["name"] = name
    return problem


@pytest.mark.parametrize("problem, options, field", [
    (_with(name="gait\x00trial"), {}, "problem.name"),
    (_with_muscle_name("soleus\x00"), {}, "problem.muscles[1].name"),
    (_with(dofs=[PROBLEM["dofs"][0], "knee\x00"]), {}, "problem.dofs[1]"),
    (_with(metadata={"lab": "A\x00B"}), {}, "problem.metadata.lab"),
    (_with(metadata={"la\x00b": "A"}), {}, "problem.metadata"),
    (_with(description="bell \x07"), {}, "problem.description"),
    (_with(name="two\nlines"), {}, "problem.name"),
    (PROBLEM, {"transcription": "radau\x00"}, "options.transcription"),
])
def test_control_characters_are_refused_naming_the_field_and_nothing_is_stored(
        client: TestClient, problem: dict, options: dict, field: str) -> None:
    response = client.post("/jobs", json={"problem": problem, "method": "fiber-length-implicit", "options": options})
    assert _field(response) == field
    assert "control character U+00" in response.json()["detail"][0]["msg"]
    assert client.get("/jobs").json()["total"] == 0


def test_a_nul_says_why_and_tabs_and_newlines_stay_allowed_outside_names(client: TestClient) -> None:
    refused = client.post("/jobs", json={"problem": _with(name="a\x00"), "method": "static"})
    assert refused.json()["detail"][0]["msg"] == ("text holds the control character U+0000 at position 1; "
                                                  "PostgreSQL text cannot hold it")
    accepted = client.post("/jobs", json={"problem": _with(description="line 1\n\tline 2\r\n",
                                                           metadata={"note": "a\tb"}), "method": "static"})
    assert accepted.status_code == 202, accepted.text
    assert client.get(f"/jobs/{accepted.json()['id']}/problem").json()["description"] == "line 1\n\tline 2\r\n"


def test_control_characters_in_import_form_fields_and_file_names_are_refused(client: TestClient) -> None:
    if not api.opensim_available():
        pytest.skip("the opensim extra is not installed: POST /jobs/import answers 501 before reading the form")
    files = {role: (f"{role}.txt", b"text") for role in ("model", "ik", "id")}
    for data, field in (({"name": "walk\x00"}, "name"), ({"dofs": "hip_flexion_r,knee\x00"}, "dofs"),
                        ({"muscles": "soleus_r\x01"}, "muscles"), ({"emg_map": "A=\x00"}, "emg_map")):
        response = client.post("/jobs/import", files=files, data={"method": "static", **data})
        assert _field(response) == field, data
    parts = [(role, f'filename="{role}.txt"'.encode(), b"text") for role in ("model", "id")]
    parts += [("ik", b'filename="walk\x00.mot"', b"text"), ("method", b"", b"static")]
    body = b"".join(b'--b0\r\nContent-Disposition: form-data; name="%s"; %s\r\n\r\n%s\r\n'
                    % (name.encode(), filename, text) for name, filename, text in parts) + b"--b0--\r\n"
    raw = client.post("/jobs/import", content=body, headers={"content-type": "multipart/form-data; boundary=b0"})
    assert _field(raw) == "ik"  # a file name with a NUL (httpx would percent-encode it)
    assert client.get("/jobs").json()["total"] == 0


def test_an_unknown_muscle_key_gets_a_did_you_mean(client: TestClient) -> None:
    problem = copy.deepcopy(PROBLEM)
    problem["muscles"][2]["maxIsometricForce"] = 1000.0
    response = client.post("/jobs", json={"problem": problem, "method": "static"})
    assert _field(response) == "problem.muscles[2].maxIsometricForce"
    assert "did you mean 'max_isometric_force'?" in response.json()["detail"][0]["msg"]


def test_a_job_too_large_to_set_up_is_refused_with_its_size(client: TestClient) -> None:
    response = client.post("/jobs", json={"problem": PROBLEM, "method": "fiber-length-implicit",
                                          "options": {"mesh_intervals": 5000}})
    assert _field(response) == "options.mesh_intervals"
    msg = response.json()["detail"][0]["msg"]
    assert "NLP variables" in msg and "200,000" in msg and "MRS_MAX_JOB_VARIABLES" in msg


def test_default_size_limit_admits_the_86_muscle_file_and_refuses_300_muscles_at_5000_intervals() -> None:
    limit = Settings().max_job_variables
    from solver.methods.nlp_size import estimate_size
    from solver.model.settings import settings_for

    hermite = {"transcription": "hermite-simpson"}
    assert estimate_size(101, 6, 86, settings_for("fiber-length-implicit", {"mesh_intervals": 800, **hermite})) < limit
    assert estimate_size(74, 6, 300, settings_for("fiber-length-implicit", {"mesh_intervals": 5000, **hermite})) > limit


def test_active_job_quota_per_key_answers_429(client: TestClient, db_url: str) -> None:
    store = KeyStore(make_engine(db_url, pool_size=1))
    _a, alice = store.create("alice")
    _b, bob = store.create("bob")
    body = {"problem": PROBLEM, "method": "static"}
    for _ in range(2):
        assert client.post("/jobs", json=body, headers={"Authorization": f"Bearer {alice}"}).status_code == 202
    refused = client.post("/jobs", json=body, headers={"Authorization": f"Bearer {alice}"})
    assert refused.status_code == 429 and "MRS_MAX_ACTIVE_JOBS_PER_KEY" in refused.json()["detail"][0]["msg"]
    assert refused.headers["retry-after"] == "30"
    documented = client.get("/openapi.json").json()["paths"]["/jobs"]["post"]["responses"]["429"]
    assert "Retry-After" in documented["headers"]
    assert client.post("/jobs", json=body, headers={"Authorization": f"Bearer {bob}"}).status_code == 202


def test_stored_bytes_quota_per_key_answers_429(db_url: str) -> None:
    store = KeyStore(make_engine(db_url, pool_size=1))
    _a, alice = store.create("alice")
    size = len(json.dumps(PROBLEM))
    with TestClient(create_app(Settings(database_url=db_url, max_stored_bytes_per_key=int(size * 1.5)))) as client:
        headers = {"Authorization": f"Bearer {alice}"}
        assert client.post("/jobs", json={"problem": PROBLEM, "method": "static"}, headers=headers).status_code == 202
        refused = client.post("/jobs", json={"problem": PROBLEM, "method": "static"}, headers=headers)
        assert refused.status_code == 429 and "MRS_MAX_STORED_BYTES_PER_KEY" in refused.text
        assert "retry-after" not in refused.headers  # waiting frees no storage; deleting jobs does


def test_retention_deletes_only_jobs_finished_before_the_cutoff(db_url: str) -> None:
    queue = Queue(make_engine(db_url))
    old, new, waiting = (queue.enqueue({}, "static", {}, {"name": "", "frames": 4, "dofs": 1, "muscles": 1})["id"]
                         for _ in range(3))
    queue.cancel(old)
    queue.cancel(new)
    assert queue.delete_finished_before(utcnow() - timedelta(days=1)) == 0
    assert queue.delete_finished_before(utcnow() + timedelta(seconds=1)) == 2
    assert queue.get(old) is None and queue.get(waiting)["status"] == "queued"


@pytest.mark.parametrize("body", [b"[" * 5000 + b"]" * 5000, b'{"problem": ' + b"9" * 5000 + b"}", b"\xff\xfe"])
def test_unreadable_bodies_are_422_naming_the_body(client: TestClient, body: bytes) -> None:
    assert _field(client.post("/jobs", content=body, headers={"content-type": "application/json"})) == "body"


def test_json_sent_as_text_gets_a_content_type_hint(client: TestClient) -> None:
    response = client.post("/jobs", content=json.dumps({"problem": PROBLEM, "method": "static"}),
                           headers={"content-type": "text/plain"})
    assert _field(response) == "body" and "Content-Type: application/json" in response.json()["detail"][0]["msg"]
