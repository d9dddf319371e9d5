"""`mrs solve` and `mrs study` as a user runs them: real processes on a synthesized problem file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solver import api

from shared_data import needs_shared_data, shared_path


@pytest.fixture(scope="module")
def problem_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "problem.json"
    path.write_text(json.dumps(api.example(n_frames=21, duration=0.5, muscles=4)))
    return path


def mrs(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=300)


def test_solve_writes_the_result_and_prints_a_summary(problem_file, tmp_path):
    out = tmp_path / "result.json"
    run = mrs("solve", str(problem_file), "--method", "tendon-force-implicit", "--mesh-intervals", "20",
              "-o", str(out))
    assert run.returncode == 0, run.stderr
    assert "converged        True" in run.stdout and "reserve hip_flexion" in run.stdout
    result = json.loads(out.read_text())
    assert result["converged"] and result["settings"]["mesh_intervals"] == 20
    assert np.array(result["excitations"]).shape == (41, 4)  # Hermite-Simpson: nodes and midpoints


def test_solve_to_stdout_keeps_the_summary_on_stderr(problem_file):
    run = mrs("solve", str(problem_file), "--method", "static", "-o", "-")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["method"] == "static"
    assert "objective" in run.stderr


def test_unknown_option_is_a_clear_error(problem_file):
    run = mrs("solve", str(problem_file), "--method", "static", "--option", "mesh_interval=5")
    assert run.returncode == 2
    assert "options.mesh_interval" in run.stderr and "Traceback" not in run.stderr


def test_study_prints_the_table_and_writes_rows(problem_file, tmp_path):
    out = tmp_path / "study.json"
    run = mrs("study", str(problem_file), "--method", "fiber-length-implicit", "--mesh-intervals", "10",
              "-o", str(out))
    assert run.returncode == 0, run.stderr
    assert "mesh_acc" in run.stdout and "robustness" in run.stdout
    study = json.loads(out.read_text())
    assert [row["method"] for row in study["rows"]] == ["fiber-length-implicit", "static"]
    row = study["rows"][0]
    assert row["converged"] and row["mesh_accuracy"] > 0 and row["initial_guess_robustness"] >= 0
    assert study["settings"]["edge_seconds"] == 0.05


@needs_shared_data[0]
@needs_shared_data[1]
def test_the_parameter_optimization_study_prints_its_table_and_writes_it(tmp_path):
    out = tmp_path / "st2.json"
    run = mrs("study", str(shared_path("gait10dof18musc_legraise_r.json")), "--method", "parameter-optimization",
              "-o", str(out))
    assert run.returncode == 0, run.stderr
    table = run.stdout.splitlines()[-5:]
    assert table[0].split()[:4] == ["coordinates", "conv", "vars", "eqs"]
    assert table[2].split()[:4] == ["generalized", "True", "671", "305"]
    assert table[3].split()[:4] == ["natural", "True", "854", "488"]
    assert table[4].startswith("cost mechanical-energy (J); max |F_generalized - F_natural| ")
    assert [row["coordinates"] for row in json.loads(out.read_text())["rows"]] == ["generalized", "natural"]
