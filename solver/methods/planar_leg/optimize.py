"""The planar leg's entry points: build the NLP, solve it into a :class:`~solver.result.Result`, and
the seed paper's table over both coordinate systems (see the package docstring for the method).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable, Mapping

import numpy as np

from ...model.muscle_set import MuscleSet
from ...model.problem import GaitData
from ...model.settings import PARAMETER_OPTIMIZATION, PlanarLegSettings, settings_for
from ...numerics.progress import ProgressCallback
from ...result import Result, SolveStats
from .data import NodeData, check, node_data
from .guess import initial_guess
from .model import LegGeometry
from .natural import MULTIPLIER_NOTE
from .nlp import COST_UNITS, POWER_SMOOTHING, ParameterNLP
from .optima import energy_optimum_summary

REACTION_NOTE = ("hip reaction force (N) of the pelvis on the thigh, [F_x, F_y] per node, ground frame "
                 "(x anterior, y up)")
MODEL_NOTE = ("rigid planar leg from the planar_leg block: knee fixed in the thigh frame at the mean of "
              "knee_center_in_thigh_frame; moment arms and muscle-tendon lengths from the file (OpenSim); "
              "no passive joint torques")
#: Default IPOPT tolerance of the study (the method's own default is the shared 1e-6).
STUDY_TOLERANCE = 1e-10
#: The seed paper's figures (SQP on a Pentium IV) for the table's context.
PAPER_REFERENCE = {
    "generalized": {"n_variables": 671, "n_equations": 305, "cost_J": 514.76},
    "natural": {"n_variables": 854, "n_equations": 488, "cost_J": 575.96},
    "solve_time": "16-45 min (contraction dynamics), 2.0-8.4 h (with activation dynamics)",
}


def build_problem(data: GaitData, settings: PlanarLegSettings) -> tuple[ParameterNLP, NodeData, LegGeometry]:
    """The NLP of the settings' coordinates, cost and activation-dynamics choice."""
    nodes, geometry = node_data(data, settings.nodes)
    muscles = MuscleSet.from_data(data)
    problem = ParameterNLP(nodes, geometry, muscles, settings.coordinates, settings.cost,
                           settings.activation_dynamics, settings.activation_time_constant,
                           settings.deactivation_time_constant, settings.activation_smoothing)
    return problem, nodes, geometry


def solve(data: GaitData, settings: PlanarLegSettings, on_iteration: ProgressCallback | None = None) -> Result:
    """Solve with checked settings; never raises for numerics."""
    start = time.perf_counter()
    problem, nodes, _ = build_problem(data, settings)
    x0, guess_stats = initial_guess(problem, settings.initial_guess, settings)
    outcome = problem.solve(x0, settings, on_iteration)
    extra_forces, forces = problem.decode(outcome.x)
    _, id_torques = problem.inverse_dynamics()
    activations = problem.activations(forces)
    state = problem.state
    lopt = problem.muscles.optimal_fiber_length.T
    vmax = problem.muscles.max_contraction_velocity.T
    muscle_torques = np.einsum("kdm,km->kd", nodes.moment_arms, forces)
    n_inequalities = problem.n_constraints - problem.n_equations
    result_stats = SolveStats(
        iterations=outcome.iterations, solve_seconds=outcome.solve_seconds,
        total_seconds=time.perf_counter() - start, n_variables=problem.n_variables,
        n_constraints=problem.n_constraints, max_torque_error=float(np.max(np.abs(muscle_torques - id_torques))),
        build_seconds=outcome.build_seconds,
        extra={"initial_guess_seconds": guess_stats["seconds"], "n_equality_constraints": problem.n_equations,
               "n_inequality_constraints": n_inequalities,
               **{k: v for k, v in guess_stats.items() if k != "seconds"}})
    natural = settings.coordinates == "natural"
    extra = {
        "coordinates": settings.coordinates,
        "cost": settings.cost,
        "muscle_forces": forces,
        "joint_torques": id_torques,
        "constraint_forces": extra_forces,
        "constraint_forces_note": MULTIPLIER_NOTE if natural else REACTION_NOTE,
        "mechanical_energy_J": problem.exact_energy(forces),
        "objective_note": _objective_note(settings.cost),
        "model_note": MODEL_NOTE,
        "opensim_torque_difference": {dof: float(np.max(np.abs(id_torques[:, j] - nodes.opensim_torques[:, j])))
                                      for j, dof in enumerate(nodes.dofs)},
    }
    if settings.cost == "mechanical-energy":
        extra["power_smoothing_W"] = POWER_SMOOTHING
    return Result(
        method=PARAMETER_OPTIMIZATION,
        status=outcome.status,
        solver_status=outcome.ipopt_status,
        objective=outcome.f * problem.objective_scale,
        objective_unit=COST_UNITS[settings.cost],
        time=nodes.time,
        dofs=list(nodes.dofs),
        muscles=data.muscle_names,
        excitations=problem.excitations(activations) if settings.activation_dynamics else None,
        activations=activations,
        tendon_forces=forces,
        fiber_lengths=state.norm_fiber_length * lopt,
        fiber_velocities=state.norm_fiber_velocity * vmax * lopt,
        reserve_torques=None,
        muscle_torques=muscle_torques,
        stats=result_stats,
        settings=settings.to_dict(),
        extra=extra,
    )


def _objective_note(cost: str) -> str:
    if cost == "mechanical-energy":
        return (f"integral over the nodes (trapezoidal) of sum_m sqrt((F_m v_MT,m)^2 + eps^2) - eps, "
                f"eps = {POWER_SMOOTHING:g} W (J); mechanical_energy_J is the unsmoothed integral of sum |F v_MT|. "
                "The exact energy has many minimizers (shortening muscles can share the torques at no cost); "
                "the smoothing selects one, weakly: use a tight tolerance (1e-10) for reproducible forces")
    if cost == "activations-squared":
        return "integral over the nodes (trapezoidal) of sum_m a_m^2 (s)"
    return "integral over the nodes (trapezoidal) of sum_m (F_m / Fmax_m)^2 (s)"


def study(data: GaitData, options: Mapping[str, Any] | None = None,
          report: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The paper's table: per coordinate system the number of variables and equations, the cost, the solve
    time from the zero and the static guess and with activation dynamics from the static guess; plus the
    largest difference between the two systems' muscle forces.

    ``options`` are parameter-optimization options (cost, nodes, tolerances, ...); ``coordinates``,
    ``initial_guess`` and ``activation_dynamics`` are set by the study. The tolerance defaults to
    ``STUDY_TOLERANCE`` (1e-10): at 1e-6 the weakly determined energy minimizer is ~2% Fmax off.
    For the mechanical-energy cost, ``energy_minimizer`` tells how far the exact minimizer is from
    unique (see :mod:`solver.planar_leg.optima`).
    """
    say = report or (lambda message: None)
    given = {k: v for k, v in dict(options or {}).items()
             if k not in ("coordinates", "initial_guess", "activation_dynamics")}
    base = settings_for(PARAMETER_OPTIMIZATION, {"tolerance": STUDY_TOLERANCE, **given})
    check(data)
    runs: dict[tuple[str, str, bool], Result] = {}
    used: dict[tuple[str, str, bool], PlanarLegSettings] = {}
    for coordinates in ("generalized", "natural"):
        for guess, dynamics in (("zero", False), ("static", False), ("static", True)):
            settings = dataclasses.replace(base, coordinates=coordinates, initial_guess=guess,
                                           activation_dynamics=dynamics)
            result = solve(data, settings)
            runs[coordinates, guess, dynamics], used[coordinates, guess, dynamics] = result, settings
            say(f"{coordinates:11s} guess={guess:6s} activation_dynamics={str(dynamics):5s} "
                f"{result.solver_status}: {result.objective:.6g} {result.objective_unit} in "
                f"{result.stats.solve_seconds:.3f} s ({result.stats.iterations} iterations)")
    rows = [_study_row(runs, coordinates) for coordinates in ("generalized", "natural")]
    fmax = MuscleSet.from_data(data).max_isometric_force.ravel()

    def difference(key: tuple[str, bool]) -> float:
        a = runs["generalized", key[0], key[1]].tendon_forces
        b = runs["natural", key[0], key[1]].tendon_forces
        return float(np.max(np.abs(a - b)))

    def relative(key: tuple[str, bool]) -> float:
        a = runs["generalized", key[0], key[1]].tendon_forces
        b = runs["natural", key[0], key[1]].tendon_forces
        return float(np.max(np.abs(a - b) / fmax))

    keys = {"from_zero": ("zero", False), "from_static": ("static", False),
            "activation_dynamics_from_static": ("static", True)}
    out = {
        "rows": rows,
        "settings": {k: v for k, v in base.to_dict().items()
                     if k not in ("coordinates", "initial_guess", "activation_dynamics")},
        "max_force_difference_N": max(difference(k) for k in keys.values()),
        "max_force_difference_N_by_run": {name: difference(k) for name, k in keys.items()},
        "max_force_difference_over_fmax": max(relative(k) for k in keys.values()),
        "max_cost_difference": max(abs(runs["generalized", g, d].objective - runs["natural", g, d].objective)
                                   for g, d in keys.values()),
        "cost": base.cost,
        "cost_unit": COST_UNITS[base.cost],
        "opensim_torque_difference": runs["generalized", "static", False].extra["opensim_torque_difference"],
        "paper_reference": PAPER_REFERENCE,
    }
    say(f"max |F_generalized - F_natural| = {out['max_force_difference_N']:.3g} N "
        f"({out['max_force_difference_over_fmax']:.3g} Fmax)")
    if base.cost == "mechanical-energy":
        reference = runs["generalized", "static", False]
        problem, _, _ = build_problem(data, used["generalized", "static", False])
        out["energy_minimizer"] = energy_optimum_summary(problem, reference.extra["joint_torques"],
                                                         reference.tendon_forces, reference.muscles)
        summary = out["energy_minimizer"]
        say(f"exact energy minimum {summary['exact_minimum_J']:.6g} J; minimizer not unique at "
            f"{summary['nodes_with_nonunique_forces']} of {summary['nodes']} nodes (force ranges up to "
            f"{summary['max_range_over_fmax']:.2f} Fmax)")
    return out


def _study_row(runs: dict[tuple[str, str, bool], Result], coordinates: str) -> dict[str, Any]:
    """One coordinate system's row of the study: sizes, costs, times and iterations of its three runs."""
    zero, static, dyn = (runs[coordinates, "zero", False], runs[coordinates, "static", False],
                         runs[coordinates, "static", True])
    return {
        "coordinates": coordinates,
        "n_variables": static.stats.n_variables,
        "n_constraints": static.stats.n_constraints,
        "n_constraints_activation_dynamics": dyn.stats.n_constraints,
        "cost": static.objective,
        "cost_from_zero": zero.objective,
        "cost_activation_dynamics": dyn.objective,
        "cost_unit": static.objective_unit,
        "seconds_from_zero": zero.stats.solve_seconds,
        "seconds_from_static": static.stats.solve_seconds,
        "seconds_activation_dynamics_from_static": dyn.stats.solve_seconds,
        "iterations_from_zero": zero.stats.iterations,
        "iterations_from_static": static.stats.iterations,
        "iterations_activation_dynamics": dyn.stats.iterations,
        "static_guess_seconds": static.stats.extra["initial_guess_seconds"],
        "converged": bool(zero.converged and static.converged and dyn.converged),
    }
