"""The two initial guesses of the planar-leg NLP: zero, or static optimization at every node.

The static guess solves its own small problem (forces as variables, this coordinate system's
inverse-dynamics torques, no reserves) through the shared IPOPT door with the planar leg's barrier.
"""

from __future__ import annotations

import dataclasses
import time

import casadi as ca
import numpy as np

from ...model.settings import PlanarLegSettings
from ...numerics.ipopt import IpoptOutcome, solve_nlp
from .nlp import IPOPT_EXTRA, ParameterNLP

#: The static guess's cost is 100 sum a^2 (IPOPT sees it at order 1 to 10).
STATIC_COST_FACTOR = 100.0


def static_forces(problem: ParameterNLP, torques: np.ndarray, settings: PlanarLegSettings
                  ) -> tuple[np.ndarray, IpoptOutcome]:
    """Static optimization at every node: min sum a^2 s.t. sum r F = tau, 0 <= a <= 1; forces [K, M] (N)."""
    k_nodes, n_m = problem.n_nodes, problem.n_muscles
    x = ca.SX.sym("f", n_m, k_nodes)  # F / Fmax, column k = node k
    state = problem.state
    act = ca.DM(state.slope.T) * x + ca.DM(state.offset.T)
    rows = [ca.DM(problem.nodes.moment_arms[k] * problem.max_force) @ x[:, k] / problem.weight for k in range(k_nodes)]
    low, high = state.force_bounds()
    rhs = (torques / problem.weight).ravel()
    start = np.clip(0.0, low, high).ravel()
    outcome = solve_nlp(ca.vec(x), STATIC_COST_FACTOR * ca.sumsqr(act), ca.vertcat(*rows), start,
                        low.ravel(), high.ravel(), rhs, rhs, dataclasses.replace(settings, max_wall_time=None),
                        objective_scale=1.0 / STATIC_COST_FACTOR, ipopt_extra=IPOPT_EXTRA, name="planar_leg_static")
    return outcome.x.reshape(k_nodes, n_m) * problem.max_force, outcome


def initial_guess(problem: ParameterNLP, kind: str, settings: PlanarLegSettings) -> tuple[np.ndarray, dict]:
    """x0 for 'zero' (every variable 0) or 'static' (static-optimization forces with the matching
    reaction forces or multipliers from this coordinate system's inverse dynamics), and its figures."""
    if kind == "zero":
        return np.zeros(problem.n_variables), {"seconds": 0.0}
    start = time.perf_counter()
    extra, torques = problem.inverse_dynamics()
    forces, outcome = static_forces(problem, torques, settings)
    return problem.encode(extra, forces), {"seconds": time.perf_counter() - start,
                                           "static_converged": outcome.success,
                                           "static_iterations": outcome.iterations}
