"""Schemathesis against a real `mrs serve`: no generated request may get a 5xx, an undocumented status, or an
answer whose body, content type or headers break the live ``/openapi.json``; schema-invalid input is refused.

It runs schemathesis' CLI (all its phases: examples, coverage, fuzzing, and stateful chains that follow the
``Location`` of created jobs into cancel/result/report/problem/delete, so real solved and cancelled jobs are
checked too). The CLI rather than ``schemathesis.pytest.from_fixture``: the latter reads pytest's private
``Function._nodeid``, which pytest 9 no longer has, and a module-level schema would need the service at import.

No operation is excluded: ``POST /jobs/import`` gets generated multipart forms (garbage files are queued and
fail in the worker, which is fine), and ``DELETE`` only removes finished jobs, so it cannot wipe what other
cases need.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path
from typing import Iterator

import pytest

from harness import ServiceProcess

pytestmark = [pytest.mark.slow, pytest.mark.skipif(
    importlib.util.find_spec("schemathesis") is None,
    reason="schemathesis is not installed (pip install -e '.[test]')")]

#: What fails the run: a 5xx, a status the operation does not document, an answer that breaks its schema, and
#: schema-invalid input that is not refused. Not checked: positive_data_acceptance (the solver's rules, e.g.
#: strictly increasing time, are stricter than JSON Schema can say), the auth checks (this service has no key,
#: so it is open by design; tests/test_auth.py covers keys), allow_header_conformance and unsupported_method
#: (Starlette's 405 names only the first route matching the path; routing, not this API's contract).
CHECKS = ("not_a_server_error", "status_code_conformance", "response_schema_conformance",
          "content_type_conformance", "response_headers_conformance", "negative_data_rejection")
#: Generated cases per operation and phase: about three minutes for all twelve operations on two cores.
EXAMPLES_PER_OPERATION = 200
#: One schemathesis worker: with two threads, hypothesis parses lambda sources concurrently and CPython 3.11's
#: ast module, whose recursion counter is shared by the interpreter, fails with "AST constructor recursion depth
#: mismatch" (cpython gh-106905), a runtime error of the fuzzer rather than a finding about this API.
FUZZ_WORKERS = 1
#: A bound on the whole run, far above its usual length, so a hung request cannot stall CI.
RUN_TIMEOUT_SECONDS = 900
#: Crashes of schemathesis' own case generator, not findings about this API: now and then, mutating a multipart
#: ``format: binary`` field for negative data fails before any request is sent (its issue #4268 is of this kind).
#: Such an operation's phase ends early; any other error, and every failure, still fails the test.
FUZZER_CRASHES = ("Unsupported type: 'Binary'", "Unsupported type: 'bytes'")


def _sections(stdout: str) -> dict[str, str]:
    """The run's report by section (``ERRORS``, ``FAILURES``, ``WARNINGS``, ``SUMMARY``...): ``=== NAME ===`` lines."""
    parts = re.split(r"^=+ ([A-Z ]+) =+$", stdout, flags=re.MULTILINE)
    return {name.strip(): body for name, body in zip(parts[1::2], parts[2::2])}


def _errors(section: str) -> list[str]:
    """The entries of the ERRORS section, one per operation (each headed by a ``____ OPERATION ____`` line)."""
    return [entry for entry in re.split(r"^_{3,} .+ _{3,}$", section, flags=re.MULTILINE)[1:] if entry.strip()]


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServiceProcess]:
    """One real service with one worker, so submitted jobs really run, finish and have results and reports."""
    tmp = Path(tmp_path_factory.mktemp("fuzz"))
    # long polls held 0.1 s at most: generated waits of up to 30 s on queued jobs would stretch the run by minutes
    service = ServiceProcess(f"sqlite:///{tmp / 'fuzz.db'}", tmp / "serve.log", workers=1,
                             env={"MRS_MAX_WAIT_SECONDS": "0.1"}).start()
    yield service
    service.stop(timeout=30)


def test_no_generated_request_gets_a_server_error_or_an_undocumented_answer(service: ServiceProcess,
                                                                             tmp_path: Path) -> None:
    args = [sys.executable, "-m", "schemathesis.cli", "run", f"{service.url}/openapi.json",
            "--checks", ",".join(CHECKS), "--max-examples", str(EXAMPLES_PER_OPERATION),
            "--workers", str(FUZZ_WORKERS),
            "--request-timeout", "30", "--generation-database", "none", "--no-color",
            "--suppress-health-check", "all"]
    run = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=RUN_TIMEOUT_SECONDS)
    summary = run.stdout[-20000:] + run.stderr[-3000:]
    print("\n".join(run.stdout.splitlines()[-22:]))  # the run's summary (pytest -s shows it)
    sections = _sections(run.stdout)
    unexplained = [e for e in _errors(sections.get("ERRORS", "")) if not any(c in e for c in FUZZER_CRASHES)]
    assert "FAILURES" not in sections and not unexplained, f"schemathesis found failures:\n{summary}"
    if run.returncode != 0:  # only known crashes of the generator itself: say so, and check that that is all
        assert "ERRORS" in sections, f"schemathesis failed without a report of why:\n{summary}"
        print(f"schemathesis' own generator crashed ({', '.join(FUZZER_CRASHES)}); no finding about the API")
    assert re.search(r"Test cases:\s+[1-9]\d* generated", run.stdout), f"schemathesis generated no case:\n{summary}"
    log = service.log()
    assert "Traceback" not in log, f"the service logged a traceback:\n{log[-5000:]}"
