"""The planar-leg parameter optimization: problem checks, counts, muscle inversion, and the paper's question."""

from __future__ import annotations

import copy
import json

import casadi as ca
import numpy as np
import pytest

from solver.examples.two_dof import make_problem
from solver.methods import planar_leg
from solver.methods.planar_leg.data import node_data
from solver.methods.planar_leg.nlp import ParameterNLP, derivative_matrix
from solver.model import muscle as mm
from solver.model.muscle_set import MuscleSet
from solver.model.problem import GaitData, ProblemError
from solver.model.settings import settings_for

from shared_data import load_shared, needs_shared_data

LEG_RAISE = "gait10dof18musc_legraise_r.json"
COSTS = ("mechanical-energy", "activations-squared", "forces-squared")
#: The energy minimizer is weakly determined (see solver.planar_leg.optima): compare converged solutions.
TIGHT = 1e-10


@pytest.fixture(scope="module", params=[pytest.param(LEG_RAISE, id="leg-raise", marks=needs_shared_data)])
def raw(request):
    """The shared leg-raise file; its marks (``shared_data``, skip where absent) go to every test using it."""
    return load_shared(request.param)


@pytest.fixture(scope="module")
def data(raw):
    return GaitData.from_dict(raw)


def settings(**options):
    return settings_for("parameter-optimization", options)


# --- problem checks -------------------------------------------------------------------------------

def test_problem_without_planar_leg_block_is_rejected_with_the_reason():
    data = GaitData.from_dict(make_problem())
    with pytest.raises(ProblemError) as error:
        planar_leg.check(data)
    assert error.value.field == "planar_leg"
    assert "required" in error.value.reason


@pytest.mark.parametrize("mutate, words", [
    (lambda b: b.pop("segments"), "segments is required"),
    (lambda b: b["segments"].pop(2), "'foot'"),
    (lambda b: b["segments"][0].update(mass=-1.0), "segments[0].mass"),
    (lambda b: b.update(knee_center_in_thigh_frame=[[0.0, -0.45]] * 3), "knee_center_in_thigh_frame must have shape"),
    (lambda b: b["joint_positions"].pop("hip_center"), "hip_center"),
    (lambda b: b.update(gravity=[0.0, None]), "gravity"),
])
def test_malformed_planar_leg_block_is_rejected(raw, mutate, words):
    broken = copy.deepcopy(raw)
    mutate(broken["planar_leg"])
    with pytest.raises(ProblemError) as error:
        planar_leg.check(GaitData.from_dict(broken))
    assert error.value.field == "planar_leg"
    assert words in error.value.reason


def test_missing_joint_angles_are_rejected(raw):
    broken = {k: v for k, v in raw.items() if k != "joint_angles"}
    with pytest.raises(ProblemError) as error:
        planar_leg.check(GaitData.from_dict(broken))
    assert error.value.field == "joint_angles"


# --- counts and layout ----------------------------------------------------------------------------

@pytest.mark.parametrize("coordinates, n_variables, n_equations", [("generalized", 671, 305), ("natural", 854, 488)])
def test_variable_and_constraint_counts_at_61_nodes(data, coordinates, n_variables, n_equations):
    nodes, geometry = node_data(data, 61)
    problem = ParameterNLP(nodes, geometry, MuscleSet.from_data(data), coordinates, "mechanical-energy")
    nlp, bounds = problem.build()
    assert nlp["x"].numel() == problem.n_variables == n_variables
    assert nlp["g"].numel() == problem.n_equations == n_equations
    assert np.all(bounds["lbg"] == 0) and np.all(bounds["ubg"] == 0)
    # the equations are linear in the design variables, block diagonal per node
    jac = ca.jacobian(nlp["g"], nlp["x"])
    assert not ca.depends_on(jac, nlp["x"])
    rows, cols = np.array(jac.sparsity().get_triplet())
    block, eqs = problem.block, n_equations // 61
    assert np.all(rows // eqs == cols // block)


def test_nodes_coincide_with_frames_at_61_and_are_interpolated_otherwise(data):
    on_frames, _ = node_data(data, 61)
    assert np.allclose(on_frames.time, data.time[::5])
    assert np.array_equal(on_frames.muscle_tendon_lengths, data.muscle_tendon_lengths[::5])
    between, _ = node_data(data, 40)
    frames = np.interp(between.time, data.time, data.muscle_tendon_lengths[:, 0])
    assert np.max(np.abs(between.muscle_tendon_lengths[:, 0] - frames)) < 1e-5


# --- muscle model inversion -----------------------------------------------------------------------

def test_activation_inversion_round_trips_with_the_forward_muscle_model(data):
    nodes, geometry = node_data(data, 61)
    problem = ParameterNLP(nodes, geometry, MuscleSet.from_data(data), "generalized", "mechanical-energy")
    state = problem.state
    sin_alpha0 = np.sin(data.muscle_array("pennation_angle_at_optimal"))
    activation = np.random.default_rng(5).uniform(0, 1, size=state.slope.shape)
    forces = mm.fiber_force_along_tendon(activation, state.norm_fiber_length, state.norm_fiber_velocity,
                                         sin_alpha0) * problem.max_force
    assert np.allclose(problem.activations(forces), activation, atol=1e-12)
    low, high = state.force_bounds()
    assert np.allclose(low, mm.fiber_force_along_tendon(0.0, state.norm_fiber_length, state.norm_fiber_velocity,
                                                        sin_alpha0), atol=1e-12)
    assert np.allclose(high, mm.fiber_force_along_tendon(1.0, state.norm_fiber_length, state.norm_fiber_velocity,
                                                         sin_alpha0), atol=1e-12)


def test_activation_rate_increases_with_excitation_so_excitation_bounds_are_rate_bounds():
    a, e = np.meshgrid(np.linspace(0, 1, 201), np.linspace(0, 1, 201))
    rate = mm.activation_derivative(e, a)
    assert np.all(np.diff(rate, axis=0) > 0)
    rate_low, rate_high = mm.activation_derivative(0.0, a), mm.activation_derivative(1.0, a)
    inverted = mm.excitation_from_activation(a, rate)
    assert np.allclose(inverted, e, atol=1e-10)
    assert np.allclose(mm.excitation_from_activation(a, rate_low), 0, atol=1e-10)
    assert np.allclose(mm.excitation_from_activation(a, rate_high), 1, atol=1e-10)


def test_finite_difference_rates_are_exact_for_quadratics():
    t = np.linspace(0.0, 3.0, 61)
    assert np.allclose(derivative_matrix(t) @ (2 * t ** 2 - t + 1), 4 * t - 1, atol=1e-10)


# --- the paper's question -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def solutions(data):
    out = {}
    for cost in COSTS:
        for guess in ("zero", "static"):
            for coordinates in ("generalized", "natural"):
                out[cost, guess, coordinates] = planar_leg.solve(
                    data, settings(cost=cost, initial_guess=guess, coordinates=coordinates, tolerance=TIGHT))
    return out


@pytest.mark.parametrize("guess", ("zero", "static"))
@pytest.mark.parametrize("cost", COSTS)
def test_generalized_and_natural_coordinates_give_the_same_solution(data, solutions, cost, guess):
    gen, nat = solutions[cost, guess, "generalized"], solutions[cost, guess, "natural"]
    assert gen.converged and nat.converged, (gen.solver_status, nat.solver_status)
    fmax = data.muscle_array("max_isometric_force")
    assert np.max(np.abs(gen.tendon_forces - nat.tendon_forces) / fmax) <= 1e-4
    assert nat.objective == pytest.approx(gen.objective, rel=1e-9)
    # and the same as from the other initial guess: one optimum per cost
    other = solutions[cost, "static" if guess == "zero" else "zero", "generalized"]
    assert np.max(np.abs(gen.tendon_forces - other.tendon_forces) / fmax) <= 1e-4
    assert gen.objective == pytest.approx(other.objective, rel=1e-9)


@pytest.mark.parametrize("cost", COSTS)
def test_solution_balances_the_inverse_dynamics_within_the_activation_bounds(solutions, cost):
    for coordinates in ("generalized", "natural"):
        result = solutions[cost, "static", coordinates]
        assert np.max(np.abs(result.muscle_torques - result.extra["joint_torques"])) < 1e-6
        assert result.activations.min() > -1e-6 and result.activations.max() < 1 + 1e-6


def test_hip_reaction_forces_equal_minus_the_hip_multipliers(solutions):
    gen, nat = solutions["forces-squared", "static", "generalized"], solutions["forces-squared", "static", "natural"]
    assert np.allclose(gen.extra["constraint_forces"], -nat.extra["constraint_forces"][:, 3:], atol=1e-6)


def test_mechanical_energy_objective_is_the_smoothed_integral_of_muscle_power(solutions):
    result = solutions["mechanical-energy", "zero", "generalized"]
    exact = result.extra["mechanical_energy_J"]
    bound = result.extra["power_smoothing_W"] * len(result.muscles) * result.time[-1]
    assert exact - bound <= result.objective <= exact


def test_exact_energy_minimizer_is_not_unique_and_the_smoothed_one_lies_in_its_set(data):
    """The paper's question has a simple answer for the energy cost: the minimizer is a set, not a point."""
    from solver.methods.planar_leg.optima import energy_optimum_summary
    from solver.methods.planar_leg.optimize import build_problem

    chosen = settings(nodes=13, tolerance=TIGHT)
    result = planar_leg.solve(data, chosen)
    problem, _, _ = build_problem(data, chosen)
    summary = energy_optimum_summary(problem, result.extra["joint_torques"], result.tendon_forces, result.muscles)
    # at most nodes (9 of 13 with the passive curve that is zero at 0.2 lMopt; all 13 with the seed's curve)
    assert summary["nodes_with_nonunique_forces"] >= 13 // 2
    assert summary["max_range_over_fmax"] > 0.5  # a muscle's optimal force can vary by more than half its Fmax
    assert summary["solution_inside_optimal_set"]
    assert summary["exact_minimum_J"] <= summary["solution_exact_energy_J"] <= summary["exact_minimum_J"] * (1 + 1e-4)
    assert result.objective_unit == "J"
    assert result.excitations is None


def test_activation_dynamics_keeps_excitations_in_bounds_and_agrees_between_systems(data):
    results = {c: planar_leg.solve(data, settings(activation_dynamics=True, coordinates=c,
                                                              initial_guess="zero", tolerance=TIGHT))
               for c in ("generalized", "natural")}
    fmax = data.muscle_array("max_isometric_force")
    for result in results.values():
        assert result.converged
        assert result.excitations.min() > -1e-6 and result.excitations.max() < 1 + 1e-6
        assert result.stats.n_constraints == result.stats.extra["n_equality_constraints"] + 61 * 9
        # the excitation re-integrates to the activation rates it was inverted from
        rates = derivative_matrix(result.time) @ result.activations
        assert np.allclose(mm.activation_derivative(result.excitations, result.activations), rates, atol=1e-8)
    gen, nat = results["generalized"], results["natural"]
    assert np.max(np.abs(gen.tendon_forces - nat.tendon_forces) / fmax) <= 1e-4
    assert nat.objective == pytest.approx(gen.objective, rel=1e-9)


def test_api_solve_returns_the_common_result_keys(raw):
    from solver.api import solve

    options = {"coordinates": "natural", "nodes": 31, "cost": "forces-squared"}
    result = solve(raw, "parameter-optimization", options).to_dict()
    json.dumps(result)
    assert result["method"] == "parameter-optimization" and result["converged"]
    assert len(result["time"]) == 31 and result["reserve_torques"] is None
    assert np.asarray(result["muscle_forces"]).shape == (31, 9)
    assert np.asarray(result["constraint_forces"]).shape == (31, 5)
    assert "lambda" in result["constraint_forces_note"]
    assert result["stats"]["n_variables"] == 31 * 14 and result["stats"]["n_constraints"] == 31 * 8


def test_study_reports_both_coordinate_systems(data):
    lines = []
    study = planar_leg.study(data, {"nodes": 21}, lines.append)
    assert [row["coordinates"] for row in study["rows"]] == ["generalized", "natural"]
    assert study["rows"][0]["n_variables"] == 21 * 11 and study["rows"][1]["n_variables"] == 21 * 14
    assert study["max_force_difference_over_fmax"] <= 1e-4
    assert len(lines) == 8  # six solves, the force difference, the energy minimizer
    assert study["energy_minimizer"]["nodes_with_nonunique_forces"] >= 21 // 2
    json.dumps(study)  # plain data, ready for `mrs study`


def test_progress_callback_sees_iterations_and_can_stop_the_solve(data):
    seen = []

    def stop_at_five(info):
        seen.append(info)
        return info.iteration >= 5

    result = planar_leg.solve(data, settings(nodes=21), stop_at_five)
    assert not result.converged and result.solver_status == "User_Requested_Stop"
    assert [i.iteration for i in seen] == list(range(6))
    assert all(np.isfinite(i.objective) for i in seen)


def test_velocities_and_accelerations_come_from_the_angle_spline_when_missing(raw, data):
    reduced = GaitData.from_dict({k: v for k, v in raw.items() if k not in ("joint_velocities", "joint_accelerations")})
    exact, _ = node_data(data, 61)
    derived, _ = node_data(reduced, 61)
    assert np.max(np.abs(derived.qd - exact.qd)) < 1e-3 * np.max(np.abs(exact.qd))
    assert np.max(np.abs(derived.qdd - exact.qdd)) < 5e-2 * np.max(np.abs(exact.qdd))  # 2nd derivative of a spline
