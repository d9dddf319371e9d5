"""gait2392 (43 and 86 muscles, ../shared/data): plausibility warnings, static optimization with and without
passive fiber forces, and dynamic formulations that agree and need no reserves without passive forces."""

from __future__ import annotations

import numpy as np
import pytest

from solver import api

from shared_data import load_shared, needs_shared_data

pytestmark = needs_shared_data
NO_PASSIVE = {"passive_fiber_forces": False}


def reserve_share(result: api.Result, problem: dict) -> np.ndarray:
    """Peak |reserve| per dof over peak |ID torque|."""
    return np.max(np.abs(result.reserve_torques), axis=0) / np.max(np.abs(problem["joint_torques"]), axis=0)


@pytest.mark.parametrize("name", ["gait2392_walk_r", "gait2392_walk_both"])
def test_static_optimization_holds_torque_balance_and_needs_no_reserves_without_passive_forces(name):
    problem = load_shared(f"{name}.json")
    result = api.solve(problem, "static", NO_PASSIVE)
    assert result.converged
    assert np.all(reserve_share(result, problem) < 0.01)
    torque = np.einsum("kdm,km->kd", np.array(problem["moment_arms"]), result.tendon_forces) + result.reserve_torques
    np.testing.assert_allclose(torque, problem["joint_torques"], atol=1e-6 * np.max(np.abs(problem["joint_torques"])))


def test_generic_passive_forces_are_reported_and_warned_about():
    problem = load_shared("gait2392_walk_r.json")
    result = api.solve(problem, "static")
    assert result.converged
    assert any("tfl_r" in w and "fiber length" in w for w in result.warnings)
    knee = problem["dofs"].index("knee_angle_r")
    assert reserve_share(result, problem)[knee] > 0.5  # passive rect_fem / tfl overpower the saturated flexors
    share = dict(zip(result.muscles, result.stats.extra["passive_share"]))
    assert share["tfl_r"] > 0.5


@pytest.fixture(scope="module")
def walk_r_solutions() -> tuple[dict, dict[str, api.Result]]:
    """All four formulations at the default settings (Radau, 200 intervals) on 43 muscles."""
    problem = load_shared("gait2392_walk_r.json")
    return problem, {m: api.solve(problem, m, NO_PASSIVE) for m in api.DYNAMIC_FORMULATIONS}


@pytest.mark.slow
@pytest.mark.parametrize("method", api.DYNAMIC_FORMULATIONS)
def test_every_formulation_converges_on_43_muscles_with_torque_balance_and_small_reserves(walk_r_solutions, method):
    problem, results = walk_r_solutions
    result = results[method]
    assert result.converged, (method, result.message)
    assert np.all(reserve_share(result, problem) < 0.01), method
    assert result.stats.max_torque_error < 1e-6 * np.max(np.abs(problem["joint_torques"]))
    fmax = np.array([m["max_isometric_force"] for m in problem["muscles"]])
    assert np.min(result.tendon_forces / fmax) > -1e-6, method


@pytest.mark.slow
def test_the_four_objectives_agree_on_43_muscles(walk_r_solutions):
    objectives = [r.objective for r in walk_r_solutions[1].values()]
    assert max(objectives) / min(objectives) - 1 < 0.01
    implicit = [walk_r_solutions[1][m].objective for m in ("fiber-length-implicit", "tendon-force-implicit")]
    assert abs(implicit[0] / implicit[1] - 1) < 1e-3


@pytest.mark.slow
def test_tendon_force_implicit_converges_on_86_muscles_without_reserves():
    problem = load_shared("gait2392_walk_both.json")
    result = api.solve(problem, "tendon-force-implicit", NO_PASSIVE)
    assert result.converged, result.message
    assert np.all(reserve_share(result, problem) < 0.01)
    assert result.stats.max_torque_error < 1e-6 * np.max(np.abs(problem["joint_torques"]))
