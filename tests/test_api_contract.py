"""Regression tests for what the schemathesis run (tests/test_api_fuzz.py) found: answers the OpenAPI
document did not declare. Every keyed route documents its 401, and a form the parser cannot read is a 422."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.http.main import create_app
from app.store.db import make_engine
from app.store.keys import KeyStore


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
