"""The HTTP API in-process on a real SQLite file (no worker: jobs stay queued unless a test solves them)."""

from __future__ import annotations

import copy
import csv
import io
import json

import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.http.main import create_app
from app.store.db import make_engine
from app.store.queue import Queue
from solver import api

from shared_data import load_shared, needs_shared_data

SHARED_FILES = ("gait10dof18musc_walk_r.json", "gait10dof18musc_walk_both.json", "gait10dof18musc_legraise_r.json")
PROBLEM = api.example(n_frames=21, muscles=3)


@pytest.fixture
def client(sqlite_url: str) -> TestClient:
    app = create_app(Settings(database_url=sqlite_url, max_body_bytes=2_000_000, max_time_limit=3600))
    with TestClient(app) as test_client:
        yield test_client


def _post(client: TestClient, problem=None, method="static", options=None, **extra):
    body = {"problem": PROBLEM if problem is None else problem, "method": method, **extra}
    if options is not None:
        body["options"] = options
    return client.post("/jobs", json=body)


def _field(response) -> str:
    assert response.status_code == 422, response.text
    return response.json()["detail"][0]["field"]


def _changed(**changes) -> dict:
    problem = copy.deepcopy(PROBLEM)
    for path, value in changes.items():
        target = problem
        *parents, last = path.split("__")
        for key in parents:
            target = target[int(key) if key.isdigit() else key]
        if value is KeyError:
            del target[last]
        else:
            target[int(last) if last.isdigit() else last] = value
    return problem


def test_post_queues_the_job_and_answers_202_with_location(client: TestClient) -> None:
    response = _post(client)
    assert response.status_code == 202
    job = response.json()
    assert job["status"] == "queued" and job["attempts"] == 0 and job["max_attempts"] == 3
    assert response.headers["location"] == f"/jobs/{job['id']}"
    assert job["problem"] == {"name": PROBLEM["name"], "frames": 21, "dofs": 2, "muscles": 3}
    assert client.get(response.headers["location"]).json()["id"] == job["id"]


@pytest.mark.parametrize("change, field", [
    (dict(muscles__2__optimal_fiber_length=-0.1), "problem.muscles[2].optimal_fiber_length"),
    (dict(muscles__0__max_isometric_force=0), "problem.muscles[0].max_isometric_force"),
    (dict(muscles__1__pennation_angle_at_optimal=2.0), "problem.muscles[1].pennation_angle_at_optimal"),
    (dict(muscles__1__name=""), "problem.muscles[1].name"),
    (dict(muscles__0__tendon_slack_length=KeyError), "problem.muscles[0].tendon_slack_length"),
    (dict(time__5=0.0), "problem.time[5]"),
    (dict(time__3=None), "problem.time[3]"),
    (dict(joint_torques__4__1="12"), "problem.joint_torques[4][1]"),
    (dict(joint_torques=[[0.0, 0.0]] * 20), "problem.joint_torques"),
    (dict(muscle_tendon_lengths__2=[0.3, 0.3]), "problem.muscle_tendon_lengths[2]"),
    (dict(muscle_tendon_lengths__2__1=-0.3), "problem.muscle_tendon_lengths[2][1]"),
    (dict(moment_arms__3__0__0=5.0), "problem.moment_arms[3][0][0]"),
    (dict(dofs=["hip", "hip"]), "problem.dofs"),
    (dict(moment_arms=KeyError), "problem.moment_arms"),
    (dict(schema="muscle-redundancy/gait-data@9"), "problem.schema"),
    (dict(time=[0.0, 0.1, 0.2]), "problem.time"),
])
def test_invalid_problem_is_refused_with_the_field_named(client: TestClient, change: dict, field: str) -> None:
    response = _post(client, _changed(**change))
    assert _field(response) == field
    assert response.json()["detail"][0]["msg"]
    assert client.get("/jobs").json()["total"] == 0  # nothing was queued


def test_misspelled_required_key_is_refused_with_a_suggestion(client: TestClient) -> None:
    problem = _changed(joint_torques=KeyError)
    problem["joint_torque"] = PROBLEM["joint_torques"]
    response = _post(client, problem)
    assert _field(response) == "problem.joint_torque"
    assert "joint_torques" in response.json()["detail"][0]["msg"]


def test_non_finite_numbers_are_refused(client: TestClient) -> None:
    body = json.dumps({"problem": PROBLEM, "method": "static"}).replace("0.0,", "NaN,", 1)
    response = client.post("/jobs", content=body, headers={"content-type": "application/json"})
    assert response.status_code == 422 and response.json()["detail"][0]["field"].startswith("problem.")
    assert "finite" in response.json()["detail"][0]["msg"]


@pytest.mark.parametrize("method, options, field", [
    ("gradient-descent", {}, "method"),
    ("static", {"mesh_interval": 10}, "options.mesh_interval"),
    ("fiber-length-implicit", {"mesh_intervals": 1.5}, "options.mesh_intervals"),
    ("fiber-length-implicit", {"mesh_intervals": 100_000}, "options.mesh_intervals"),
    ("fiber-length-implicit", {"tendon": "stiff"}, "options.tendon"),
    ("tendon-force-explicit", {"tolerance": "tight"}, "options.tolerance"),
    ("static", {"max_wall_time": 7200}, "options.max_wall_time"),  # over this service's cap
    ("static", {"max_wall_time": -1}, "options.max_wall_time"),
])
def test_invalid_method_or_options_are_refused(client: TestClient, method: str, options: dict,
                                               field: str) -> None:
    assert _field(_post(client, method=method, options=options)) == field


@pytest.mark.parametrize("body, field", [
    ({"problem": PROBLEM}, "method"),
    ({"method": "static"}, "problem"),
    ({"problem": [1, 2], "method": "static"}, "problem"),
    ({"problem": PROBLEM, "method": "static", "options": [1]}, "options"),
    ({"problem": PROBLEM, "method": "static", "methd": "static"}, "methd"),
    ({"problem": PROBLEM, "method": "static", "max_attempts": 0}, "max_attempts"),
])
def test_malformed_request_bodies_are_refused(client: TestClient, body: dict, field: str) -> None:
    response = client.post("/jobs", json=body)
    assert field in [d["field"] for d in response.json()["detail"]], response.text


def test_invalid_json_is_refused_naming_the_body(client: TestClient) -> None:
    response = client.post("/jobs", content=b'{"problem": ', headers={"content-type": "application/json"})
    assert _field(response) == "body"


def test_size_limits_on_frames_and_muscles(client: TestClient) -> None:
    big = api.example(n_frames=5, muscles=1)
    n = 20_001
    big.update(time=[i * 1e-3 for i in range(n)], joint_torques=[[0.0, 0.0]] * n,
               muscle_tendon_lengths=[[0.3]] * n, moment_arms=[[[0.01], [0.0]]] * n)
    big.pop("joint_angles")
    response = client.post("/jobs", content=json.dumps({"problem": big, "method": "static"}).encode(),
                           headers={"content-type": "application/json"})
    assert len(response.request.content) < 2_000_000  # under the body limit: the frame limit refuses it
    assert _field(response) == "problem.time" and "20000" in response.json()["detail"][0]["msg"]
    many = api.example(n_frames=5, muscles=1)
    many["muscles"] = [dict(many["muscles"][0], name=f"m{i}") for i in range(301)]
    assert _field(_post(client, many)) == "problem.muscles"


def test_body_over_the_byte_limit_gets_413_naming_the_body(client: TestClient) -> None:
    body = json.dumps({"problem": PROBLEM, "method": "static", "pad": "x" * 2_100_000}).encode()
    response = client.post("/jobs", content=body, headers={"content-type": "application/json"})
    assert response.status_code == 413 and response.json()["detail"][0]["field"] == "body"

    def chunks():
        for _ in range(30):
            yield b" " * 100_000

    response = client.post("/jobs", content=chunks(), headers={"content-type": "application/json"})
    assert response.status_code == 413 and response.json()["detail"][0]["field"] == "body"


class TestSharedData:
    """The real OpenSim inputs (../shared/data), used exactly as they are."""

    pytestmark = needs_shared_data

    @pytest.mark.parametrize("name", SHARED_FILES)
    def test_files_are_accepted_as_they_are(self, client: TestClient, name: str) -> None:
        response = _post(client, load_shared(name), options={})
        assert response.status_code == 202, response.text

    def test_leg_raise_file_is_accepted_for_parameter_optimization(self, client: TestClient) -> None:
        response = _post(client, load_shared("gait10dof18musc_legraise_r.json"), "parameter-optimization",
                         {"nodes": 21})
        assert response.status_code == 202, response.text


def test_parameter_optimization_needs_planar_leg_data(client: TestClient) -> None:
    response = _post(client, method="parameter-optimization")
    assert response.status_code == 422 and response.json()["detail"][0]["field"].startswith("problem")


def test_every_solver_method_is_accepted(client: TestClient) -> None:
    listed = client.get("/methods").json()
    assert listed["methods"] == list(api.METHODS) and listed["options"] == api.describe_options()
    for method in api.METHODS:
        if method == "parameter-optimization":
            continue  # needs planar_leg data (tested with the shared leg-raise file)
        assert _post(client, method=method).status_code == 202, method


def test_unknown_job_is_404(client: TestClient) -> None:
    for response in (client.get("/jobs/nope"), client.get("/jobs/nope/result"), client.post("/jobs/nope/cancel"),
                     client.delete("/jobs/nope")):
        assert response.status_code == 404


def test_queued_job_result_is_409_cancel_is_immediate_and_delete_needs_a_finished_job(client: TestClient) -> None:
    job_id = _post(client).json()["id"]
    assert client.get(f"/jobs/{job_id}/result").status_code == 409
    assert client.delete(f"/jobs/{job_id}").status_code == 409
    cancelled = client.post(f"/jobs/{job_id}/cancel")
    assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"
    assert client.post(f"/jobs/{job_id}/cancel").status_code == 409
    assert client.get(f"/jobs/{job_id}/result").status_code == 409  # cancelled before it ran: no result
    assert client.delete(f"/jobs/{job_id}").status_code == 204
    assert client.get(f"/jobs/{job_id}").status_code == 404


def test_list_is_newest_first_filtered_and_paginated(client: TestClient) -> None:
    ids = [_post(client).json()["id"] for _ in range(5)]
    client.post(f"/jobs/{ids[2]}/cancel")
    page = client.get("/jobs", params={"limit": 2}).json()
    assert [j["id"] for j in page["items"]] == [ids[4], ids[3]] and page["total"] == 5 and page["next_offset"] == 2
    last = client.get("/jobs", params={"limit": 2, "offset": 4}).json()
    assert [j["id"] for j in last["items"]] == [ids[0]] and last["next_offset"] is None
    only = client.get("/jobs", params={"status": "cancelled"}).json()
    assert [j["id"] for j in only["items"]] == [ids[2]]
    both = client.get("/jobs", params=[("status", "cancelled"), ("status", "queued")]).json()
    assert both["total"] == 5
    assert _field(client.get("/jobs", params={"status": "done"})).startswith("status")
    assert _field(client.get("/jobs", params={"limit": 0})) == "limit"


def test_finished_result_as_json_and_tidy_csv(client: TestClient, sqlite_url: str) -> None:
    job_id = _post(client).json()["id"]
    engine = make_engine(sqlite_url)
    queue = Queue(engine)
    claim = queue.claim_next("test-worker", 60)
    result = api.solve(claim.problem, claim.method, claim.options).to_dict()
    assert queue.finish(claim, "test-worker", "succeeded", result, None)
    engine.dispose()
    body = client.get(f"/jobs/{job_id}/result").json()
    assert body["converged"] and body["muscles"] == [m["name"] for m in PROBLEM["muscles"]]
    response = client.get(f"/jobs/{job_id}/result", params={"format": "csv"})
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(response.text)))
    assert len(rows) == 21 * 3
    assert set(rows[0]) >= {"time", "muscle", "excitation", "activation", "tendon_force"}
    assert float(rows[4]["activation"]) == pytest.approx(body["activations"][1][1])
    assert float(rows[4]["tendon_force"]) == pytest.approx(body["tendon_forces"][1][1])
    dofs = list(csv.DictReader(io.StringIO(client.get(f"/jobs/{job_id}/result",
                                                      params={"format": "csv", "table": "dofs"}).text)))
    assert len(dofs) == 21 * 2 and {"time", "dof", "reserve_torque", "muscle_torque"} <= set(dofs[0])
    assert client.delete(f"/jobs/{job_id}").status_code == 204


def test_a_compressed_result_goes_out_as_stored_to_a_client_that_accepts_deflate(client: TestClient,
                                                                                   sqlite_url: str) -> None:
    job_id = _post(client).json()["id"]
    engine = make_engine(sqlite_url)
    queue = Queue(engine)  # compresses blobs from 4096 bytes on, as the service does
    claim = queue.claim_next("test-worker", 60)
    result = api.solve(claim.problem, claim.method, claim.options).to_dict()
    assert queue.finish(claim, "test-worker", "succeeded", result, None)
    stored = queue.result_blob(job_id)[1]
    engine.dispose()
    assert stored[:1] == b"z"
    path = f"/jobs/{job_id}/result"
    for accept in ("gzip, deflate", "deflate;q=0.5", "*"):
        squeezed = client.get(path, headers={"Accept-Encoding": accept})
        assert squeezed.headers["content-encoding"] == "deflate" and squeezed.headers["vary"] == "Accept-Encoding"
        assert int(squeezed.headers["content-length"]) == len(stored) - 1, accept  # the stored zlib stream
        assert squeezed.json() == json.loads(json.dumps(result)), accept  # httpx inflates it
    for accept in ("identity", "gzip", "deflate;q=0", "br, gzip;q=1"):
        plain = client.get(path, headers={"Accept-Encoding": accept})
        assert "content-encoding" not in plain.headers and plain.headers["vary"] == "Accept-Encoding", accept
        assert json.loads(plain.content) == squeezed.json()


def test_health_reports_database_queue_and_workers(client: TestClient) -> None:
    _post(client)
    health = client.get("/health")
    assert health.status_code == 200
    body = health.json()
    assert body["status"] == "ok" and body["database"] == "sqlite" and body["queue_depth"] == 1
    assert body["workers_active"] == 0


def test_health_is_503_when_the_database_does_not_answer() -> None:
    app = create_app(Settings(database_url="postgresql+psycopg://postgres@127.0.0.1:1/none?connect_timeout=2"))
    with TestClient(app) as test_client:
        response = test_client.get("/health")
    assert response.status_code == 503 and "database unavailable" in response.json()["detail"]


def test_problem_errors_get_one_422_body_shape(sqlite_url: str) -> None:
    """Whatever raises api.ProblemError (the solver's validation, the service's own rules, any route)."""
    app = create_app(Settings(database_url=sqlite_url, max_time_limit=60))

    @app.get("/raises")
    def raises() -> None:
        raise api.ProblemError("muscles[1].name", "must not be empty")

    with TestClient(app) as client:
        assert client.get("/raises").json() == {"detail": [{
            "loc": ["body", "problem", "muscles", 1, "name"], "msg": "must not be empty", "type": "problem_error",
            "field": "problem.muscles[1].name"}]}
        response = _post(client, _changed(muscles__2__optimal_fiber_length=-0.1))
        with pytest.raises(api.ProblemError) as solver:
            api.validate(_changed(muscles__2__optimal_fiber_length=-0.1), "static")
        assert response.status_code == 422 and response.json() == {"detail": [{
            "loc": ["body", "problem", "muscles", 2, "optimal_fiber_length"], "msg": solver.value.reason,
            "type": "problem_error", "field": "problem.muscles[2].optimal_fiber_length"}]}
        capped = _post(client, options={"max_wall_time": 61})
        assert capped.status_code == 422 and capped.json()["detail"] == [{
            "loc": ["body", "options", "max_wall_time"], "msg": "must be at most 60 s on this service, got 61",
            "type": "problem_error", "field": "options.max_wall_time"}]
        assert _field(_post(client, method="gradient-descent")) == "method"


def test_every_route_has_a_clean_operation_id(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    ids = sorted(op["operationId"] for path in spec["paths"].values() for op in path.values())
    assert ids == sorted(["create_job", "get_job", "list_jobs", "get_result", "cancel_job", "delete_job",
                          "get_health", "list_methods", "create_import_job", "get_problem", "get_report",
                          "create_calibration", "create_batch", "create_import_batch", "get_batch", "cancel_batch",
                          "get_batch_results", "get_figure", "get_metrics"])


def test_the_problem_schema_takes_its_keys_and_limits_from_the_solver(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    problem = spec["components"]["schemas"]["JobCreate"]["properties"]["problem"]
    assert set(problem["properties"]) == set(api.PROBLEM_REQUIRED_KEYS) | set(api.PROBLEM_EXTRA_KEYS)
    assert problem["required"] == list(api.PROBLEM_REQUIRED_KEYS)
    assert problem["properties"]["time"]["maxItems"] == api.LIMITS.max_frames
    assert problem["properties"]["dofs"]["maxItems"] == api.LIMITS.max_dofs
    muscles = problem["properties"]["muscles"]
    assert muscles["maxItems"] == api.LIMITS.max_muscles
    assert set(muscles["items"]["properties"]) == set(api.MUSCLE_REQUIRED_KEYS) | set(api.MUSCLE_OPTIONAL_KEYS)
    defaults = {k: muscles["items"]["properties"][k]["default"] for k in api.MUSCLE_OPTIONAL_KEYS}
    assert defaults == api.MUSCLE_OPTIONAL_KEYS
    statuses = spec["components"]["schemas"]["JobStatus"]["enum"]
    assert statuses == ["queued", "running", "succeeded", "failed", "cancelled"]


def test_openapi_documents_examples_for_requests_and_responses(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    post = spec["paths"]["/jobs"]["post"]
    examples = post["requestBody"]["content"]["application/json"]["examples"]
    assert {"static", "dynamic"} <= set(examples)
    for example in examples.values():  # the examples are themselves valid requests
        assert _post(client, **{k: v for k, v in example["value"].items() if k != "problem"},
                     problem=example["value"]["problem"]).status_code == 202
    assert "example" in post["responses"]["422"]["content"]["application/json"]
    assert "examples" in spec["components"]["schemas"]["JobOut"]
    assert client.get("/docs").status_code == 200
