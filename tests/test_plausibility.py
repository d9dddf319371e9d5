"""Plausibility checks before solving: impossible inputs are refused naming muscle, time and value;
borderline ones solve with warnings; a solve that meets NaN ends with status error and a reason."""

from __future__ import annotations

import copy

import casadi as ca
import numpy as np
import pytest

from solver import api
from solver.numerics.ipopt import IPOPT_STATUS, solve_nlp


@pytest.fixture(scope="module")
def problem() -> dict:
    return api.example()


def _refusal(problem: dict, method: str = "static") -> api.ProblemError:
    with pytest.raises(api.ProblemError) as info:
        api.validate(problem, method)
    return info.value


def test_degrees_read_as_radians_are_refused_with_muscle_time_and_hint(problem):
    bad = copy.deepcopy(problem)
    lts = [m["tendon_slack_length"] for m in bad["muscles"]]
    # lMT as a pipeline would compute it with angles 57x too large: far beyond any fiber length
    bad["muscle_tendon_lengths"] = [[lts[m] + 57.3 * (row[m] - lts[m]) for m in range(len(row))]
                                    for row in bad["muscle_tendon_lengths"]]
    error = _refusal(bad)
    assert error.field.startswith("muscle_tendon_lengths[")
    assert "at t = " in error.reason and "degrees read as radians" in error.reason
    assert any(m["name"] in error.reason for m in bad["muscles"])


@pytest.mark.parametrize("key,value,field", [
    ("max_isometric_force", 1e308, "muscles[0].max_isometric_force"),
    ("optimal_fiber_length", 5.0, "muscles[0].optimal_fiber_length"),
    ("max_contraction_velocity", 1e4, "muscles[0].max_contraction_velocity"),
])
def test_absurd_muscle_parameters_are_refused(problem, key, value, field):
    bad = copy.deepcopy(problem)
    bad["muscles"][0][key] = value
    error = _refusal(bad)
    assert error.field == field and bad["muscles"][0]["name"] in error.reason


def test_moment_arm_over_20_cm_is_refused_naming_muscle_and_dof(problem):
    bad = copy.deepcopy(problem)
    bad["moment_arms"][3][0][0] = 0.35
    error = _refusal(bad)
    assert error.field == "moment_arms[3][0][0]"
    assert bad["muscles"][0]["name"] in error.reason and bad["dofs"][0] in error.reason


def test_joint_angles_beyond_a_turn_are_refused_as_degrees(problem):
    bad = copy.deepcopy(problem)
    bad["joint_angles"] = [[57.3 * q for q in row] for row in bad["joint_angles"]]
    error = _refusal(bad)
    assert error.field.startswith("joint_angles[") and "degrees" in error.reason


def test_borderline_values_solve_with_warnings(problem):
    edge = copy.deepcopy(problem)
    edge["moment_arms"][5][1][4] = 0.15  # unusual, not impossible
    result = api.solve(edge, "static")
    assert result.converged
    assert any("moment_arms" in w and "unusually large" in w for w in result.warnings)
    assert result.to_dict()["warnings"] == list(result.warnings)


def test_plausible_data_gives_no_warnings(problem):
    assert api.solve(problem, "static").warnings == ()


def test_every_ipopt_outcome_maps_to_a_status():
    assert IPOPT_STATUS["Solve_Succeeded"] is api.SolveStatus.CONVERGED
    assert IPOPT_STATUS["Maximum_WallTime_Exceeded"] is api.SolveStatus.TIME_LIMIT
    assert IPOPT_STATUS["User_Requested_Stop"] is api.SolveStatus.STOPPED
    assert IPOPT_STATUS["Infeasible_Problem_Detected"] is api.SolveStatus.INFEASIBLE


def test_a_model_that_evaluates_to_nan_ends_with_status_error_and_a_reason():
    x = ca.SX.sym("x")
    outcome = solve_nlp(x, ca.log(x) ** 2, ca.SX(0, 1), np.array([-1.0]), np.array([-2.0]), np.array([2.0]),
                        np.zeros(0), np.zeros(0), api.settings_for("static", {"tolerance": 1e-8}))
    assert outcome.status is api.SolveStatus.ERROR
    assert "NaN" in outcome.message or "failed" in outcome.message


@pytest.mark.parametrize("key", ["joint_angles", "joint_velocities", "joint_accelerations"])
def test_optional_joint_signals_must_be_numeric_matrices(problem, key):
    bad = copy.deepcopy(problem)
    bad[key] = [[0.0] * len(bad["dofs"]) for _ in bad["time"]]
    bad[key][2][0] = "1.0"
    error = _refusal(bad)
    assert error.field == f"{key}[2][0]" and "number" in error.reason
    bad[key] = bad[key][:-1]
    assert _refusal(bad).field == key


def test_ipopt_out_of_memory_is_named_as_such_not_as_nan():
    from solver.numerics.ipopt import OUT_OF_MEMORY, describe, status_from_ipopt

    status = status_from_ipopt(OUT_OF_MEMORY)
    assert status is api.SolveStatus.ERROR
    message = describe(status, OUT_OF_MEMORY, 0)
    assert "out of memory" in message and "MRS_MAX_JOB_MEMORY" in message and "NaN" not in message
