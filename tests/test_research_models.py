"""gait2392 (43 and 86 muscles, ../shared/data): plausibility warnings, static optimization with and without
passive fiber forces, and dynamic formulations that agree and need no reserves without passive forces."""

from __future__ import annotations

import numpy as np
import pytest

from shared_data import load_shared, needs_shared_data
from solver import api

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


@pytest.mark.slow
def test_implicit_formulations_agree_and_need_no_reserves_on_43_muscles():
    problem = load_shared("gait2392_walk_r.json")
    options = {**NO_PASSIVE, "transcription": "trapezoidal", "mesh_intervals": 100}
    results = {m: api.solve(problem, m, options) for m in ("fiber-length-implicit", "tendon-force-implicit")}
    for method, result in results.items():
        assert result.converged, (method, result.message)
        assert np.all(reserve_share(result, problem) < 0.01), method
        fmax = np.array([m["max_isometric_force"] for m in problem["muscles"]])
        assert np.min(result.tendon_forces / fmax) > -1e-6, method
    objectives = [r.objective for r in results.values()]
    assert max(objectives) / min(objectives) - 1 < 0.01
