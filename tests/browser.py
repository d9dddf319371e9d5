"""A real browser for the page tests: Debian's chromium (Playwright cannot download browsers here), launched
headless, and pages that fail their test on any JavaScript error."""

from __future__ import annotations

import shutil
from contextlib import contextmanager
from typing import Any, Iterator

import pytest

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--no-first-run"]
#: The marks of a test module that needs the browser: slow, and skipped without chromium.
NEEDS_BROWSER = [pytest.mark.slow, pytest.mark.skipif(shutil.which(CHROMIUM) is None,
                                                      reason=f"no browser at {CHROMIUM} (apt-get install -y chromium)")]


@contextmanager
def launched() -> Iterator[Any]:
    """A headless chromium driven by Playwright (the test is skipped when Playwright is not installed)."""
    sync_api = pytest.importorskip("playwright.sync_api",
                                   reason="playwright is not installed (pip install -e '.[test]')")
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield browser
        browser.close()


@contextmanager
def checked_page(browser: Any, **context: Any) -> Iterator[Any]:
    """A page in a fresh browser context (no cookies shared with other tests); the test fails on any JavaScript
    error the page raised."""
    browser_context = browser.new_context(**context)
    page = browser_context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    yield page
    browser_context.close()
    assert not errors, f"JavaScript errors: {errors}"
