"""Benchmark of the planar-leg parameter optimization: the seed paper's table for the leg-raise data.

Run: ``python tests/bench_planar_leg.py [--cost COST|all] [--nodes 61] [--repeats 3] [--optima]``.
Not collected by pytest. For each coordinate system: number of variables and equations, cost,
IPOPT solve time from the zero and from the static-optimization guess, and with activation
dynamics from the static guess (median of the repeats); then the largest difference between the
two systems' muscle forces. ``--optima`` also prints, for the mechanical-energy cost, the range
of optimal forces at the nodes where every muscle-tendon velocity is zero.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from solver.options import check_options  # noqa: E402
from solver.planar_leg import build_problem, run_parameter_study, solve_parameter_optimization  # noqa: E402
from solver.problem import GaitData  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "gait10dof18musc_legraise_r.json"
COSTS = ("mechanical-energy", "activations-squared", "forces-squared")
TIME_KEYS = ("seconds_from_zero", "seconds_from_static", "seconds_activation_dynamics_from_static")


def table(data: GaitData, cost: str, nodes: int, repeats: int) -> None:
    studies = [run_parameter_study(data, {"cost": cost, "nodes": nodes}) for _ in range(repeats)]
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


def optima(data: GaitData, nodes: int) -> None:
    """The energy minimizer is not unique where all v_MT = 0: range of each muscle's optimal force there."""
    from scipy.optimize import linprog

    settings = check_options("parameter-optimization", {"nodes": nodes})
    result = solve_parameter_optimization(data, settings)
    problem, node, _ = build_problem(data, settings)
    low, high = (b * problem.max_force for b in problem.state.force_bounds())
    still = np.flatnonzero(np.abs(node.muscle_tendon_velocities).max(axis=1) < 1e-12)
    print(f"\nmechanical energy: nodes where every v_MT = 0 (their forces do not change the cost): "
          f"t = {', '.join(f'{node.time[k]:g}' for k in still)} s")
    for k in still:
        print(f" t = {node.time[k]:g} s: muscle, IPOPT force (N), [min, max] of optimal forces (N)")
        for m, name in enumerate(result.muscles):
            c = np.zeros(len(result.muscles))
            c[m] = 1.0
            kw = {"A_eq": node.moment_arms[k], "b_eq": result.extra["joint_torques"][k],
                  "bounds": list(zip(low[k], high[k]))}
            lo, hi = linprog(c, **kw).fun, -linprog(-c, **kw).fun
            print(f"   {name:13s} {result.tendon_forces[k, m]:8.1f}   [{lo:8.1f}, {hi:8.1f}]")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cost", default="mechanical-energy", choices=(*COSTS, "all"))
    parser.add_argument("--nodes", type=int, default=61)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--optima", action="store_true")
    args = parser.parse_args()
    if not DATA.exists():
        sys.exit(f"shared data not found at {DATA}")
    data = GaitData.from_dict(json.loads(DATA.read_text()))
    study = run_parameter_study(data, {"nodes": args.nodes})
    print("rigid planar leg vs OpenSim joint torques, max |difference| (N*m):",
          {k: round(v, 4) for k, v in study["opensim_torque_difference"].items()})
    print("paper (SQP, Pentium IV):", study["paper_reference"])
    for cost in COSTS if args.cost == "all" else (args.cost,):
        table(data, cost, args.nodes, args.repeats)
    if args.optima:
        optima(data, args.nodes)


if __name__ == "__main__":
    main()
