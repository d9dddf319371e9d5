"""Benchmark of the planar-leg parameter optimization: the seed paper's table for the leg-raise data.

Run: ``python tests/bench_planar_leg.py [--cost COST|all] [--nodes 61] [--repeats 3] [--optima] [--measured-points]``.
Not collected by pytest. For each coordinate system: number of variables and equations, cost,
IPOPT solve time from the zero and from the static-optimization guess, and with activation
dynamics from the static guess (median of the repeats); then the largest difference between the
two systems' muscle forces. ``--optima`` also prints, for the mechanical-energy cost, how far the
exact minimizer is from unique: ranges of optimal forces, simplex vertices in both systems,
and the effect of the smoothing eps.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from solver.methods import planar_leg  # noqa: E402
from solver.methods.planar_leg.optimize import build_problem  # noqa: E402
from solver.model.problem import GaitData  # noqa: E402
from solver.model.settings import settings_for  # noqa: E402

from shared_data import shared_path  # noqa: E402

DATA = shared_path("gait10dof18musc_legraise_r.json")
COSTS = ("mechanical-energy", "activations-squared", "forces-squared")
TIME_KEYS = ("seconds_from_zero", "seconds_from_static", "seconds_activation_dynamics_from_static")


def table(data: GaitData, cost: str, nodes: int, repeats: int) -> None:
    studies = [planar_leg.study(data, {"cost": cost, "nodes": nodes}) for _ in range(repeats)]
    study = studies[-1]
    unit = study["cost_unit"]
    print(f"\ncost {cost} ({unit}), {nodes} nodes, IPOPT tol {study['settings']['tolerance']:g}, "
          f"{study['settings']['linear_solver']}; solve times: median of {repeats} (iterations)")
    print(f"{'coordinates':12s} {'n_var':>6s} {'n_eq':>5s} {'cost':>12s} {'t zero (s)':>14s} {'t static (s)':>14s} "
          f"{'t act.dyn. static (s)':>22s} {'cost act.dyn.':>14s}")
    for i, row in enumerate(study["rows"]):
        t = {k: statistics.median(s["rows"][i][k] for s in studies) for k in TIME_KEYS}
        print(f"{row['coordinates']:12s} {row['n_variables']:6d} {row['n_constraints']:5d} {row['cost']:12.6f} "
              f"{t['seconds_from_zero']:8.3f} ({row['iterations_from_zero']:3d}) "
              f"{t['seconds_from_static']:8.3f} ({row['iterations_from_static']:3d}) "
              f"{t['seconds_activation_dynamics_from_static']:16.3f} ({row['iterations_activation_dynamics']:3d}) "
              f"{row['cost_activation_dynamics']:14.6f}")
    by_run = ", ".join(f"{k} {v:.2e}" for k, v in study["max_force_difference_N_by_run"].items())
    print(f"max |F_generalized - F_natural| = {study['max_force_difference_N']:.3e} N "
          f"({study['max_force_difference_over_fmax']:.2e} Fmax; {by_run}); "
          f"max cost difference {study['max_cost_difference']:.2e} {unit}; "
          f"all converged: {all(r['converged'] for r in study['rows'])}")


def simplex_vertex(data: GaitData, coordinates: str, nodes: int) -> tuple[float, np.ndarray]:
    """The exact (unsmoothed) energy problem as one LP in the given coordinates, solved by HiGHS dual simplex."""
    import casadi as ca
    import scipy.sparse as sp
    from scipy.optimize import linprog

    settings = settings_for("parameter-optimization", {"nodes": nodes, "coordinates": coordinates})
    problem, node, _ = build_problem(data, settings)
    nlp, bounds = problem.build()
    x = nlp["x"]
    jac = ca.Function("equation_jacobian", [x], [ca.jacobian(nlp["g"], x)])(0)
    a_eq = sp.csc_matrix(jac.sparse())
    g0 = np.asarray(ca.Function("equations", [x], [nlp["g"]])(0)).ravel()
    n, (k_nodes, n_m) = problem.n_variables, node.muscle_tendon_velocities.shape
    force_index = np.array([k * problem.block + problem.n_extra + m for k in range(k_nodes) for m in range(n_m)])
    power = (problem.max_force * node.muscle_tendon_velocities).ravel()
    rows = np.arange(2 * k_nodes * n_m)
    cols = np.r_[np.repeat(force_index, 2), n + np.repeat(np.arange(k_nodes * n_m), 2)]
    vals = np.r_[np.ravel(np.c_[power, -power]), -np.ones(2 * k_nodes * n_m)]
    a_ub = sp.csc_matrix((vals, (np.r_[rows, rows], cols)), shape=(2 * k_nodes * n_m, n + k_nodes * n_m))
    lower, upper = np.r_[bounds["lbx"], np.zeros(k_nodes * n_m)], np.r_[bounds["ubx"], np.full(k_nodes * n_m, np.inf)]
    sol = linprog(np.r_[np.zeros(n), np.repeat(node.quadrature_weights, n_m)], A_ub=a_ub, b_ub=np.zeros(a_ub.shape[0]),
                  A_eq=sp.hstack([a_eq, sp.csc_matrix((a_eq.shape[0], k_nodes * n_m))]), b_eq=-g0,
                  bounds=[(None if np.isinf(lo) else lo, None if np.isinf(hi) else hi) for lo, hi in zip(lower, upper)],
                  method="highs-ds")
    return float(sol.fun), problem.decode(sol.x[:n])[1]


def optima(data: GaitData, nodes: int) -> None:
    """How far the mechanical-energy minimizer is from unique, with figures."""
    import solver.methods.planar_leg.nlp as nlp_module
    from solver.methods.planar_leg.optima import energy_optimal_ranges

    settings = settings_for("parameter-optimization", {"nodes": nodes, "tolerance": 1e-10})
    result = planar_leg.solve(data, settings)
    problem, node, _ = build_problem(data, settings)
    exact = energy_optimal_ranges(problem, result.extra["joint_torques"])
    ranges = exact["force_ranges"]
    fmax = problem.max_force
    width = (ranges[:, :, 1] - ranges[:, :, 0]) / fmax
    print(f"\nmechanical energy, exact (unsmoothed) minimum by node-wise LPs: {exact['minimum_J']:.6f} J")
    print(f" nodes whose optimal forces are not unique (some muscle's range > 1e-3 Fmax): "
          f"{int(np.sum(width.max(axis=1) > 1e-3))} of {node.n_nodes}")
    print(" widest range of optimal forces per node (Fmax):", " ".join(f"{w:.2f}" for w in width.max(axis=1)))
    print(" per muscle: widest range (N), nodes with a range > 1% Fmax")
    for m, name in enumerate(result.muscles):
        print(f"   {name:13s} {np.max(ranges[:, m, 1] - ranges[:, m, 0]):8.1f} {int(np.sum(width[:, m] > 0.01)):4d}")
    vertices = {c: simplex_vertex(data, c, nodes) for c in ("generalized", "natural")}
    diff = np.abs(vertices["generalized"][1] - vertices["natural"][1]) / fmax
    print(f" dual simplex (HiGHS) on the exact LP: generalized {vertices['generalized'][0]:.9f} J, natural "
          f"{vertices['natural'][0]:.9f} J; forces differ by up to {diff.max():.3f} Fmax at "
          f"{int(np.sum(diff.max(axis=1) > 1e-6))} of {node.n_nodes} nodes")
    print(f" IPOPT, smoothed (eps {nlp_module.POWER_SMOOTHING:g} W, tol 1e-10): exact energy of its forces "
          f"{result.extra['mechanical_energy_J']:.6f} J")
    for k in (node.n_nodes // 4, node.n_nodes // 2):
        print(f" t = {node.time[k]:g} s: muscle, IPOPT, simplex generalized, simplex natural, [min, max] optimal (N)")
        for m, name in enumerate(result.muscles):
            print(f"   {name:13s} {result.tendon_forces[k, m]:8.1f} {vertices['generalized'][1][k, m]:8.1f} "
                  f"{vertices['natural'][1][k, m]:8.1f}   [{ranges[k, m, 0]:8.1f}, {ranges[k, m, 1]:8.1f}]")
    default = nlp_module.POWER_SMOOTHING
    try:
        for eps in (1e-2, 1e-4):
            nlp_module.POWER_SMOOTHING = eps
            other = planar_leg.solve(data, settings)
            print(f" eps {eps:g} W instead: exact energy {other.extra['mechanical_energy_J']:.6f} J, "
                  f"forces move by up to "
                  f"{np.max(np.abs(other.tendon_forces - result.tendon_forces) / fmax):.3f} Fmax "
                  f"({other.stats.iterations} iterations)")
    finally:
        nlp_module.POWER_SMOOTHING = default


def measured_points(data: GaitData, raw: dict, nodes: int) -> None:
    """Natural coordinates fed with the file's joint centres (thigh length not constant) instead of derived ones."""
    from scipy.interpolate import CubicSpline

    from solver.methods.planar_leg.nlp import ParameterNLP

    settings = settings_for("parameter-optimization", {"nodes": nodes, "tolerance": 1e-10, "coordinates": "natural"})
    derived, node, geometry = build_problem(data, settings)
    centres = raw["planar_leg"]["joint_positions"]
    points = np.hstack([np.asarray(centres[k]) for k in ("hip_center", "knee_center", "ankle_center", "mtp")])
    spline = CubicSpline(data.time, points, axis=0)
    problem = ParameterNLP(node, geometry, derived.muscles, "natural", "mechanical-energy",
                           natural_kinematics=(spline(node.time), spline(node.time, 2)))
    outcome = problem.solve(np.zeros(problem.n_variables), settings)
    cost = outcome.f * problem.objective_scale
    consistent = planar_leg.solve(data, {**settings, "coordinates": "generalized"})
    _, torques = problem.inverse_dynamics()
    gap = np.abs(torques - consistent.extra["joint_torques"]).max(axis=0)
    print(f"\nnatural coordinates from the measured joint centres (not derived from the generalized ones): "
          f"{cost:.4f} J ({outcome.ipopt_status}) vs generalized {consistent.objective:.4f} J; "
          f"joint torques differ by up to", {d: round(float(v), 3) for d, v in zip(node.dofs, gap)}, "N*m")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cost", default="mechanical-energy", choices=(*COSTS, "all"))
    parser.add_argument("--nodes", type=int, default=61)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--optima", action="store_true")
    parser.add_argument("--measured-points", action="store_true",
                        help="also solve natural coordinates fed with the file's (inconsistent) joint centres")
    args = parser.parse_args()
    if not DATA.exists():
        sys.exit(f"shared data not found at {DATA}")
    raw = json.loads(DATA.read_text())
    data = GaitData.from_dict(raw)
    study = planar_leg.study(data, {"nodes": args.nodes})
    print("rigid planar leg vs OpenSim joint torques, max |difference| (N*m):",
          {k: round(v, 4) for k, v in study["opensim_torque_difference"].items()})
    print("paper (SQP, Pentium IV):", study["paper_reference"])
    for cost in COSTS if args.cost == "all" else (args.cost,):
        table(data, cost, args.nodes, args.repeats)
    if args.optima:
        optima(data, args.nodes)
    if args.measured_points:
        measured_points(data, raw, args.nodes)


if __name__ == "__main__":
    main()
