"""The trust report of a result with values that are not finite (a failed solve's NaN iterate): a report with a
failed ``finite_values`` check, never an exception."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from solver import api

#: The result arrays that hold one value per point and muscle or dof (``time`` stays finite in these tests).
VALUE_ARRAYS = ("excitations", "activations", "tendon_forces", "fiber_lengths", "fiber_velocities", "passive_forces",
                "reserve_torques", "muscle_torques")


@pytest.fixture(scope="module")
def problem() -> dict:
    return api.example(n_frames=21, duration=0.5, muscles=4)


@pytest.fixture(scope="module")
def static(problem: dict) -> api.Result:
    result = api.solve(problem, "static")
    assert result.converged
    return result


def _report(result: api.Result, problem: dict) -> dict:
    """The report as the service makes it: with the ID torques of the problem (the torque checks run)."""
    return api.trust_report(result, api.validate(problem, "static")[0])


def _all_nan(result: api.Result) -> api.Result:
    """``result`` with every value array NaN, as IPOPT's Invalid_Number_Detected leaves a failed iterate."""
    arrays = {name: np.full(np.shape(getattr(result, name)), np.nan) for name in VALUE_ARRAYS
              if getattr(result, name) is not None}
    return dataclasses.replace(result, status=api.SolveStatus.ERROR, **arrays)


def test_an_all_nan_result_gets_a_failed_report_not_an_exception(problem: dict, static: api.Result) -> None:
    report = _report(_all_nan(static), problem)
    json.dumps(report)  # plain data, as the route answers it
    assert report["verdict"] == "fail"
    assert [c["name"] for c in report["checks"]] == ["convergence", "finite_values"]
    check = report["checks"][1]
    assert check["verdict"] == "fail"
    present = [name for name in VALUE_ARRAYS if getattr(static, name) is not None]
    points = static.time.size
    expected = {name: points * (len(static.dofs) if name in ("reserve_torques", "muscle_torques")
                                else len(static.muscles)) for name in present}
    assert check["details"]["arrays"] == expected
    assert check["value"] == sum(expected.values())
    assert check["sentence"].startswith("The result's values are not finite (NaN or infinite) in ")
    assert "tendon_forces" in check["sentence"] and check["sentence"].endswith(".")


def test_one_nan_value_fails_the_report_and_names_its_array(problem: dict, static: api.Result) -> None:
    forces = static.tendon_forces.copy()
    forces[3, 1] = np.nan
    report = _report(dataclasses.replace(static, tendon_forces=forces), problem)
    assert report["verdict"] == "fail"
    [check] = [c for c in report["checks"] if c["name"] == "finite_values"]
    assert check["details"]["arrays"] == {"tendon_forces": 1}
    assert "in tendon_forces (1);" in check["sentence"]


def test_an_infinite_reserve_is_not_finite_either(problem: dict, static: api.Result) -> None:
    reserves = static.reserve_torques.copy()
    reserves[0, 0] = np.inf
    report = _report(dataclasses.replace(static, reserve_torques=reserves), problem)
    [check] = [c for c in report["checks"] if c["name"] == "finite_values"]
    assert check["verdict"] == "fail" and check["details"]["arrays"] == {"reserve_torques": 1}


def test_a_finite_result_has_no_finite_values_check(problem: dict, static: api.Result) -> None:
    report = _report(static, problem)
    assert "finite_values" not in [c["name"] for c in report["checks"]]
    assert "torque_balance" in [c["name"] for c in report["checks"]]
