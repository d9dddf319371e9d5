"""API keys: open with none, 401 without one once they exist, each key sees only its own jobs (others' are 404),
an admin key sees all; on SQLite and PostgreSQL. Also `mrs keys` and `mrs serve`'s refusal to listen open."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event, select

from app.config import Settings
from app.http.main import create_app
from app.store.db import make_engine
from app.store.keys import KeyStore, token_hash
from app.store.models import ApiKey
from app.store.queue import Queue
from solver import api

from harness import bearer, keyed_app

PROBLEM = api.example(n_frames=21, muscles=3)
BODY = {"problem": PROBLEM, "method": "static"}


@pytest.fixture
def app_and_keys(db_url: str):
    """The API with no key cache (so a key created or revoked counts at once), and a key store to change keys."""
    with keyed_app(db_url, key_cache_seconds=0) as client_and_store:
        yield client_and_store


def test_open_without_keys_then_closed_once_a_key_exists(app_and_keys) -> None:
    client, store = app_and_keys
    assert client.post("/jobs", json=BODY).status_code == 202
    _key, token = store.create("alice")
    response = client.get("/jobs")
    assert response.status_code == 401 and response.headers["www-authenticate"] == "Bearer"
    assert client.get("/jobs", headers=bearer("mrs_wrong")).status_code == 401
    assert client.get("/jobs", headers=bearer(token)).status_code == 200
    assert client.get("/health").status_code == 200  # health stays open for load balancers


def test_only_the_hash_of_a_token_is_stored(app_and_keys) -> None:
    _client, store = app_and_keys
    key, token = store.create("alice")
    with store.engine.connect() as conn:
        row = conn.execute(select(ApiKey).where(ApiKey.id == key["id"])).mappings().one()
    stored = " ".join(str(v) for v in dict(row).values())
    assert token not in stored and token_hash(token) in stored and len(token) > 40


def test_each_key_sees_and_changes_only_its_own_jobs_on_every_route(app_and_keys) -> None:
    client, store = app_and_keys
    _a, alice = store.create("alice")
    _b, bob = store.create("bob")
    _c, admin = store.create("root", admin=True)
    mine = client.post("/jobs", json=BODY, headers=bearer(alice)).json()["id"]
    theirs = client.post("/jobs", json=BODY, headers=bearer(bob)).json()["id"]
    listed = client.get("/jobs", headers=bearer(alice)).json()
    assert [j["id"] for j in listed["items"]] == [mine] and listed["total"] == 1
    for method, path in (("GET", f"/jobs/{theirs}"), ("GET", f"/jobs/{theirs}/result"),
                         ("POST", f"/jobs/{theirs}/cancel"), ("DELETE", f"/jobs/{theirs}")):
        response = client.request(method, path, headers=bearer(alice))
        assert response.status_code == 404, (method, path, response.text)
    assert client.get(f"/jobs/{theirs}", headers=bearer(bob)).json()["status"] == "queued"  # untouched
    assert client.get(f"/jobs/{mine}/result", headers=bearer(alice)).status_code == 409
    assert client.post(f"/jobs/{mine}/cancel", headers=bearer(alice)).json()["status"] == "cancelled"
    assert client.delete(f"/jobs/{mine}", headers=bearer(alice)).status_code == 204
    everyone = client.get("/jobs", headers=bearer(admin)).json()
    assert [j["id"] for j in everyone["items"]] == [theirs]
    assert client.post(f"/jobs/{theirs}/cancel", headers=bearer(admin)).json()["status"] == "cancelled"
    assert client.delete(f"/jobs/{theirs}", headers=bearer(admin)).status_code == 204


def test_the_cookie_carries_the_key_for_browsers(app_and_keys) -> None:
    client, store = app_and_keys
    _a, alice = store.create("alice")
    job = client.post("/jobs", json=BODY, headers=bearer(alice)).json()["id"]
    client.cookies.set("mrs_key", alice)
    assert client.get(f"/jobs/{job}").status_code == 200
    client.cookies.clear()
    assert client.get(f"/jobs/{job}").status_code == 401


def test_a_revoked_key_is_refused(app_and_keys) -> None:
    client, store = app_and_keys
    key, token = store.create("alice")
    store.create("bob")
    assert store.revoke(key["id"]) and not store.revoke(key["id"])
    assert client.get("/jobs", headers=bearer(token)).status_code == 401


def _key_queries(client: TestClient) -> list[str]:
    """The statements on the API's engine that read the keys table, as they run (the list grows)."""
    seen: list[str] = []

    def record(_conn, _cursor, statement: str, *_args) -> None:  # noqa: ANN001 - DBAPI objects
        if "api_keys" in statement:
            seen.append(statement)

    event.listen(client.app.state.keys.engine, "before_cursor_execute", record)
    return seen


def test_an_api_process_looks_a_key_up_once_per_key_cache_time(db_url: str) -> None:
    store = KeyStore(make_engine(db_url, pool_size=1))
    _a, alice = store.create("alice")
    with TestClient(create_app(Settings(database_url=db_url, key_cache_seconds=60))) as client:
        queries = _key_queries(client)
        assert all(client.get("/jobs", headers=bearer(alice)).status_code == 200 for _ in range(10))
        assert len(queries) == 1
        assert all(client.get("/jobs", headers=bearer("mrs_wrong")).status_code == 401 for _ in range(3))
        assert len(queries) == 4  # unknown tokens are not remembered, so a new key works at once
        assert all(client.get("/jobs").status_code == 401 for _ in range(3))  # whether any key exists: once
        assert len(queries) == 5
    store.engine.dispose()


def test_a_revoked_key_or_a_first_key_takes_effect_within_the_key_cache_time(db_url: str) -> None:
    store = KeyStore(make_engine(db_url, pool_size=1))
    _b, bob = store.create("bob")
    key, alice = store.create("alice")
    with TestClient(create_app(Settings(database_url=db_url, key_cache_seconds=0.3))) as client:
        assert client.get("/jobs", headers=bearer(alice)).status_code == 200
        store.revoke(key["id"])
        time.sleep(0.4)
        assert client.get("/jobs", headers=bearer(alice)).status_code == 401
    store.revoke(_b["id"])
    with TestClient(create_app(Settings(database_url=db_url, key_cache_seconds=0.3))) as client:
        assert client.get("/jobs").status_code == 200  # open: no active key
        store.create("carol")
        time.sleep(0.4)
        assert client.get("/jobs").status_code == 401
    store.engine.dispose()


def _mrs(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=120)


def test_cli_creates_lists_and_revokes_keys(sqlite_url: str) -> None:
    created = _mrs("keys", "create", "lab-pc", "--admin", "--database-url", sqlite_url)
    assert created.returncode == 0, created.stderr
    token = created.stdout.strip()
    key = KeyStore(make_engine(sqlite_url, pool_size=1)).lookup(token)
    assert key is not None and key["admin"] and key["name"] == "lab-pc"
    listed = _mrs("keys", "list", "--database-url", sqlite_url)
    assert key["id"] in listed.stdout and token not in listed.stdout
    assert _mrs("keys", "revoke", key["id"], "--database-url", sqlite_url).returncode == 0
    assert KeyStore(make_engine(sqlite_url, pool_size=1)).lookup(token) is None


def test_serve_refuses_a_network_address_without_keys(sqlite_url: str) -> None:
    refused = _mrs("serve", "--host", "0.0.0.0", "--port", "1", "--no-worker", "--database-url", sqlite_url)
    assert refused.returncode == 2 and "mrs keys create" in refused.stderr and "--allow-open" in refused.stderr


def test_report_problem_and_pages_are_scoped_to_the_key(app_and_keys) -> None:
    """The routes added for pages and import follow the same rule: another key's job is 404."""
    client, store = app_and_keys
    _a, alice = store.create("alice")
    _b, bob = store.create("bob")
    theirs = client.post("/jobs", json=BODY, headers=bearer(bob)).json()["id"]
    for path in (f"/jobs/{theirs}/report", f"/jobs/{theirs}/problem", f"/ui/jobs/{theirs}",
                 f"/ui/jobs/{theirs}/plots.json"):
        assert client.get(path, headers=bearer(alice)).status_code == 404, path
    assert client.get(f"/jobs/{theirs}/problem", headers=bearer(bob)).status_code == 200
    assert client.get("/ui/jobs").status_code == 401
    client.cookies.set("mrs_key", alice)
    page = client.get("/ui/jobs")
    assert page.status_code == 200 and theirs not in page.text
    client.cookies.clear()


def test_the_login_page_sets_the_cookie_for_a_valid_key_only(app_and_keys) -> None:
    client, store = app_and_keys
    _a, alice = store.create("alice")
    refused = client.post("/ui/login", data={"key": "mrs_wrong"}, follow_redirects=False)
    assert refused.status_code == 401 and "unknown or revoked" in refused.text
    accepted = client.post("/ui/login", data={"key": alice}, follow_redirects=False)
    assert accepted.status_code == 303 and accepted.cookies.get("mrs_key") == alice
    client.cookies.set("mrs_key", alice)
    assert client.get("/ui/jobs").status_code == 200
    client.cookies.clear()


def test_health_shows_the_job_a_worker_runs_to_an_admin_key_only(app_and_keys) -> None:
    client, store = app_and_keys
    queue = Queue(store.engine)
    job = client.post("/jobs", json=BODY).json()["id"]  # open: submitted by nobody's key
    queue.worker_seen("host:1:w", "host", 1, job)
    (open_worker,) = client.get("/health").json()["workers"]
    assert open_worker["current_job_id"] == job  # no key exists: the one user is admin
    _a, alice = store.create("alice")
    _r, root = store.create("root", admin=True)
    for headers in ({}, bearer(alice), bearer("mrs_wrong")):
        health = client.get("/health", headers=headers)
        assert health.status_code == 200, headers  # open to anyone, a wrong key included
        (worker,) = health.json()["workers"]
        assert worker["current_job_id"] is None and worker["pid"] == 1 and job not in health.text, headers
    client.cookies.set("mrs_key", alice)
    assert client.get("/health").json()["workers"][0]["current_job_id"] is None
    client.cookies.clear()
    assert client.get("/health", headers=bearer(root)).json()["workers"][0]["current_job_id"] == job
