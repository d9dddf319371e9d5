"""Static optimization against an independent bounded least-squares solution and the torque balance."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.optimize import lsq_linear

from solver import api
from solver.examples.two_dof import make_problem
from solver.model import muscle as mm


@pytest.fixture(scope="module")
def problem() -> dict:
    return make_problem(n_frames=31, muscles=6)


@pytest.fixture(scope="module")
def result(problem) -> dict:
    return api.solve(problem, "static")


def rigid_force_parts(problem: dict) -> tuple[np.ndarray, np.ndarray]:
    """F = a * active + passive per frame and muscle, from the muscle model in NumPy (no CasADi)."""
    time = np.array(problem["time"])
    lmt = np.array(problem["muscle_tendon_lengths"])
    vmt = CubicSpline(time, lmt, axis=0)(time, 1)  # the documented dlMT/dt: from the cubic spline
    active, passive = np.zeros_like(lmt), np.zeros_like(lmt)
    for m, p in enumerate(problem["muscles"]):
        sin_a0 = np.sin(p["pennation_angle_at_optimal"])
        lm, vm, cos_a = mm.rigid_tendon_state(lmt[:, m], vmt[:, m], p["optimal_fiber_length"],
                                              p["tendon_slack_length"], sin_a0, p["max_contraction_velocity"])
        active[:, m] = p["max_isometric_force"] * mm.active_force_length(lm) * mm.force_velocity(vm) * cos_a
        passive[:, m] = p["max_isometric_force"] * mm.passive_force_length(lm) * cos_a
    return active, passive


def test_static_optimization_converges_at_every_frame(result, problem):
    assert result.converged and result.solver_status == "Solve_Succeeded"
    assert len(result.time) == len(problem["time"])
    np.testing.assert_array_equal(result.excitations, result.activations)
    a = np.array(result.activations)
    assert a.min() >= -1e-9 and a.max() <= 1 + 1e-9


def test_static_torque_balance_holds_against_the_input(result, problem):
    r = np.array(problem["moment_arms"])
    forces = np.array(result.tendon_forces)
    reserves = np.array(result.reserve_torques)
    torque = np.einsum("tdm,tm->td", r, forces) + reserves
    np.testing.assert_allclose(torque, np.array(problem["joint_torques"]), atol=1e-6)
    assert np.max(np.abs(reserves)) < 1e-3  # the synthetic torques are reachable by the muscles


def test_static_matches_bounded_least_squares_per_frame(result, problem):
    active, passive = rigid_force_parts(problem)
    r = np.array(problem["moment_arms"])
    tau = np.array(problem["joint_torques"])
    weight = result.settings["reserve_weight"]
    a = np.array(result.activations)
    for t in range(0, len(tau), 5):
        lever = r[t] * active[t][None, :]  # torque per unit activation
        target = tau[t] - r[t] @ passive[t]
        # min |a|^2 + w |target - lever a|^2, 0 <= a <= 1 (the reserve eliminated)
        matrix = np.vstack([np.eye(a.shape[1]), np.sqrt(weight) * lever])
        rhs = np.concatenate([np.zeros(a.shape[1]), np.sqrt(weight) * target])
        reference = lsq_linear(matrix, rhs, bounds=(0, 1), tol=1e-12).x
        np.testing.assert_allclose(a[t], reference, atol=1e-6)


def test_tracking_options_that_cannot_act_are_warned_about() -> None:
    """EMG or ultrasound options on a problem without those measurements, or ultrasound with rigid tendons (whose
    fiber lengths follow from the kinematics), solve as without them; the result says so, naming the option."""
    from solver.methods.tracking import ineffective_tracking
    from solver.model.settings import settings_for

    leg, subject = api.example("synthetic-leg"), api.example("synthetic-subject-walk")
    result = api.solve(leg, "static", {"emg_weight": 10, "emg_band": 0.0, "ultrasound_weight": 5})
    assert [w for w in result.warnings if w.startswith("options.")] == [
        "options.emg_weight: 10 has no effect: the problem has no emg block",
        "options.emg_band: 0 has no effect: the problem has no emg block",
        "options.ultrasound_weight: 5 has no effect: the problem has no ultrasound block"]
    plain = api.solve(leg, "static")
    assert not [w for w in plain.warnings if w.startswith("options.")]
    assert np.allclose(result.activations, plain.activations, atol=1e-8)  # the options indeed changed nothing
    data, _ = api.validate(subject, "static")
    assert ineffective_tracking(data, settings_for("static", {"emg_weight": 10})) == []  # EMG is there: it acts
    rigid = ineffective_tracking(data, settings_for("static", {"ultrasound_weight": 5}))
    assert len(rigid) == 1 and rigid[0].startswith("options.ultrasound_weight: 5 has no effect with rigid tendons")
    method = "fiber-length-implicit"
    assert ineffective_tracking(data, settings_for(method, {"ultrasound_weight": 5})) == []
    assert len(ineffective_tracking(data, settings_for(method, {"ultrasound_weight": 5, "tendon": "rigid"}))) == 1
