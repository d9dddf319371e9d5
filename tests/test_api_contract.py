"""Regression tests for what the schemathesis run (tests/test_api_fuzz.py) found: answers the OpenAPI
document did not declare. Every keyed route documents its 401, and a form the parser cannot read is a 422."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.http.main import create_app
from app.store.db import make_engine
from app.store.keys import KeyStore
from solver import api


@pytest.fixture
def client(sqlite_url: str):
    with TestClient(create_app(Settings(database_url=sqlite_url))) as test_client:
        yield test_client


def _operations(client: TestClient):
    for path, item in client.get("/openapi.json").json()["paths"].items():
        for method, operation in item.items():
            yield path, method, operation


def test_every_route_that_takes_a_key_documents_its_401_as_an_error_response(client: TestClient) -> None:
    keyed = [(path, method, op) for path, method, op in _operations(client) if op.get("security")
             and {} not in op["security"]]  # {}: the key is optional (GET /health), never a 401
    assert len(keyed) >= 8  # every /jobs route
    for path, method, operation in keyed:
        answer = operation["responses"].get("401")
        assert answer is not None, f"{method.upper()} {path} does not document 401"
        assert answer["content"]["application/json"]["schema"] == {"$ref": "#/components/schemas/ErrorResponse"}


def test_a_401_has_the_documented_error_body(client: TestClient, sqlite_url: str) -> None:
    engine = make_engine(sqlite_url, pool_size=1)
    KeyStore(engine).create("alice")
    engine.dispose()
    for path in ("/jobs", "/jobs/nope", "/jobs/nope/result", "/jobs/nope/report", "/jobs/nope/problem"):
        response = client.get(path, headers={"Authorization": "Bearer mrs_wrong"})
        assert response.status_code == 401, path
        assert isinstance(response.json()["detail"], str)


@pytest.mark.parametrize("content_type, body", [
    ("multipart/form-data; boundary=b0", b"--b0\r\n[None]--b0--\r\n"),  # what schemathesis sent
    ("multipart/form-data", b"no boundary at all"),
])
def test_an_unreadable_multipart_form_is_a_422_naming_the_body(client: TestClient, content_type: str,
                                                               body: bytes) -> None:
    response = client.post("/jobs/import", content=body, headers={"Content-Type": content_type})
    assert response.status_code == 422, response.text
    [error] = response.json()["detail"]
    assert error["field"] == "body" and error["type"] == "form_invalid"
    assert error["msg"].startswith("is not a form this service can read: ")


def _undescribed(schema: dict, path: str) -> list[str]:
    """Paths of the properties under ``schema`` (nested objects and array items too) without a description."""
    missing = []
    for key, sub in (schema.get("properties") or {}).items():
        here = f"{path}.{key}"
        if not sub.get("description"):
            missing.append(here)
        missing += _undescribed(sub, here)
        if isinstance(sub.get("items"), dict):
            missing += _undescribed(sub["items"], f"{here}[]")
    return missing


def test_the_openapi_problem_schema_describes_every_field_the_solver_accepts(client: TestClient) -> None:
    problem = client.get("/openapi.json").json()["components"]["schemas"]["JobCreate"]["properties"]["problem"]
    assert set(problem["properties"]) == set(api.PROBLEM_REQUIRED_KEYS) | set(api.PROBLEM_EXTRA_KEYS)
    muscle = problem["properties"]["muscles"]["items"]["properties"]
    assert set(muscle) == set(api.MUSCLE_REQUIRED_KEYS) | set(api.MUSCLE_OPTIONAL_KEYS)
    assert _undescribed(problem, "problem") == []
    described = problem["properties"]
    for key, unit in (("time", "s"), ("joint_torques", "N*m"), ("moment_arms", "m"), ("joint_angles", "rad"),
                      ("muscle_tendon_lengths", "m")):
        assert described[key]["description"].split(":")[0].endswith(f" {unit}"), key
    assert "r = -dL/dq" in described["moment_arms"]["description"]
    assert "negative knee_angle" in problem["description"] and "sum_m moment_arms" in problem["description"]
    for key, unit in (("max_isometric_force", "N"), ("optimal_fiber_length", "m"), ("tendon_slack_length", "m"),
                      ("pennation_angle_at_optimal", "rad")):
        assert muscle[key]["description"].startswith(f"{unit}:"), key


def test_the_readme_documents_every_field_of_the_problem() -> None:
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme.split("## Problem schema", 1)[1].split("\n## ", 1)[0]
    keys = (*api.PROBLEM_REQUIRED_KEYS, *api.PROBLEM_EXTRA_KEYS, *api.MUSCLE_REQUIRED_KEYS, *api.MUSCLE_OPTIONAL_KEYS,
            "channels", "values", "segments", "gravity", "knee_center_in_thigh_frame", "joint_positions")
    assert [key for key in keys if f"`{key}`" not in section] == []
    assert "r = -dL/dq" in section and "negative\n`knee_angle`" in section.replace("**", "")
    assert "shared/data/README" not in readme  # a user has no shared folder to read the schema in
