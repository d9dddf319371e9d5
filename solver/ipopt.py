"""One call into IPOPT through CasADi: options from the settings, progress callback, timing, outcome."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .progress import IterationCallback, ProgressCallback

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # MUMPS gains nothing from threads at this size


@dataclass(frozen=True)
class IpoptOutcome:
    """What IPOPT returned, as NumPy arrays plus its status and timings."""

    x: np.ndarray
    f: float
    g: np.ndarray
    lam_g: np.ndarray
    status: str
    success: bool
    iterations: int
    solve_seconds: float
    build_seconds: float


def ipopt_options(settings: dict[str, Any], extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """IPOPT options from the method settings (tolerance, iterations, wall time, linear solver)."""
    tol = float(settings.get("tolerance", 1e-6))
    opts: dict[str, Any] = {
        "tol": tol,
        "dual_inf_tol": max(tol, 1e-12) * 1e2,
        "constr_viol_tol": max(tol, 1e-12) * 1e-2,
        "compl_inf_tol": max(tol, 1e-12) * 1e2,
        "acceptable_iter": 0,  # never stop at "acceptable": report what was asked for
        "max_iter": int(settings.get("max_iterations", 3000)),
        "linear_solver": settings.get("linear_solver", "mumps"),
        "print_level": 0,
        "sb": "yes",
        "mu_strategy": "adaptive",
        "nlp_scaling_method": "gradient-based",
        "mumps_mem_percent": 5,  # MUMPS' default 1000% over-allocates (and zeroes) memory every factorization
    }
    if settings.get("max_wall_time") is not None:
        opts["max_wall_time"] = float(settings["max_wall_time"])
    opts.update(extra or {})
    return opts


def solve_nlp(x: ca.SX | ca.MX, f: ca.SX | ca.MX, g: ca.SX | ca.MX, x0: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
              lbg: np.ndarray, ubg: np.ndarray, settings: dict[str, Any],
              on_iteration: ProgressCallback | None = None, objective_scale: float = 1.0,
              ipopt_extra: dict[str, Any] | None = None) -> IpoptOutcome:
    """Build the solver for min f(x) s.t. lbg <= g(x) <= ubg, lbx <= x <= ubx and run it once."""
    started = time.perf_counter()
    options: dict[str, Any] = {"ipopt": ipopt_options(settings, ipopt_extra), "print_time": False,
                               "error_on_fail": False}
    callback = None
    if on_iteration is not None:
        callback = IterationCallback(x.numel(), g.numel(), lbg, ubg, on_iteration, objective_scale)
        options["iteration_callback"] = callback
    solver = ca.nlpsol("nlp", "ipopt", {"x": x, "f": f, "g": g}, options)
    build_seconds = time.perf_counter() - started
    started = time.perf_counter()
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    solve_seconds = time.perf_counter() - started
    stats = solver.stats()
    return IpoptOutcome(
        x=np.asarray(sol["x"]).ravel(),
        f=float(sol["f"]),
        g=np.asarray(sol["g"]).ravel(),
        lam_g=np.asarray(sol["lam_g"]).ravel(),
        status=str(stats.get("return_status", "unknown")),
        success=bool(stats.get("success", False)),
        iterations=int(stats.get("iter_count", 0)),
        solve_seconds=solve_seconds,
        build_seconds=build_seconds,
    )
