"""What can be checked without a Docker engine: the Dockerfile, the README, the CLI and the packaged migrations."""

from __future__ import annotations

import fnmatch
import json
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from app.cli import build_parser
from app.http.main import create_app
from solver import api

ROOT = Path(__file__).resolve().parents[1]
DOCKERFILE = (ROOT / "Dockerfile").read_text()
README = (ROOT / "README.md").read_text()
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _instruction(name: str) -> list[str]:
    joined = re.sub(r"\\\n\s*", " ", DOCKERFILE)
    return [line[len(name):].strip() for line in joined.splitlines() if line.startswith(name + " ")]


def test_dockerfile_runs_mrs_serve_on_all_interfaces_as_in_the_readme() -> None:
    (cmd,) = _instruction("CMD")
    argv = json.loads(cmd)
    assert argv == ["mrs", "serve", "--host", "0.0.0.0", "--port", "8000"]
    assert PYPROJECT["project"]["scripts"]["mrs"] == "app.cli:main"
    args = build_parser().parse_args(argv[1:])
    assert args.command == "serve" and args.host == "0.0.0.0" and args.port == 8000
    assert " ".join(argv) in README
    assert "docker run" in README and "-p 8000:8000" in README and ":/data" in README


def test_dockerfile_is_slim_python_311_non_root_with_a_volume_and_a_healthcheck() -> None:
    assert _instruction("FROM") == ["python:3.11-slim"]
    (user,) = _instruction("USER")
    assert user not in ("root", "0")
    assert _instruction("VOLUME") == ['["/data"]']
    assert "MRS_DATABASE_URL=sqlite:////data/mrs.db" in DOCKERFILE
    (health,) = _instruction("HEALTHCHECK")
    assert "http://127.0.0.1:8000/health" in health
    assert "/health" in create_app().openapi()["paths"]
    for copied in _instruction("COPY"):
        for source in copied.split()[:-1]:
            assert (ROOT / source).exists(), source
    assert 'pip install -c constraints.txt ".${EXTRAS:+[$EXTRAS]}"' in DOCKERFILE  # the pins CI tests with
    assert any("constraints.txt" in copied.split()[:-1] for copied in _instruction("COPY"))
    assert "ARG EXTRAS=opensim" in DOCKERFILE  # the OpenSim importer is installed by default


def test_readme_quick_start_and_ci_run_the_same_test_command() -> None:
    quick = README.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    assert "pip install -e '.[test]' && mrs serve" in quick
    assert "pip install -e '.[test,opensim]' && python -m pytest -q" in quick  # the same install as CI's
    ci = (ROOT / ".ci" / "run").read_text()
    assert "pip install --quiet -c constraints.txt -e '.[test,opensim]'" in ci  # CI also runs the OpenSim tests
    steps = [line.strip() for line in ci.splitlines() if line.strip() and not line.startswith("#")]
    assert steps[-1] == "python -m pytest -q" and [s for s in steps if "pytest" in s] == [steps[-1]]
    assert "ruff check ." in steps[:-1]  # lint before the tests


def test_constraints_pin_every_dependency_within_the_pyproject_ranges() -> None:
    lines = (ROOT / "constraints.txt").read_text().splitlines()
    assert lines[0].startswith("# ") and "pip freeze --exclude-editable" in lines[0]  # how to regenerate
    pins = dict(line.split("==") for line in lines[1:])
    pins = {canonicalize_name(name): version for name, version in pins.items()}
    project = PYPROJECT["project"]
    needed = project["dependencies"] + [r for extra in project["optional-dependencies"].values() for r in extra]
    for text in needed:
        requirement = Requirement(text)
        if requirement.marker is not None and not requirement.marker.evaluate():
            continue
        version = pins.get(canonicalize_name(requirement.name))
        assert version is not None, f"{requirement.name} is not pinned in constraints.txt"
        assert requirement.specifier.contains(version, prereleases=True), f"{requirement.name}=={version}: {text}"


def test_cli_has_every_command_and_the_solver_flags() -> None:
    parser = build_parser()
    for argv in (["serve", "--workers", "2", "--no-worker"], ["worker", "--concurrency", "3"], ["migrate"],
                 ["demo", "--server", "http://127.0.0.1:9", "--key", "mrs_x"],
                 shlex.split("solve p.json --method static --mesh-intervals 10 --tendon rigid "
                             "--initial-guess static --transcription trapezoidal --coordinates natural "
                             "--cost forces-squared --activation-dynamics --nodes 5 --tolerance 1e-6 -o r.json"),
                 shlex.split("study p.json --method static --mesh-intervals 10 -o s.json")):
        args = parser.parse_args(argv)
        assert args.command == argv[0] and callable(args.func)


def test_cli_choices_are_the_solvers() -> None:
    parser = build_parser()
    options = api.describe_options()
    args = parser.parse_args(shlex.split("solve p.json --method tendon-force-implicit --mesh-intervals 7"))
    assert args.method == "tendon-force-implicit" and args.mesh_intervals == 7
    assert parser.parse_args(["demo"]).method == "static"
    assert parser.parse_args(["study", "p.json"]).method is None
    solve = next(a for a in parser._subparsers._group_actions[0].choices["solve"]._actions
                 if a.dest == "transcription")
    assert list(solve.choices) == list(options["fiber-length-implicit"]["transcription"]["choices"])
    helps = subprocess.run([sys.executable, "-m", "app.cli", "solve", "--help"], capture_output=True, text=True,
                           timeout=60)
    assert helps.returncode == 0 and "--method" in helps.stdout and "--formulation" not in helps.stdout


def test_every_mrs_command_sets_single_threaded_blas_before_numpy_loads(tmp_path: Path) -> None:
    code = ("import os, sys\n"
            "from app.cli import THREAD_ENV, main\n"
            "assert 'numpy' not in sys.modules, 'importing the CLI loaded numpy before main() set the threads'\n"
            "main(['example', 'synthetic-leg', '-o', sys.argv[1]])\n"
            "assert 'numpy' in sys.modules\n"
            "print(*(os.environ[name] for name in THREAD_ENV))\n")
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path / "leg.json")], capture_output=True,
                          text=True, timeout=60, env={**os.environ, "OPENBLAS_NUM_THREADS": "4"})
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[-3:] == ["1", "1", "1"]


def test_migrations_are_packaged_and_run_from_any_directory(tmp_path: Path) -> None:
    patterns = PYPROJECT["tool"]["setuptools"]["package-data"]["migrations"]
    needed = [p.relative_to(ROOT / "migrations").as_posix() for p in (ROOT / "migrations").rglob("*")
              if p.suffix in (".py", ".mako") and "__pycache__" not in p.parts]
    for name in needed:
        if "/" in name and name.endswith(".py") or name.endswith(".mako"):
            assert any(fnmatch.fnmatch(name, pattern) for pattern in patterns), name
    url = f"sqlite:///{tmp_path / 'm.db'}"
    done = subprocess.run([sys.executable, "-m", "app.cli", "migrate", "--database-url", url],
                          cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    from alembic.script import ScriptDirectory

    from app.store.migrate import alembic_config

    head = ScriptDirectory.from_config(alembic_config(url)).get_current_head()
    assert f"revision {head}" in done.stdout


def test_readme_documents_every_setting() -> None:
    from app.config import Settings

    missing = [f"MRS_{name.upper()}" for name in Settings.model_fields if f"`MRS_{name.upper()}`" not in README]
    assert missing == []
