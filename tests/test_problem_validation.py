"""Bad problems and options are rejected with the field named and the reason given."""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import pytest

from solver import api
from solver.examples.two_dof import make_problem


@pytest.fixture(scope="module")
def good() -> dict:
    return make_problem(n_frames=11, muscles=3)


def _error(problem, method="static", options=None) -> api.ProblemError:
    with pytest.raises(api.ProblemError) as info:
        api.validate(problem, method, options)
    return info.value


def mutate(problem: dict, change) -> dict:
    bad = copy.deepcopy(problem)
    change(bad)
    return bad


@pytest.mark.parametrize("change,field,reason", [
    (lambda p: p.pop("joint_torques"), "joint_torques", "required"),
    (lambda p: p.update(joint_torque=p.pop("joint_torques")), "joint_torque", "did you mean 'joint_torques'"),
    (lambda p: p["time"].__setitem__(3, p["time"][2]), "time[3]", "strictly increasing"),
    (lambda p: p["joint_torques"].pop(), "joint_torques", "length 11"),
    (lambda p: p["joint_torques"][4].__setitem__(1, None), "joint_torques[4][1]", "finite"),
    (lambda p: p["joint_torques"][4].__setitem__(1, "x"), "joint_torques[4][1]", "number"),
    (lambda p: p["moment_arms"][2][0].append(0.0), "moment_arms[2][0]", "length 3"),
    (lambda p: p["muscle_tendon_lengths"][0].__setitem__(2, -0.1), "muscle_tendon_lengths[0][2]", "positive"),
    (lambda p: p["muscles"][1].__setitem__("optimal_fiber_length", 0.0), "muscles[1].optimal_fiber_length",
     "positive"),
    (lambda p: p["muscles"][2].pop("tendon_slack_length"), "muscles[2].tendon_slack_length", "required"),
    (lambda p: p["muscles"][0].__setitem__("pennation_angle_at_optimal", 2.0),
     "muscles[0].pennation_angle_at_optimal", "pi/2"),
    (lambda p: p["muscles"][1].__setitem__("name", p["muscles"][0]["name"]), "muscles", "unique"),
    (lambda p: p.__setitem__("dofs", []), "dofs", "non-empty"),
    (lambda p: p.__setitem__("schema", "other@2"), "schema", "unsupported"),
    (lambda p: p.__setitem__("time", p["time"][:3]), "time", "at least 4"),
])
def test_bad_problem_names_the_field(good, change, field, reason):
    error = _error(mutate(good, change))
    assert error.field == field
    assert reason in error.reason


@pytest.mark.parametrize("method,options,field,reason", [
    ("fiber-length-implicit", {"mesh_intervals": 0}, "options.mesh_intervals", "at least 2"),
    ("fiber-length-implicit", {"mesh_intervals": 2.5}, "options.mesh_intervals", "whole number"),
    ("fiber-length-implicit", {"tendon": "stiff"}, "options.tendon", "compliant, rigid"),
    ("fiber-length-implicit", {"mesh_interval": 10}, "options.mesh_interval", "not an option"),
    ("fiber-length-explicit", {"min_activation": 0.0}, "options.min_activation", "divide"),
    ("tendon-force-implicit", {"tolerance": float("nan")}, "options.tolerance", "finite"),
    ("static", {"max_wall_time": -1}, "options.max_wall_time", "at least"),
    ("fibre-length", {}, "method", "unknown method"),
])
def test_bad_options_name_the_option(good, method, options, field, reason):
    error = _error(good, method, options)
    assert error.field == field
    assert reason in error.reason


def test_defaults_are_reported_in_full(good):
    _, settings = api.validate(good, "tendon-force-implicit", {"mesh_intervals": 40})
    assert settings.mesh_intervals == 40
    assert settings.transcription == "radau" and settings.tendon == "compliant"
    assert settings.activation_time_constant == 0.01 and settings.deactivation_time_constant == 0.04


def test_cli_solve_reports_a_malformed_problem_with_exit_code_2(tmp_path, good):
    bad = mutate(good, lambda p: p["muscles"][1].__setitem__("max_isometric_force", -5))
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    run = subprocess.run([sys.executable, "-m", "app.cli", "solve", str(path), "--method", "static"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert "muscles[1].max_isometric_force" in run.stderr and "positive" in run.stderr
    assert "Traceback" not in run.stderr


def test_cli_solve_reports_invalid_json_with_exit_code_2(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{"time": [0, 1,, 2]}')
    run = subprocess.run([sys.executable, "-m", "app.cli", "solve", str(path), "--method", "static"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert "not valid JSON" in run.stderr and "line 1" in run.stderr
