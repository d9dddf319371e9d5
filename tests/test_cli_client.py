"""The client commands `mrs demo` and `mrs submit` take the service and its key alike (--server/MRS_SERVER,
--key/MRS_API_KEY) and end with one line and the same exit codes; against no server and a real keyed `mrs serve`."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Iterator

import pytest

from app.cli import build_parser
from app.store.db import make_engine
from app.store.keys import KeyStore
from app.store.migrate import upgrade

from harness import ServiceProcess, free_port

pytestmark = pytest.mark.slow


def _mrs(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """`mrs ARGS` with no MRS_SERVER or MRS_API_KEY from the caller's environment unless ``env`` gives them."""
    base = {k: v for k, v in os.environ.items() if k not in ("MRS_SERVER", "MRS_API_KEY")}
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=300,
                          env={**base, **(env or {})})


@pytest.fixture(scope="module")
def keyed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[ServiceProcess, str, str]]:
    """A real `mrs serve` with one worker whose database has a key; yields it, the key's token and a leg file."""
    folder = tmp_path_factory.mktemp("keyed")
    url = f"sqlite:///{folder / 'mrs.db'}"
    upgrade(url)
    engine = make_engine(url, pool_size=1)
    _key, token = KeyStore(engine).create("alice")
    engine.dispose()
    leg = folder / "leg.json"
    assert _mrs("example", "synthetic-2dof", "-o", str(leg)).returncode == 0
    with ServiceProcess(url, folder / "serve.log", workers=1) as service:
        yield service, token, str(leg)


def test_both_commands_share_the_server_and_key_options() -> None:
    parser = build_parser()
    for argv in (["demo"], ["submit", "p.json", "--method", "static"]):
        args = parser.parse_args([*argv, "--server", "http://h:1", "--key", "mrs_k"])
        assert (args.server, args.key) == ("http://h:1", "mrs_k"), argv
    with pytest.raises(SystemExit):
        parser.parse_args(["demo", "--url", "http://h:1"])  # the 0.1 name is gone


@pytest.mark.parametrize("how", ["flag", "environment"])
def test_no_server_is_one_line_and_exit_1_for_demo_and_submit(how: str, tmp_path: Path) -> None:
    server = f"http://127.0.0.1:{free_port()}"
    problem = tmp_path / "leg.json"
    assert _mrs("example", "synthetic-2dof", "-o", str(problem)).returncode == 0
    flag, env = (["--server", server], None) if how == "flag" else ([], {"MRS_SERVER": server})
    for argv in (["demo", *flag], ["submit", str(problem), "--method", "static", *flag]):
        done = _mrs(*argv, env=env)
        assert done.returncode == 1, done.stderr
        assert done.stderr.splitlines() == [f"error: server: {server}: connection refused (is mrs serve running "
                                            "there?)"], done.stderr
        assert done.stdout == ""


def test_demo_with_a_key_works_against_a_keyed_service(keyed: tuple[ServiceProcess, str, str]) -> None:
    service, token, _leg = keyed
    small = ["--example", "synthetic-2dof", "--timeout", "120"]
    refused = _mrs("demo", "--server", service.url, *small)
    assert refused.returncode == 2
    hint = "hint: give the key with --key mrs_... or the MRS_API_KEY environment variable"
    assert refused.stderr.splitlines() == ["error: an API key is required: send Authorization: Bearer <token> "
                                           "(see `mrs keys create`)", hint]
    wrong = _mrs("demo", "--server", service.url, "--key", "mrs_wrong", *small)
    assert wrong.returncode == 2 and wrong.stderr.splitlines() == ["error: unknown or revoked API key", hint]
    for argv, env in ((["--server", service.url, "--key", token], None),
                      ([], {"MRS_SERVER": service.url, "MRS_API_KEY": token})):
        done = _mrs("demo", *argv, *small, env=env)
        assert done.returncode == 0, done.stdout + done.stderr
        assert "succeeded" in done.stdout and "peak activation" in done.stdout


def test_submit_takes_the_key_and_server_from_the_environment(keyed: tuple[ServiceProcess, str, str]) -> None:
    service, token, leg = keyed
    done = _mrs("submit", leg, "--method", "static", "--wait", env={"MRS_SERVER": service.url, "MRS_API_KEY": token})
    assert done.returncode == 0 and "succeeded" in done.stderr, done.stderr
    refused = _mrs("submit", leg, "--method", "static", env={"MRS_SERVER": service.url})
    assert refused.returncode == 2 and refused.stderr.startswith("error: an API key is required")


def test_demo_refusals_are_one_line_with_exit_2() -> None:
    bad_options = _mrs("demo", "--options", "{oops", "--server", "http://127.0.0.1:9")
    assert bad_options.returncode == 2 and bad_options.stderr.splitlines() == [
        "error: options: is not JSON: Expecting property name enclosed in double quotes"]
    bad_example = _mrs("demo", "--example", "synthetic-2dof", "--muscles", "40", "--server", "http://127.0.0.1:9")
    assert bad_example.returncode == 2 and len(bad_example.stderr.splitlines()) == 1
    assert bad_example.stderr.startswith("error: example: ")


def test_a_jobs_progress_line_grows_with_its_iterations_and_is_full_once_it_succeeded() -> None:
    import io
    from types import SimpleNamespace

    from app.cli.client import ProgressLine

    stream = io.StringIO()
    line = ProgressLine(stream)
    progress = {"iteration": 26, "objective": 0.5, "infeasibility": 1e-9}
    line(SimpleNamespace(status="running", progress={"phase": "compiling 5 point function(s)"}, finished=False))
    line(SimpleNamespace(status="running", progress=progress, finished=False))
    line(SimpleNamespace(status="succeeded", progress=progress, finished=True))
    compiling, running, succeeded = stream.getvalue().splitlines()[:3]
    assert compiling.endswith("  compiling 5 point function(s)")
    assert f"[{'#' * 13:<30s}]" in running
    assert f"[{'#' * 30}]" in succeeded
