"""The `mrs` commands on bad input files, unwritable outputs and odd results: one `error: ...` line on stderr and exit
code 2 (never a traceback), a summary that prints what it cannot format as `n/a`, and a result written before it."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from app.cli import THREAD_ENV, main
from app.cli import solve as cli_solve
from solver import api
from solver.analysis.study import format_table


def mrs(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=300,
                          cwd=cwd)


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("cli_errors")


@pytest.fixture(scope="module")
def problem() -> dict:
    return api.example(n_frames=21, duration=0.5, muscles=4)


@pytest.fixture(scope="module")
def problem_file(folder: Path, problem: dict) -> Path:
    path = folder / "problem.json"
    path.write_text(json.dumps(problem))
    return path


@pytest.fixture(scope="module")
def static(problem: dict) -> api.Result:
    return api.solve(problem, "static")


@pytest.fixture(scope="module")
def result_file(folder: Path, static: api.Result) -> Path:
    path = folder / "result.json"
    path.write_text(json.dumps(static.to_dict()))
    return path


@pytest.fixture(scope="module")
def junk(folder: Path) -> Path:
    path = folder / "junk.json"
    path.write_bytes(bytes(range(128, 256)) * 8)  # not UTF-8 at its first byte
    return path


def _one_error(run: subprocess.CompletedProcess, message: str) -> None:
    """The command refused its input: exit 2, exactly ``error: <message>`` on stderr, nothing on stdout."""
    assert (run.returncode, run.stderr, run.stdout) == (2, f"error: {message}\n", "")


# --- 1. the parameter-optimization study's table -----------------------------------------------------------------

def _planar_row(coordinates: str, n_variables: int, n_constraints: int) -> dict:
    """A row as solver/methods/planar_leg/optimize.py's study makes it (the leg-raise file's figures)."""
    return {"coordinates": coordinates, "n_variables": n_variables, "n_constraints": n_constraints,
            "n_constraints_activation_dynamics": 854, "cost": 60.235915981952516,
            "cost_from_zero": 60.235915981952516, "cost_activation_dynamics": 60.237859698980266, "cost_unit": "J",
            "seconds_from_zero": 0.0266, "seconds_from_static": 0.0198, "seconds_activation_dynamics_from_static":
            0.1034, "iterations_from_zero": 30, "iterations_from_static": 21, "iterations_activation_dynamics": 28,
            "static_guess_seconds": 0.044, "converged": True}


def test_the_parameter_optimization_study_prints_its_table() -> None:
    study = {"rows": [_planar_row("generalized", 671, 305), _planar_row("natural", 854, 488)],
             "cost": "mechanical-energy", "cost_unit": "J", "max_force_difference_N": 6.0171e-05,
             "max_force_difference_over_fmax": 4.2413e-08}
    lines = format_table(study).splitlines()
    assert lines[0].split() == ["coordinates", "conv", "vars", "eqs", "cost", "cost_act", "s_zero", "s_static",
                                "s_act", "it_zero", "it_static", "it_act"]
    assert set(lines[1]) == {"-"} and len(lines[1]) == len(lines[0])
    assert lines[2].split() == ["generalized", "True", "671", "305", "60.2359", "60.2379", "0.027", "0.020", "0.103",
                                "30", "21", "28"]
    assert lines[3].split()[:4] == ["natural", "True", "854", "488"]
    assert lines[4] == "cost mechanical-energy (J); max |F_generalized - F_natural| 6.02e-05 N (4.24e-08 Fmax)"
    assert api.format_study(study) == format_table(study)


# --- 2. input files that are not UTF-8 text ----------------------------------------------------------------------

@pytest.mark.parametrize("command, what", [
    (["solve", "{junk}", "--method", "static"], "problem file"),
    (["study", "{junk}"], "problem file"),
    (["plot", "{junk}", "-o", "{folder}/f.svg"], "result file"),
    (["calibrate", "{junk}"], "problem file"),
    (["submit", "{junk}", "--method", "static", "--server", "http://127.0.0.1:9"], "problem file"),
])
def test_a_file_that_is_not_text_is_one_error_line(command: list[str], what: str, junk: Path, folder: Path) -> None:
    run = mrs(*[part.format(junk=junk, folder=folder) for part in command])
    _one_error(run, f"{junk}: not a text file (UTF-8); a {what} is JSON text")


def test_plot_a_problem_that_is_not_text(junk: Path, result_file: Path, folder: Path) -> None:
    run = mrs("plot", str(result_file), "--problem", str(junk), "-o", str(folder / "f.svg"))
    _one_error(run, f"{junk}: not a text file (UTF-8); a problem file is JSON text")


# --- 3. outputs that cannot be written, refused before the solve -------------------------------------------------

def test_solve_refuses_an_output_in_a_missing_directory_before_solving(problem_file: Path, folder: Path) -> None:
    target = folder / "no-such-dir" / "x.json"
    run = mrs("solve", str(problem_file), "--method", "static", "-o", str(target))
    _one_error(run, f"--output '{target}': cannot write: the directory '{target.parent}' does not exist")


def test_solve_refuses_an_output_that_is_a_directory(problem_file: Path, folder: Path) -> None:
    run = mrs("solve", str(problem_file), "--method", "static", "-o", str(folder))
    _one_error(run, f"--output '{folder}': is a directory, give a file name")


def test_solve_refuses_an_sto_dir_under_a_file(problem_file: Path) -> None:
    target = f"{problem_file}/sto"
    run = mrs("solve", str(problem_file), "--method", "static", "--sto-dir", target)
    _one_error(run, f"--sto-dir '{target}': '{problem_file}' is not a directory")


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc (Linux)")
def test_solve_refuses_an_sto_dir_where_no_file_can_be_created(problem_file: Path) -> None:
    run = mrs("solve", str(problem_file), "--method", "static", "--sto-dir", "/proc/x")
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.startswith("error: --sto-dir '/proc/x': cannot create files in '/proc': ")
    assert len(run.stderr.splitlines()) == 1


def test_study_refuses_an_unwritable_output_before_solving(problem_file: Path, folder: Path) -> None:
    target = folder / "no-such-dir" / "study.json"
    run = mrs("study", str(problem_file), "--method", "fiber-length-implicit", "-o", str(target))
    _one_error(run, f"--output '{target}': cannot write: the directory '{target.parent}' does not exist")


def test_example_refuses_an_unwritable_output(folder: Path) -> None:
    target = folder / "no-such-dir" / "leg.json"
    run = mrs("example", "synthetic-leg", "-o", str(target))
    _one_error(run, f"--output '{target}': cannot write: the directory '{target.parent}' does not exist")


def test_a_write_that_fails_later_is_a_cli_input_error(folder: Path) -> None:
    target = folder / "gone" / "x.json"
    expected = r"^--output '.*/gone/x.json': cannot write: the directory '.*/gone' does not exist$"
    with pytest.raises(cli_solve.CliInputError, match=expected):
        cli_solve.write_text(str(target), "{}")
    cli_solve.check_output(None)  # no output, and stdout, pass
    cli_solve.check_output("-")


# --- 4. a summary of missing values, after the result is written -------------------------------------------------

def test_energy_lines_print_missing_values_as_n_a() -> None:
    extra = {"metabolics": {"models": ["umberger2010"], "body_mass": None,
                            "umberger2010": {"total_mean_rate": None, "total_energy": float("nan"),
                                             "mean_rate_per_kg": float("nan"), "energy_per_kg": None}},
             "joint_loads": {"joints": {"knee_r": {"peak_force_bw": float("inf"), "peak_time": None}}}}
    assert cli_solve.energy_lines(extra) == [
        "metabolics umberger2010  mean n/a W, n/a J over the window; n/a W/kg, n/a J/kg (n/a kg)",
        "joint load knee_r         peak n/a BW at n/a s",
    ]


def test_the_summary_of_a_nan_result_prints_n_a(static: api.Result) -> None:
    nan = float("nan")
    stats = dataclasses.replace(static.stats, total_seconds=nan, max_torque_error=nan)
    reserves = static.reserve_torques * nan
    broken = dataclasses.replace(static, objective=nan, stats=stats, reserve_torques=reserves,
                                 extra={"metabolics": {"models": ["m"], "m": {}}})
    lines = cli_solve.summarize(broken).splitlines()
    assert lines[2] == "objective        n/a " + static.objective_unit
    assert lines[4].startswith("time             n/a s total, ")
    assert [line for line in lines if line.startswith("reserve ")] == [
        f"reserve {dof:20s} peak n/a N*m, rms n/a N*m" for dof in static.dofs]
    assert "max torque error n/a N*m" in lines
    assert lines[-1] == "metabolics m             mean n/a W, n/a J over the window"


def test_the_result_is_written_before_the_summary(problem_file: Path, folder: Path, monkeypatch) -> None:
    for key in THREAD_ENV:  # main() sets them; restore them after the test
        monkeypatch.setenv(key, THREAD_ENV[key])

    def broken_summary(result: api.Result) -> str:
        raise RuntimeError("a summary bug")

    monkeypatch.setattr(cli_solve, "summarize", broken_summary)
    out = folder / "kept.json"
    with pytest.raises(RuntimeError, match="a summary bug"):
        main(["solve", str(problem_file), "--method", "static", "-o", str(out)])
    assert json.loads(out.read_text())["method"] == "static"


# --- 5. mrs plot's messages ---------------------------------------------------------------------------------------

def test_plot_names_a_missing_result_file(folder: Path) -> None:
    missing = folder / "nonexist.json"
    run = mrs("plot", str(missing), "-o", str(folder / "f.svg"))
    _one_error(run, f"cannot read result file '{missing}': No such file or directory")


def test_plot_says_a_problem_file_is_not_a_result(problem_file: Path, folder: Path) -> None:
    run = mrs("plot", str(problem_file), "-o", str(folder / "f.svg"))
    _one_error(run, f"{problem_file}: a problem file, not a result file (solve it with mrs solve -o RESULT, and "
                    "give the problem with --problem)")


def test_plot_emg_needs_the_problem(result_file: Path, folder: Path) -> None:
    run = mrs("plot", str(result_file), "--kind", "emg", "-o", str(folder / "f.svg"))
    _one_error(run, "--kind emg: the problem has no EMG (no --problem given): this kind needs --problem PROBLEM.json")


def test_plot_refuses_a_problem_with_other_muscles(result_file: Path, folder: Path) -> None:
    other = folder / "six_muscles.json"
    other.write_text(json.dumps(api.example(n_frames=21, duration=0.5, muscles=6)))
    run = mrs("plot", str(result_file), "--problem", str(other), "-o", str(folder / "f.svg"))
    _one_error(run, f"--problem {other}: not the problem of {result_file}: muscles differ (only in the problem: "
                    "knee_extensor, knee_flexor)")


def test_plot_refuses_a_problem_with_other_dofs(result_file: Path, problem: dict, folder: Path) -> None:
    renamed = {**problem, "dofs": ["hip_flexion_r", "knee_angle"]}
    other = folder / "renamed_dof.json"
    other.write_text(json.dumps(renamed))
    run = mrs("plot", str(result_file), "--problem", str(other), "-o", str(folder / "f.svg"))
    _one_error(run, f"--problem {other}: not the problem of {result_file}: dofs differ (only in the result: "
                    "hip_flexion; only in the problem: hip_flexion_r)")


# --- 6. the result's warnings in the summary ----------------------------------------------------------------------

def test_the_summary_prints_the_warnings(static: api.Result) -> None:
    warned = dataclasses.replace(static, warnings=("muscle a: too long", "muscle b: too short"))
    lines = cli_solve.summarize(warned).splitlines()
    assert lines[-2:] == ["warning: muscle a: too long", "warning: muscle b: too short"]


def test_many_warnings_print_the_first_five_and_a_count() -> None:
    lines = cli_solve.warning_lines([f"w{i}" for i in range(8)])
    assert lines == [f"warning: w{i}" for i in range(5)] + ["... and 3 more warnings (the result's 'warnings')"]
    assert cli_solve.warning_lines(()) == []
