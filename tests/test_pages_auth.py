"""Signing in to the /ui/ pages once the service has API keys, in a real browser (Debian's chromium driven by
Playwright) against a real `mrs serve`: a page asked for without a valid key redirects to the sign-in page, which
brings the user back (to local /ui pages only), while the API and the pages' JSON keep their 401s."""

from __future__ import annotations

from typing import Iterator
from urllib.parse import parse_qs, urlsplit

import httpx
import pytest

from app.http.pages.routes import safe_next
from app.store.db import make_engine
from app.store.keys import KeyStore
from solver import api
from tests.browser import NEEDS_BROWSER, checked_page, launched
from tests.harness import ServiceProcess, bearer

sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[test]')")
pytestmark = NEEDS_BROWSER
REQUIRED = "an API key is required: send Authorization: Bearer <token> (see `mrs keys create`)"
BODY = {"problem": api.example(n_frames=21, muscles=3), "method": "static"}


@pytest.fixture(scope="module")
def browser() -> Iterator["sync_api.Browser"]:
    """One headless chromium for the module's tests (each test gets its own context: no shared cookies)."""
    with launched() as browser:
        yield browser


@pytest.fixture
def page(browser: "sync_api.Browser") -> Iterator["sync_api.Page"]:
    """A fresh browser context (signed out) and its page; fails the test on any JavaScript error."""
    with checked_page(browser) as page:
        yield page


@pytest.fixture(scope="module")
def keyed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[ServiceProcess, KeyStore]]:
    """`mrs serve` (no worker: jobs stay queued) whose database has an API key, and a store to add and revoke keys;
    no key cache, so that a revoked key counts at once."""
    tmp = tmp_path_factory.mktemp("keyed")
    url = f"sqlite:///{tmp / 'keyed.db'}"
    service = ServiceProcess(url, tmp / "serve.log", workers=0, env={"MRS_KEY_CACHE_SECONDS": "0"}).start()
    engine = make_engine(url, pool_size=1)
    store = KeyStore(engine)
    store.create("first")
    yield service, store
    engine.dispose()
    service.stop(timeout=30)


@pytest.fixture(scope="module")
def open_service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServiceProcess]:
    """`mrs serve` with no API key: open, as on one person's machine."""
    tmp = tmp_path_factory.mktemp("open")
    service = ServiceProcess(f"sqlite:///{tmp / 'open.db'}", tmp / "serve.log", workers=0).start()
    yield service
    service.stop(timeout=30)


def _submit(service: ServiceProcess, token: str) -> str:
    """A job of ``token``'s key (it stays queued); its id."""
    with service.client() as client:
        response = client.post("/jobs", json=BODY, headers=bearer(token))
    assert response.status_code == 202, response.text
    return response.json()["id"]


def _redirects(response: "sync_api.Response | None") -> list[tuple[int, str]]:
    """The redirects a navigation went through, first first: (status, path and query of the URL redirected)."""
    chain = []
    request = response.request.redirected_from if response is not None else None
    while request is not None:
        parts = urlsplit(request.url)
        chain.append((request.response().status, f"{parts.path}?{parts.query}" if parts.query else parts.path))
        request = request.redirected_from
    return chain[::-1]


def _login_query(page: "sync_api.Page") -> dict[str, list[str]]:
    """The sign-in page's query, checking that the browser is on it."""
    parts = urlsplit(page.url)
    assert parts.path == "/ui/login", page.url
    return parse_qs(parts.query)


def _sign_in(page: "sync_api.Page", token: str) -> None:
    """Fill the sign-in form and send it, waiting for the page it leads to."""
    page.fill("input[name=key]", token)
    with page.expect_navigation():
        page.click("form[action='/ui/login'] button[type=submit]")


@pytest.mark.parametrize("asked", ["/ui/jobs/{job}?trial=0", "/ui/jobs?page=1&status=queued", "/ui/submit"])
def test_a_page_without_a_key_redirects_to_sign_in_then_back(
        keyed: tuple[ServiceProcess, KeyStore], page: "sync_api.Page", asked: str) -> None:
    service, store = keyed
    _key, token = store.create("alice")
    asked = asked.format(job=_submit(service, token))
    response = page.goto(f"{service.url}{asked}")
    assert response is not None and response.status == 200
    assert _redirects(response) == [(303, asked)]
    assert _login_query(page) == {"next": [asked]}  # no note: the key was missing, not refused
    assert page.locator("[role=alert]").count() == 0
    _sign_in(page, token)
    parts = urlsplit(page.url)
    assert f"{parts.path}?{parts.query}".rstrip("?") == asked
    assert page.locator("h1").count() == 1 and "Sign in" not in page.inner_text("h1")


@pytest.mark.parametrize("start", ["/", "/ui", "/ui/?page=1&status=queued"])
def test_the_root_and_ui_lead_to_sign_in_for_the_jobs_list_keeping_the_query(
        keyed: tuple[ServiceProcess, KeyStore], page: "sync_api.Page", start: str) -> None:
    service, store = keyed
    _key, token = store.create("bob")
    page.goto(f"{service.url}{start}")
    expected = "/ui/jobs?page=1&status=queued" if "?" in start else "/ui/jobs"
    assert _login_query(page) == {"next": [expected]}
    _sign_in(page, token)
    parts = urlsplit(page.url)
    assert f"{parts.path}?{parts.query}".rstrip("?") == expected
    assert page.locator("table, .muted").count() > 0


def test_a_revoked_key_sends_the_page_to_sign_in_with_a_note(
        keyed: tuple[ServiceProcess, KeyStore], page: "sync_api.Page") -> None:
    service, store = keyed
    key, token = store.create("carol")
    job = _submit(service, token)
    page.goto(f"{service.url}/ui/login?next=/ui/jobs/{job}")
    _sign_in(page, token)
    assert urlsplit(page.url).path == f"/ui/jobs/{job}"
    assert store.revoke(key["id"])
    page.reload()
    assert _login_query(page) == {"next": [f"/ui/jobs/{job}"], "reason": ["refused"]}
    assert "revoked" in page.inner_text("[role=alert]")
    page.goto(f"{service.url}/ui/login?next=/ui/jobs&reason=<b>spoofed</b>")  # the note is never the URL's text
    assert page.locator("[role=alert]").count() == 0 and "spoofed" not in page.content()


@pytest.mark.parametrize("target", ["https://evil.example/", "//evil.example", "/\\evil.example", "/ui/../evil",
                                    "/ui/%2e%2e/evil", "javascript:alert(1)", "/docs"])
def test_sign_in_goes_only_to_a_local_page(
        keyed: tuple[ServiceProcess, KeyStore], page: "sync_api.Page", target: str) -> None:
    service, store = keyed
    _key, token = store.create("dave")
    elsewhere: list[str] = []
    page.on("request", lambda r: elsewhere.append(r.url) if not r.url.startswith(service.url) else None)
    page.goto(f"{service.url}/ui/login?{httpx.QueryParams({'next': target})}")
    assert page.input_value("input[name=next]") == "/ui/jobs"
    _sign_in(page, token)
    assert page.url == f"{service.url}/ui/jobs" and not elsewhere

    # a form posted with a forged next is refused the same way
    with httpx.Client(base_url=service.url) as client:
        response = client.post("/ui/login", data={"key": token, "next": target})
    assert response.status_code == 303 and response.headers["location"] == "/ui/jobs"


def test_the_api_and_the_pages_json_still_answer_401_json(
        keyed: tuple[ServiceProcess, KeyStore], page: "sync_api.Page") -> None:
    service, store = keyed
    _key, token = store.create("erin")
    job = _submit(service, token)
    with httpx.Client(base_url=service.url) as client:
        for path in ("/jobs", f"/jobs/{job}", f"/jobs/{job}/report", "/batches/none", f"/ui/jobs/{job}/plots.json"):
            for accept in ("application/json", "text/html,application/xhtml+xml,*/*;q=0.8"):
                response = client.get(path, headers={"Accept": accept})
                assert response.status_code == 401 and response.json() == {"detail": REQUIRED}, (path, accept)
                assert response.headers["www-authenticate"] == "Bearer"
        revoked = client.get("/jobs", headers=bearer("mrs_wrong"))
        assert revoked.status_code == 401 and revoked.json() == {"detail": "unknown or revoked API key"}
        for path in ("/ui/jobs", f"/ui/jobs/{job}"):  # a script (no text/html) reading a page gets the 401 too
            assert client.get(path).status_code == 401
        assert client.post(f"/ui/jobs/{job}/cancel").status_code == 401
        assert client.get("/health").status_code == 200 and client.get("/docs").status_code == 200

    # the pages' own JavaScript fetches get the JSON 401, not the sign-in page
    page.goto(f"{service.url}/ui/login")
    fetched = page.evaluate("""paths => Promise.all(paths.map(p => fetch(p, {credentials: 'same-origin'})
        .then(async r => [r.status, r.redirected, await r.json()])))""", ["/jobs", f"/ui/jobs/{job}/plots.json"])
    assert fetched == [[401, False, {"detail": REQUIRED}]] * 2


@pytest.mark.parametrize(("start", "landing"), [("/ui/jobs", "/ui/jobs"), ("/", "/ui/jobs"),
                                                ("/ui?page=1&status=failed", "/ui/jobs?page=1&status=failed")])
def test_without_keys_the_pages_open_directly(open_service: ServiceProcess, page: "sync_api.Page",
                                              start: str, landing: str) -> None:
    response = page.goto(f"{open_service.url}{start}")
    assert response is not None and response.status == 200
    parts = urlsplit(page.url)
    assert f"{parts.path}?{parts.query}".rstrip("?") == landing
    assert all(status == 307 for status, _ in _redirects(response))
    assert page.locator("form[action='/ui/login']").count() == 0


def test_without_keys_a_job_page_and_the_login_page_are_as_before(open_service: ServiceProcess,
                                                                  page: "sync_api.Page") -> None:
    with open_service.client() as client:
        job = client.post("/jobs", json=BODY).json()["id"]
        assert client.get("/jobs").status_code == 200 and client.get("/docs").status_code == 200
    response = page.goto(f"{open_service.url}/ui/jobs/{job}")
    assert response is not None and response.status == 200 and _redirects(response) == []
    assert page.goto(f"{open_service.url}/ui/login").status == 200


@pytest.mark.parametrize(("target", "kept"), [
    ("/ui/jobs/abc?trial=2", True), ("/ui/jobs?page=3&status=failed", True), ("/ui", True), ("/ui/submit", True),
    ("https://evil.example/", False), ("//evil.example", False), ("/\\evil.example", False), ("\\\\evil", False),
    ("/ui/../evil", False), ("/ui/%2E%2E/evil", False), ("/ui\t/jobs", False), ("/uievil", False),
    ("/ui/login?next=//evil", False), ("", False), (None, False), ("http:/ui/jobs", False)])
def test_safe_next_keeps_local_pages_only(target: str | None, kept: bool) -> None:
    assert safe_next(target) == (target if kept else "/ui/jobs")

