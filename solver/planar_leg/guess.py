"""IPOPT for the planar-leg NLP, and its two initial guesses (zero, static optimization).

IPOPT starts with barrier parameter ``MU_INIT`` = 1e-3 instead of its 0.1: on the near-linear
energy cost it halves the iterations (with activation dynamics from the static guess 1075 -> 450
at tol 1e-10) and changes nothing measurable for the quadratic costs.
"""

from __future__ import annotations

import time
from typing import Any, Mapping

import casadi as ca
import numpy as np

from .nlp import ParameterNLP
from ..progress import IterationCallback, ProgressCallback


MU_INIT = 1e-3


def ipopt_options(settings: Mapping[str, Any], callback: Any = None) -> dict[str, Any]:
    opts: dict[str, Any] = {
        "ipopt.tol": settings["tolerance"],
        "ipopt.max_iter": settings["max_iterations"],
        "ipopt.linear_solver": settings["linear_solver"],
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.mu_init": MU_INIT,
    }
    if settings.get("max_wall_time") is not None:
        opts["ipopt.max_wall_time"] = settings["max_wall_time"]
    if callback is not None:
        opts["iteration_callback"] = callback
    return opts


def run_ipopt(nlp: dict, bounds: Mapping[str, np.ndarray], x0: np.ndarray, settings: Mapping[str, Any],
              on_iteration: ProgressCallback | None = None, name: str = "planar_leg",
              objective_scale: float = 1.0) -> tuple[np.ndarray, dict]:
    """Solve; returns x and stats (success, solver_status, iterations, solve_seconds, objective / objective_scale)."""
    callback = None
    if on_iteration is not None:
        callback = IterationCallback(int(nlp["x"].numel()), int(nlp["g"].numel()), bounds["lbg"], bounds["ubg"],
                                     on_iteration, objective_scale=1.0 / objective_scale)
    solver = ca.nlpsol(name, "ipopt", nlp, ipopt_options(settings, callback))
    start = time.perf_counter()
    out = solver(x0=x0, **bounds)
    elapsed = time.perf_counter() - start
    stats = solver.stats()
    return np.asarray(out["x"]).ravel(), {
        "success": bool(stats.get("success", False)),
        "solver_status": str(stats.get("return_status", "unknown")),
        "iterations": int(stats.get("iter_count", -1)),
        "solve_seconds": elapsed,
        "objective": float(out["f"]) / objective_scale,
    }


def static_forces(problem: ParameterNLP, torques: np.ndarray, settings: Mapping[str, Any]) -> tuple[np.ndarray, dict]:
    """Static optimization at every node: min sum a^2 s.t. sum r F = tau, 0 <= a <= 1; forces [K, M] (N)."""
    k_nodes, n_m = problem.n_nodes, problem.n_muscles
    x = ca.SX.sym("f", n_m, k_nodes)
    state = problem.state
    act = ca.DM(state.slope.T) * x + ca.DM(state.offset.T)
    rows = [ca.DM(problem.nodes.moment_arms[k] * problem.max_force) @ x[:, k] / problem.weight for k in range(k_nodes)]
    low, high = state.force_bounds()
    nlp = {"x": ca.vec(x), "f": 100.0 * ca.sumsqr(act), "g": ca.vertcat(*rows)}
    rhs = (torques / problem.weight).ravel()
    start = np.clip(0.0, low, high).ravel()
    sol, stats = run_ipopt(nlp, {"lbx": low.ravel(), "ubx": high.ravel(), "lbg": rhs, "ubg": rhs}, start,
                           {**settings, "max_wall_time": None}, name="planar_leg_static")
    return sol.reshape(k_nodes, n_m) * problem.max_force, stats


def initial_guess(problem: ParameterNLP, kind: str, settings: Mapping[str, Any]) -> tuple[np.ndarray, dict]:
    """x0 for 'zero' (every variable 0) or 'static' (static-optimization forces with the matching
    reaction forces or multipliers from this coordinate system's inverse dynamics)."""
    if kind == "zero":
        return np.zeros(problem.n_variables), {"seconds": 0.0}
    start = time.perf_counter()
    extra, torques = problem.inverse_dynamics()
    forces, stats = static_forces(problem, torques, settings)
    return problem.encode(extra, forces), {"seconds": time.perf_counter() - start, "static_converged": stats["success"],
                                           "static_iterations": stats["iterations"]}
