"""The only call into IPOPT (through CasADi), and the one mapping of IPOPT's return statuses.

Every method builds its NLP and hands it to :func:`solve_nlp`; the outcome carries a
:class:`~solver.result.SolveStatus`, so nothing outside this module reads IPOPT's status words.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Mapping

import casadi as ca
import numpy as np

from ..model.settings import SolverOptions
from ..result import SolveStatus
from .heap import reused_heap
from .iteration_callback import IterationCallback
from .progress import ProgressCallback, callback_step

#: IPOPT's return status -> the result's status. Anything not listed is an ERROR.
IPOPT_STATUS: dict[str, SolveStatus] = {
    "Solve_Succeeded": SolveStatus.CONVERGED,
    "Solved_To_Acceptable_Level": SolveStatus.NOT_CONVERGED,  # acceptable_iter is 0, so only on request
    "Feasible_Point_Found": SolveStatus.NOT_CONVERGED,
    "Maximum_Iterations_Exceeded": SolveStatus.NOT_CONVERGED,
    "Search_Direction_Becomes_Too_Small": SolveStatus.NOT_CONVERGED,
    "Restoration_Failed": SolveStatus.NOT_CONVERGED,
    "Diverging_Iterates": SolveStatus.NOT_CONVERGED,
    "Infeasible_Problem_Detected": SolveStatus.INFEASIBLE,
    "Maximum_WallTime_Exceeded": SolveStatus.TIME_LIMIT,
    "Maximum_CpuTime_Exceeded": SolveStatus.TIME_LIMIT,
    "User_Requested_Stop": SolveStatus.STOPPED,
    "Invalid_Number_Detected": SolveStatus.ERROR,
}


#: The likely cause named whenever a solve meets NaN or Inf.
IMPLAUSIBLE_INPUT = "the input is probably implausible (units, muscle parameters)"


def status_from_ipopt(return_status: str) -> SolveStatus:
    """The result status for one of IPOPT's return statuses."""
    return IPOPT_STATUS.get(return_status, SolveStatus.ERROR)


#: IPOPT's status when an allocation failed (MUMPS's workspace, mostly): its iterate and counters are not results.
OUT_OF_MEMORY = "Insufficient_Memory"


def describe(status: SolveStatus, ipopt_status: str, iterations: int) -> str:
    """One sentence a person understands about how the solve ended."""
    if ipopt_status == OUT_OF_MEMORY:
        return ("IPOPT ran out of memory (its linear solver's workspace) after {} iterations: the job's memory limit "
                "(MRS_MAX_JOB_MEMORY) or the machine's is too small for this problem; fewer mesh intervals or "
                "frames need less").format(iterations)
    if status is SolveStatus.CONVERGED:
        return f"converged in {iterations} iterations"
    if status is SolveStatus.TIME_LIMIT:
        return f"stopped by the time limit after {iterations} iterations"
    if status is SolveStatus.STOPPED:
        return f"stopped on request after {iterations} iterations"
    if status is SolveStatus.INFEASIBLE:
        return (f"the constraints could not be satisfied (IPOPT: {ipopt_status}, {iterations} iterations); "
                "check that the muscles can produce the torques (reserves, bounds, fiber lengths)")
    if status is SolveStatus.ERROR:
        return f"the solver failed (IPOPT: {ipopt_status}) after {iterations} iterations"
    return f"did not converge (IPOPT: {ipopt_status}) after {iterations} iterations"


@dataclass(frozen=True)
class IpoptOutcome:
    """What IPOPT returned: the last iterate, the objective as passed in, status and timings."""

    x: np.ndarray
    f: float
    status: SolveStatus
    ipopt_status: str
    iterations: int
    solve_seconds: float
    build_seconds: float
    message: str

    @property
    def success(self) -> bool:
        return self.status is SolveStatus.CONVERGED


def ipopt_options(settings: SolverOptions, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """IPOPT options from the method settings (tolerance, iterations, wall time, linear solver)."""
    tol = float(settings.tolerance)
    opts: dict[str, Any] = {
        "tol": tol,
        "dual_inf_tol": max(tol, 1e-12) * 1e2,
        "constr_viol_tol": max(tol, 1e-12) * 1e-2,
        "compl_inf_tol": max(tol, 1e-12) * 1e2,
        "acceptable_iter": 0,  # never stop at "acceptable": report what was asked for
        "max_iter": int(settings.max_iterations),
        "linear_solver": settings.linear_solver,
        "print_level": 0,
        "sb": "yes",
        "mu_strategy": "adaptive",
        "nlp_scaling_method": "gradient-based",
        # MUMPS' default 1000% over-allocates (and zeroes) memory every factorization; 5% ran out when late
        # iterations delayed more pivots, and each time a factorization failed and was repeated with 10%
        "mumps_mem_percent": 10,
        # no maximum-weight matching before the ordering: the dynamic NLPs' KKT systems do not need it
        "mumps_permuting_scaling": 0,
        # no scaling of the KKT matrix either: MUMPS would compute one at every factorization, and the NLP's
        # gradient-based scaling already leaves the matrix balanced enough for the same pivots' quality
        "mumps_scaling": 0,
    }
    if settings.max_wall_time is not None:
        opts["max_wall_time"] = float(settings.max_wall_time)
    opts.update(extra or {})
    return opts


def solve_nlp(x: ca.SX | ca.MX, f: ca.SX | ca.MX, g: ca.SX | ca.MX, x0: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
              lbg: np.ndarray, ubg: np.ndarray, settings: SolverOptions,
              on_iteration: ProgressCallback | None = None, objective_scale: float = 1.0,
              ipopt_extra: Mapping[str, Any] | None = None, name: str = "nlp",
              nlpsol_extra: Mapping[str, Any] | None = None) -> IpoptOutcome:
    """Build the solver for min f(x) s.t. lbg <= g(x) <= ubg, lbx <= x <= ubx and run it once.

    ``objective_scale`` converts ``f`` to the physical objective (physical = f * scale) for the
    progress callback; ``IpoptOutcome.f`` stays in ``f``'s units. ``nlpsol_extra`` adds CasADi
    nlpsol options (the dynamic methods pass their own ``grad_f``, ``jac_g`` and ``hess_lag``).
    """
    started = time.perf_counter()
    options: dict[str, Any] = {"ipopt": ipopt_options(settings, ipopt_extra), "print_time": False,
                               "error_on_fail": False, **(nlpsol_extra or {})}
    if on_iteration is not None:
        step = callback_step(on_iteration, x.numel())
        options["iteration_callback"] = IterationCallback(g.numel(), lbg, ubg, on_iteration, objective_scale, step)
        if step > 1:
            options["iteration_callback_step"] = step
    solver = ca.nlpsol(name, "ipopt", {"x": x, "f": f, "g": g}, options)
    build_seconds = time.perf_counter() - started
    started = time.perf_counter()
    with reused_heap():  # MUMPS reuses its workspace instead of faulting in fresh pages at each factorization
        sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    solve_seconds = time.perf_counter() - started
    stats = solver.stats()
    ipopt_status = str(stats.get("return_status", "unknown"))
    x_opt, f_opt = np.asarray(sol["x"]).ravel(), float(sol["f"])
    status, iterations = status_from_ipopt(ipopt_status), int(stats.get("iter_count", 0))
    if not 0 <= iterations <= settings.max_iterations:  # unset when IPOPT failed before counting (out of memory)
        iterations = 0
    message = describe(status, ipopt_status, iterations)
    if ipopt_status != OUT_OF_MEMORY and not (np.all(np.isfinite(x_opt)) and np.isfinite(f_opt)):
        status = SolveStatus.ERROR
        message = (f"the model evaluated to NaN or Inf (IPOPT: {ipopt_status}, {iterations} iterations); "
                   f"{IMPLAUSIBLE_INPUT}")
    return IpoptOutcome(x=x_opt, f=f_opt, status=status, ipopt_status=ipopt_status, iterations=iterations,
                        solve_seconds=solve_seconds, build_seconds=build_seconds, message=message)
