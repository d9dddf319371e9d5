"""The seed case: OpenSim Gait10dof18musc walking (../shared/data), 200 mesh intervals, compliant tendons."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from solver import api
from solver.model.settings import DYNAMIC_FORMULATIONS

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
RIGHT_LEG = DATA / "gait10dof18musc_walk_r.json"
BOTH_LEGS = DATA / "gait10dof18musc_walk_both.json"

pytestmark = [
    pytest.mark.shared_data,
    pytest.mark.skipif(not RIGHT_LEG.exists(), reason=f"real OpenSim inputs not found at {DATA} "
                                                       "(they sit beside the checkout in ../shared/data)"),
]


@pytest.fixture(scope="module")
def walking() -> dict:
    return json.loads(RIGHT_LEG.read_text())


@pytest.fixture(scope="module")
def solutions(walking) -> dict[str, dict]:
    out = {name: api.solve(walking, name, {"mesh_intervals": 200}) for name in DYNAMIC_FORMULATIONS}
    out["static"] = api.solve(walking, "static")
    return out


def torque_error_at_frames(result: dict, problem: dict) -> np.ndarray:
    """sum r F + R - tau at the data frames, with the solution splined onto them (not the solver's splines)."""
    frames = np.array(problem["time"])
    forces = CubicSpline(result.time, np.array(result.tendon_forces), axis=0)(frames)
    reserves = CubicSpline(result.time, np.array(result.reserve_torques), axis=0)(frames)
    torque = np.einsum("tdm,tm->td", np.array(problem["moment_arms"]), forces) + reserves
    return torque - np.array(problem["joint_torques"])


def test_every_method_converges(solutions):
    assert {n: r.solver_status for n, r in solutions.items()} == {n: "Solve_Succeeded" for n in solutions}


@pytest.mark.parametrize("name", [*DYNAMIC_FORMULATIONS, "static"])
def test_torque_balance_within_half_a_percent_of_peak(solutions, walking, name):
    error = torque_error_at_frames(solutions[name], walking)
    peak = np.max(np.abs(walking["joint_torques"]), axis=0)
    rms = np.sqrt(np.mean(error ** 2, axis=0))
    assert np.all(rms < 0.005 * peak), dict(zip(walking["dofs"], rms / peak))


@pytest.mark.parametrize("name", [*DYNAMIC_FORMULATIONS, "static"])
def test_reserves_stay_small(solutions, walking, name):
    reserves = np.array(solutions[name].reserve_torques)
    peak_torque = np.max(np.abs(walking["joint_torques"]), axis=0)
    peak_reserve = np.max(np.abs(reserves), axis=0)
    rms_reserve = np.sqrt(np.mean(reserves ** 2, axis=0))
    print(f"\n{name}: reserve peak {peak_reserve.round(4)} rms {rms_reserve.round(5)} N*m")
    assert np.all(peak_reserve < 0.001 * peak_torque)


def test_the_four_objectives_agree(solutions):
    objectives = np.array([solutions[name].objective for name in DYNAMIC_FORMULATIONS])
    assert objectives.max() / objectives.min() - 1 < 0.01
    implicit = solutions["fiber-length-implicit"].objective, solutions["tendon-force-implicit"].objective
    assert abs(implicit[0] / implicit[1] - 1) < 0.001


def test_hermite_simpson_study_meets_mesh_accuracy_and_robustness(walking):
    study = api.study(walking, "fiber-length-implicit", {"transcription": "hermite-simpson"})
    row = study["rows"][0]
    assert row["converged"]
    assert row["mesh_accuracy"] <= 2.3e-3
    assert row["initial_guess_robustness"] <= 1e-6
    assert study["rows"][-1]["method"] == "static"


@pytest.mark.skipif(not BOTH_LEGS.exists(), reason=f"{BOTH_LEGS} not found")
def test_both_legs_solve_as_one_problem():
    problem = json.loads(BOTH_LEGS.read_text())
    result = api.solve(problem, "fiber-length-implicit", {"mesh_intervals": 200})
    assert result.converged
    assert np.array(result.excitations).shape == (401, 18)  # 200 intervals: nodes and midpoints
    error = torque_error_at_frames(result, problem)
    peak = np.max(np.abs(problem["joint_torques"]), axis=0)
    assert np.all(np.sqrt(np.mean(error ** 2, axis=0)) < 0.005 * peak)


def test_rigid_tendon_needs_no_reserves_at_the_pinned_initial_state(walking):
    """a(t0) is pinned to static optimization with the same activation floor, so t0 needs no reserve."""
    result = api.solve(walking, "fiber-length-implicit", {"tendon": "rigid"})
    assert result.converged
    peak_torque = np.max(np.abs(walking["joint_torques"]), axis=0)
    assert np.all(np.max(np.abs(result.reserve_torques), axis=0) < 0.001 * peak_torque)
    assert result.objective == pytest.approx(api.solve(walking, "tendon-force-explicit",
                                                          {"tendon": "rigid"}).objective, rel=1e-6)
