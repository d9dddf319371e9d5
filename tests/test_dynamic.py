"""Dynamic optimization on a synthesized problem: formulation agreement, equilibrium, torque balance,
explicit-vs-implicit consistency and re-integration of the activation dynamics."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import interp1d

from solver import api
from solver.examples.two_dof import make_problem
from solver.model import muscle as mm
from solver.model.formulations import FiberLengthExplicit, TendonForceExplicit, TiledMuscles
from solver.model.muscle_set import MuscleSet
from solver.model.problem import GaitData
from solver.model.settings import DYNAMIC_FORMULATIONS

N_FRAMES = 41
MESH = N_FRAMES - 1  # mesh nodes on the data frames: torque checks need no interpolation


@pytest.fixture(scope="module")
def problem() -> dict:
    return make_problem(n_frames=N_FRAMES, duration=0.8, muscles=6)


@pytest.fixture(scope="module", params=["hermite-simpson", "radau", "trapezoidal"])
def solutions(problem, request) -> dict[str, api.Result]:
    # one fiber-velocity weight for all four (the explicit ones default to 0), so they are one problem
    options = {"mesh_intervals": MESH, "tolerance": 1e-8, "transcription": request.param, "fiber_velocity_weight": 1e-3}
    return {name: at_mesh_nodes(api.solve(problem, name, options)) for name in DYNAMIC_FORMULATIONS}


def at_mesh_nodes(result: api.Result) -> api.Result:
    """The result restricted to the mesh nodes (Hermite-Simpson and Radau also report a point inside each interval)."""
    step = 1 if result.settings["transcription"] == "trapezoidal" else 2
    keys = ("time", "excitations", "activations", "tendon_forces", "fiber_lengths", "fiber_velocities",
            "reserve_torques", "muscle_torques")
    return dataclasses.replace(result, **{key: getattr(result, key)[::step] for key in keys})


def params(problem: dict, key: str) -> np.ndarray:
    return np.array([m[key] for m in problem["muscles"]])


def test_all_four_formulations_converge_to_the_same_optimum(solutions):
    objectives = {name: r.objective for name, r in solutions.items()}
    assert all(r.converged for r in solutions.values()), {n: r.solver_status for n, r in solutions.items()}
    values = np.array(list(objectives.values()))
    assert values.max() / values.min() - 1 < 5e-3, objectives
    implicit = objectives["fiber-length-implicit"], objectives["tendon-force-implicit"]
    assert abs(implicit[0] / implicit[1] - 1) < 2e-3, objectives
    # the same state variable: explicit and implicit are the same discrete problem
    assert objectives["fiber-length-explicit"] == pytest.approx(objectives["fiber-length-implicit"], rel=1e-5)
    assert objectives["tendon-force-explicit"] == pytest.approx(objectives["tendon-force-implicit"], rel=1e-5)


def test_excitations_agree_between_formulations(solutions):
    e = {name: np.array(r.excitations) for name, r in solutions.items()}
    reference = e["fiber-length-implicit"]
    for name, values in e.items():
        assert np.sqrt(np.mean((values - reference) ** 2)) < 0.02, name


@pytest.mark.parametrize("name", DYNAMIC_FORMULATIONS)
def test_torque_balance_recomputed_from_the_input(solutions, problem, name):
    result = solutions[name]
    np.testing.assert_allclose(result.time, problem["time"], atol=1e-12)
    torque = np.einsum("tdm,tm->td", np.array(problem["moment_arms"]), np.array(result.tendon_forces))
    torque += np.array(result.reserve_torques)
    tau = np.array(problem["joint_torques"])
    rms = np.sqrt(np.mean((torque - tau) ** 2, axis=0))
    assert np.all(rms < 1e-6 * np.max(np.abs(tau), axis=0)), rms
    assert np.max(np.abs(result.reserve_torques)) < 0.05


@pytest.mark.parametrize("name", DYNAMIC_FORMULATIONS)
def test_muscle_tendon_equilibrium_holds_on_the_solution(solutions, problem, name):
    """Tendon force from the tendon curve equals the fiber force along the tendon (NumPy model)."""
    result = solutions[name]
    lopt, lts = params(problem, "optimal_fiber_length"), params(problem, "tendon_slack_length")
    fmax, vmax = params(problem, "max_isometric_force"), params(problem, "max_contraction_velocity")
    sin_a0 = np.sin(params(problem, "pennation_angle_at_optimal"))
    lm = np.array(result.fiber_lengths) / lopt
    vm = np.array(result.fiber_velocities) / (vmax * lopt)
    a = np.array(result.activations)
    lmt = np.array(problem["muscle_tendon_lengths"])
    tendon = mm.tendon_force_length((lmt - lm * lopt * mm.cos_pennation(lm, sin_a0)) / lts)
    fiber = mm.fiber_force_along_tendon(a, lm, vm, sin_a0)
    np.testing.assert_allclose(tendon * fmax, np.array(result.tendon_forces), atol=1e-6 * fmax.max())
    np.testing.assert_allclose(fiber, tendon, atol=1e-6)


@pytest.mark.parametrize("implicit,explicit,state_key,state_scale", [
    ("fiber-length-implicit", FiberLengthExplicit, "fiber_lengths", "optimal_fiber_length"),
    ("tendon-force-implicit", TendonForceExplicit, "tendon_forces", "max_isometric_force"),
])
def test_explicit_dynamics_reproduce_the_implicit_controls(solutions, problem, implicit, explicit, state_key,
                                                           state_scale):
    """On an implicit solution, the explicit formulation's inverted equilibrium gives the same fiber velocity."""
    from scipy.interpolate import CubicSpline

    data = GaitData.from_dict(problem)
    tiled = TiledMuscles.tile(MuscleSet.from_data(data), N_FRAMES)
    lmt = np.array(problem["muscle_tendon_lengths"]).T
    vmt = CubicSpline(problem["time"], lmt, axis=1)(problem["time"], 1)
    result = solutions[implicit]
    a = np.array(result.activations).T
    state = (np.array(getattr(result, state_key)) / params(problem, state_scale)).T
    velocity = (np.array(result.fiber_velocities) / (params(problem, "optimal_fiber_length")
                                                         * params(problem, "max_contraction_velocity"))).T
    contraction = explicit().contraction(a, state, None, lmt, vmt, tiled)
    np.testing.assert_allclose(contraction.norm_fiber_velocity, velocity, atol=1e-5)


def test_activations_reintegrate_from_the_excitations(problem):
    """Integrate da/dt with an adaptive ODE solver from the optimal excitations (Hermite-Simpson)."""
    result = api.solve(problem, "fiber-length-implicit", {"mesh_intervals": 80, "transcription": "hermite-simpson",
                                                          "tolerance": 1e-8})
    assert result.converged
    t = np.array(result.time)
    e = np.array(result.excitations)
    a = np.array(result.activations)
    excitation = interp1d(t, e, axis=0, kind="quadratic")
    sol = solve_ivp(lambda s, y: mm.activation_derivative(excitation(s), y), (t[0], t[-1]), a[0], t_eval=t,
                    rtol=1e-10, atol=1e-12, max_step=0.002)
    assert np.max(np.abs(sol.y.T - a)) < 5e-3


def test_rigid_tendon_forces_approach_static_optimization_as_activation_dynamics_get_fast(problem):
    """With rigid tendons, a -> e as tau_a, tau_d -> 0, so the dynamic optimum tends to static optimization's.

    Both minimize the same trapezoidal integral of the squared activity with the same force model, so
    a formulation whose rigid-tendon force or fiber velocity differed from static's would not converge to it.
    """
    n = 80
    fmax = params(problem, "max_isometric_force")
    static = api.solve(problem, "static", {"mesh_intervals": n})
    rms = []
    for factor in (1.0, 0.5, 0.25):
        result = api.solve(problem, "tendon-force-implicit", {
            "mesh_intervals": n, "tendon": "rigid", "transcription": "trapezoidal", "min_activation": 0.0,
            "activation_time_constant": 0.01 * factor, "deactivation_time_constant": 0.04 * factor})
        assert result.converged
        difference = (result.tendon_forces - static.tendon_forces) / fmax
        rms.append(float(np.sqrt(np.mean(difference ** 2))))
    assert rms[0] > rms[1] > rms[2]
    assert rms[-1] < 5e-4 and np.max(np.abs(difference)) < 0.01


def test_progress_callback_sees_iterations_and_can_stop_the_solve(problem):
    seen = []

    def on_iteration(info):
        seen.append(info)
        return info.iteration >= 3

    result = api.solve(problem, "tendon-force-implicit", {"mesh_intervals": 20}, on_iteration=on_iteration)
    assert not result.converged and result.solver_status == "User_Requested_Stop"
    assert [i.iteration for i in seen] == [0, 1, 2, 3]
    assert all(np.isfinite(i.objective) and i.infeasibility >= 0 for i in seen)


def test_wall_time_limit_stops_the_solve(problem):
    result = api.solve(problem, "fiber-length-implicit", {"mesh_intervals": 40, "max_wall_time": 0.01,
                                                          "initial_guess": "constant"})
    assert not result.converged
    assert result.solver_status == "Maximum_WallTime_Exceeded"


def test_state_bounds_of_both_states_describe_one_feasible_set(problem):
    """The fiber-length box implied by the tendon-force box maps back onto it, point by point."""
    from solver.model.formulations import TENDON_FORCE_BOUNDS, contraction_state_bounds, tendon_force_at_length

    data = GaitData.from_dict(problem)
    muscles = MuscleSet.from_data(data)
    lmt = data.muscle_tendon_lengths.T
    bounds = contraction_state_bounds(muscles, lmt)
    (l_lo, l_hi), (f_lo, f_hi) = bounds["fiber_length"], bounds["tendon_force"]
    tiled = TiledMuscles.tile(muscles, lmt.shape[1])
    np.testing.assert_allclose(tendon_force_at_length(l_lo, lmt, tiled), f_hi, atol=1e-10)
    np.testing.assert_allclose(tendon_force_at_length(l_hi, lmt, tiled), f_lo, atol=1e-10)
    assert np.all(l_lo >= muscles.min_norm_fiber_length - 1e-12) and np.all(l_hi >= l_lo)
    assert np.all(f_lo >= TENDON_FORCE_BOUNDS[0] - 1e-12) and np.all(f_hi <= TENDON_FORCE_BOUNDS[1] + 1e-12)


def test_no_formulation_lets_a_slack_tendon_push(solutions, problem):
    fmax = params(problem, "max_isometric_force")
    for name, result in solutions.items():
        assert np.min(result.tendon_forces / fmax) > -1e-6, name


def test_ignoring_passive_fiber_forces_zeroes_them_in_every_method(problem):
    for method in ("static", "tendon-force-implicit"):
        with_passive = api.solve(problem, method, {"mesh_intervals": 20})
        without = api.solve(problem, method, {"mesh_intervals": 20, "passive_fiber_forces": False})
        assert without.converged and np.all(without.passive_forces == 0)
        assert np.max(np.abs(with_passive.passive_forces)) > 0
        assert without.stats.extra["passive_share"] == [0.0] * len(without.muscles)


@pytest.mark.parametrize("transcription", ["hermite-simpson", "radau", "trapezoidal"])
def test_objective_is_the_documented_cost_recomputed_from_the_result(problem, transcription):
    """objective = quadrature of sum e^2 + w_R sum R^2 + w_v sum vM~^2 over the result's points."""
    from solver.numerics.collocation import SCHEMES

    result = api.solve(problem, "tendon-force-implicit", {"mesh_intervals": 20, "transcription": transcription})
    assert result.converged
    mesh = np.linspace(problem["time"][0], problem["time"][-1], 21)
    scheme = SCHEMES[transcription](mesh)
    np.testing.assert_allclose(scheme.points(), result.time, atol=1e-12)
    vmax, lopt = params(problem, "max_contraction_velocity"), params(problem, "optimal_fiber_length")
    norm_velocity = result.fiber_velocities / (vmax * lopt)
    s = result.settings
    integrand = (np.sum(result.excitations ** 2, axis=1)
                 + s["reserve_weight"] * np.sum((result.reserve_torques / s["reserve_scale"]) ** 2, axis=1)
                 + s["fiber_velocity_weight"] * np.sum(norm_velocity ** 2, axis=1))
    assert scheme.quadrature_weights() @ integrand == pytest.approx(result.objective, rel=1e-9)
    assert s["fiber_velocity_weight"] * (scheme.quadrature_weights() @ np.sum(norm_velocity ** 2, axis=1)) > 0


def test_fiber_velocity_penalty_changes_the_optimum_little(problem):
    options = {"mesh_intervals": 40}
    penalized = api.solve(problem, "fiber-length-implicit", options)
    plain = api.solve(problem, "fiber-length-implicit", {**options, "fiber_velocity_weight": 0.0})
    assert penalized.converged and plain.converged
    assert 0 < penalized.objective / plain.objective - 1 < 2e-3
    peak = np.max(np.abs(plain.excitations))
    assert np.sqrt(np.mean((penalized.excitations - plain.excitations) ** 2)) < 0.01 * peak
