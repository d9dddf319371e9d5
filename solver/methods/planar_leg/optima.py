"""How unique is the mechanical-energy optimum? Exact linear programs, node by node.

Without activation dynamics the problem separates into one problem per node. With the exact
cost ``sum_m |F_m v_MT,m|`` each is a linear program (epigraph variables s_m >= +-F_m v_m):

    min sum_m s_m   s.t.   R F = tau,   F(a=0) <= F <= F(a=1),   -s <= F v <= s

Its optimal set is a face, not a point, wherever more muscles can share the torques at no
extra cost (all shortening muscles do: sum F v = -q'.tau is fixed). :func:`energy_optimal_ranges`
returns the minimum, and per muscle the smallest and largest force over that optimal set.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.optimize import linprog

from .nlp import ParameterNLP

#: Relative slack on the node's optimal cost when exploring the optimal face.
COST_SLACK = 1e-9


def energy_optimal_ranges(problem: ParameterNLP, torques: np.ndarray) -> dict[str, Any]:
    """Exact energy minimum (J) and the [K, M, 2] range of each muscle's force (N) over the minimizers."""
    nodes = problem.nodes
    velocity = nodes.muscle_tendon_velocities
    k_nodes, n_m = velocity.shape
    low, high = (b * problem.max_force for b in problem.state.force_bounds())
    power_cost = np.r_[np.zeros(n_m), np.ones(n_m)]
    node_minimum = np.zeros(k_nodes)
    ranges = np.zeros((k_nodes, n_m, 2))
    for k in range(k_nodes):
        a_ub = np.block([[np.diag(velocity[k]), -np.eye(n_m)], [-np.diag(velocity[k]), -np.eye(n_m)]])
        a_eq = np.hstack([nodes.moment_arms[k], np.zeros((3, n_m))])
        bounds = [*zip(low[k], high[k]), *[(0.0, None)] * n_m]
        best = linprog(power_cost, A_ub=a_ub, b_ub=np.zeros(2 * n_m), A_eq=a_eq, b_eq=torques[k], bounds=bounds)
        if best.status != 0:
            raise RuntimeError(f"node {k}: the exact energy LP failed ({best.message})")
        node_minimum[k] = best.fun
        a_face = np.vstack([a_ub, power_cost])
        b_face = np.r_[np.zeros(2 * n_m), best.fun * (1 + COST_SLACK) + COST_SLACK]
        for m in range(n_m):
            unit = np.zeros(2 * n_m)
            unit[m] = 1.0
            for side, sign in ((0, 1.0), (1, -1.0)):
                sol = linprog(sign * unit, A_ub=a_face, b_ub=b_face, A_eq=a_eq, b_eq=torques[k], bounds=bounds)
                ranges[k, m, side] = sign * sol.fun
    return {"minimum_J": float(nodes.quadrature_weights @ node_minimum), "force_ranges": ranges}


def energy_optimum_summary(problem: ParameterNLP, torques: np.ndarray, forces: np.ndarray,
                           muscles: list[str]) -> dict[str, Any]:
    """Figures for the study: how far the energy minimizer is from unique, and where ``forces`` lies."""
    exact = energy_optimal_ranges(problem, torques)
    ranges = exact["force_ranges"]
    width = (ranges[:, :, 1] - ranges[:, :, 0]) / problem.max_force
    tol = 1e-3 * problem.max_force
    inside = (forces >= ranges[:, :, 0] - tol) & (forces <= ranges[:, :, 1] + tol)
    return {
        "exact_minimum_J": exact["minimum_J"],
        "solution_exact_energy_J": problem.exact_energy(forces),
        "nodes": int(width.shape[0]),
        "nodes_with_nonunique_forces": int(np.sum(width.max(axis=1) > 1e-3)),
        "max_range_over_fmax": float(width.max()),
        "max_range_N_by_muscle": {m: float(np.max(ranges[:, i, 1] - ranges[:, i, 0])) for i, m in enumerate(muscles)},
        "max_range_over_fmax_by_node": width.max(axis=1).tolist(),
        "solution_inside_optimal_set": bool(np.all(inside)),
        "note": ("exact (unsmoothed) energy minimized node by node as linear programs; ranges are the smallest "
                 "and largest force of each muscle over all exact minimizers (1e-9 relative cost slack)"),
    }
