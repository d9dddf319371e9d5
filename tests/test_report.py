"""The trust report: each check trips on a solution built to trip it, and stays quiet on a good one."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from solver import api
from solver.analysis.report import build_report, worst


@pytest.fixture(scope="module")
def problem() -> dict:
    return api.example()


@pytest.fixture(scope="module")
def dynamic(problem: dict) -> dict:
    return api.solve(problem, "tendon-force-implicit", {"mesh_intervals": 20}).to_dict()


def _report(result: dict | api.Result, problem: dict, compare_static: bool = True) -> dict:
    """The report of a result (as JSON, as the service stores it, or typed) on its problem."""
    typed = result if isinstance(result, api.Result) else api.Result.from_dict(result)
    return api.trust_report(typed, api.validate(problem, "static")[0], compare_static=compare_static)


def _checks(report: dict, name: str) -> list[dict]:
    found = [c for c in report["checks"] if c["name"] == name]
    assert found, f"no {name} check in {[c['name'] for c in report['checks']]}"
    return found


def _verdict(report: dict, name: str) -> str:
    return worst([c["verdict"] for c in _checks(report, name)])


def _edit(result: dict, key: str, fn) -> dict:
    out = copy.deepcopy(result)
    out[key] = np.asarray(fn(np.array(out[key], dtype=float))).tolist()
    return out


def _second_muscle_at(value: float):
    """An ``_edit`` function that sets the second muscle's column to ``value`` at every point."""
    return lambda a: np.column_stack([a[:, :1], np.full(len(a), value), a[:, 2:]])


def test_a_converged_dynamic_solution_passes_the_physics_checks(problem: dict, dynamic: dict) -> None:
    report = _report(dynamic, problem)
    json.dumps(report)  # plain data
    assert report["static_compared"] is True
    for name in ("convergence", "torque_balance", "reserve_share", "saturated_muscles", "fiber_lengths",
                 "fiber_velocities", "negative_tendon_force", "edge_effects", "static_agreement"):
        assert _verdict(report, name) == "ok", [c["sentence"] for c in _checks(report, name)]
    assert len(_checks(report, "torque_balance")) == len(problem["dofs"])
    assert report["verdict"] == worst([c["verdict"] for c in report["checks"]])
    for check in report["checks"]:
        assert set(check) >= {"name", "value", "threshold", "verdict", "sentence"}
        assert check["sentence"].endswith(".")


def test_non_convergence_fails(problem: dict) -> None:
    stopped = api.solve(problem, "tendon-force-implicit", {"mesh_intervals": 20, "max_iterations": 2}).to_dict()
    report = _report(stopped, problem, compare_static=False)
    assert _verdict(report, "convergence") == "fail"
    assert report["verdict"] == "fail"
    assert "did not converge" in _checks(report, "convergence")[0]["sentence"]


def test_a_weak_model_needs_large_reserves_and_saturates(problem: dict) -> None:
    weak = copy.deepcopy(problem)
    for m in weak["muscles"]:
        m["max_isometric_force"] *= 0.15
    result = api.solve(weak, "static", {"reserve_weight": 1.0}).to_dict()
    report = _report(result, weak)
    assert _verdict(report, "reserve_share") == "fail"
    share = _checks(report, "reserve_share")[0]
    assert share["value"] > 0.2 and share["details"]["peak_times"]
    assert _verdict(report, "saturated_muscles") in ("warn", "fail")
    assert _checks(report, "saturated_muscles")[0]["details"]["muscles"]
    assert report["static_compared"] is False  # static needs no comparison with itself


def test_reserves_moved_from_muscles_are_graded_by_their_share(problem: dict, dynamic: dict) -> None:
    tau = np.array(dynamic["muscle_torques"]) + np.array(dynamic["reserve_torques"])
    for fraction, verdict in ((0.02, "ok"), (0.1, "warn"), (0.3, "fail")):
        result = dict(dynamic, reserve_torques=(fraction * tau).tolist(),
                      muscle_torques=((1 - fraction) * tau).tolist())
        report = _report(result, problem, compare_static=False)
        assert _verdict(report, "reserve_share") == verdict
        assert _verdict(report, "torque_balance") == "ok"  # still balanced


def test_a_torque_balance_error_fails(problem: dict, dynamic: dict) -> None:
    result = _edit(dynamic, "muscle_torques", lambda a: a + 5.0)
    report = _report(result, problem, compare_static=False)
    assert _verdict(report, "torque_balance") == "fail"
    assert "miss the ID torque by 5.00 N*m" in _checks(report, "torque_balance")[0]["sentence"]


def test_saturated_fibers_out_of_range_and_at_vmax_are_named(problem: dict, dynamic: dict) -> None:
    name = dynamic["muscles"][1]
    lopt = problem["muscles"][1]["optimal_fiber_length"]
    vmax = problem["muscles"][1]["max_contraction_velocity"]
    result = _edit(dynamic, "activations", _second_muscle_at(0.99))
    result = _edit(result, "fiber_lengths", _second_muscle_at(1.7 * lopt))
    result = _edit(result, "fiber_velocities", _second_muscle_at(-vmax * lopt))
    report = _report(result, problem, compare_static=False)
    assert _verdict(report, "saturated_muscles") == "fail"
    assert list(_checks(report, "saturated_muscles")[0]["details"]["muscles"]) == [name]
    assert _checks(report, "fiber_lengths")[0]["details"]["muscles"] == {name: [1.7, 1.7]}
    assert list(_checks(report, "fiber_velocities")[0]["details"]["muscles"]) == [name]


def test_negative_tendon_force_fails(problem: dict, dynamic: dict) -> None:
    fmax = problem["muscles"][0]["max_isometric_force"]
    result = _edit(dynamic, "tendon_forces", lambda a: np.column_stack([a[:, 0] - 0.05 * fmax, a[:, 1:]]))
    report = _report(result, problem, compare_static=False)
    check = _checks(report, "negative_tendon_force")[0]
    assert check["verdict"] == "fail" and list(check["details"]["muscles"]) == [dynamic["muscles"][0]]


def test_passive_force_dominating_is_a_warning(problem: dict, dynamic: dict) -> None:
    stats = dict(dynamic["stats"], passive_share=[0.9] + [0.0] * (len(dynamic["muscles"]) - 1))
    report = build_report(api.Result.from_dict(dict(dynamic, stats=stats)), api.validate(problem, "static")[0])
    check = _checks(report, "passive_forces")[0]
    assert check["verdict"] == "warn" and list(check["details"]["muscles"]) == [dynamic["muscles"][0]]


def test_a_peak_in_the_first_50_ms_is_an_edge_effect(problem: dict, dynamic: dict) -> None:
    result = _edit(dynamic, "activations", lambda a: np.vstack([np.full((1, a.shape[1]), 0.9), a[1:]]))
    report = _report(result, problem, compare_static=False)
    check = _checks(report, "edge_effects")[0]
    assert check["verdict"] == "warn" and check["details"]["windows"][0] == [0.0, 0.05]


def test_forces_far_from_static_optimization_fail_the_agreement(problem: dict, dynamic: dict) -> None:
    result = _edit(dynamic, "tendon_forces", lambda a: 2.0 * a)
    report = _report(result, problem)
    check = _checks(report, "static_agreement")[0]
    assert check["verdict"] == "fail" and check["value"] > 0.5


def test_the_static_solution_a_dynamic_solve_started_from_gives_the_same_agreement(problem: dict) -> None:
    """The worker's report compares with the solve's own static solution instead of solving again."""
    solved = api.solve(problem, "tendon-force-implicit", {"mesh_intervals": 20})
    reference = solved.static_reference
    assert reference is not None and reference.converged and "static_reference" not in solved.to_dict()
    np.testing.assert_allclose(reference.time, solved.time)
    fresh = _checks(_report(solved.to_dict(), problem), "static_agreement")[0]  # the JSON form has no reference
    reused = _checks(_report(solved, problem), "static_agreement")[0]
    assert reused["verdict"] == fresh["verdict"]
    # the fresh one is solved on a uniform grid and interpolated onto the result's points; the reused one
    # is at those points: close, not equal (0.028 against 0.044 here)
    assert reused["value"] == pytest.approx(fresh["value"], abs=0.03)


def test_a_result_without_arrays_still_gets_a_report(problem: dict) -> None:
    stored = {"method": "static", "status": "error", "converged": False, "message": "model is NaN"}
    report = build_report(api.Result.from_dict(stored), api.validate(problem, "static")[0])
    assert report["verdict"] == "fail" and [c["name"] for c in report["checks"]] == ["convergence"]
