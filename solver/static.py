"""Static optimization: per frame, min sum a^2 + reserve penalty s.t. muscles + reserves = ID torques.

Rigid tendon at slack length: fiber length from lMT - lTs, fiber velocity from dlMT/dt (spline).
Tendon force is affine in activation, F = a * F_active + F_passive, so each frame is a small
convex QP; all frames go to IPOPT as one block-diagonal NLP. Also the default initial guess of
the dynamic formulations.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from . import muscle as mm
from .inputs import SampledInputs, sample_inputs, uniform_mesh
from .ipopt import solve_nlp
from .muscle_set import MuscleSet
from .problem import GaitData
from .progress import ProgressCallback
from .result import Result


@dataclass(frozen=True)
class StaticSolution:
    """Static-optimization activations and reserves at K times ([K, M], [K, D]) plus rigid-tendon states."""

    inputs: SampledInputs
    activations: np.ndarray
    reserves: np.ndarray
    tendon_forces: np.ndarray  # N
    norm_fiber_lengths: np.ndarray
    norm_fiber_velocities: np.ndarray
    objective: float
    status: str
    success: bool
    iterations: int
    solve_seconds: float
    build_seconds: float
    n_variables: int
    n_constraints: int


def trapezoid_weights(times: np.ndarray) -> np.ndarray:
    """Quadrature weights w with sum_k w_k f(t_k) ~ integral of f."""
    h = np.diff(times)
    w = np.zeros_like(times)
    w[:-1] += h / 2
    w[1:] += h / 2
    return w


def rigid_force_components(muscles: MuscleSet, inputs: SampledInputs) -> tuple[np.ndarray, ...]:
    """Active and passive tendon-force parts (F = a F_act + F_pas, [K, M] in N) and normalized lM, vM."""
    lmt = inputs.muscle_tendon_lengths.T
    vmt = inputs.muscle_tendon_velocities.T
    lm, vm, cos_a = mm.rigid_tendon_state(lmt, vmt, muscles.optimal_fiber_length, muscles.tendon_slack_length,
                                          muscles.sin_alpha0, muscles.max_contraction_velocity)
    f_active = muscles.max_isometric_force * mm.active_force_length(lm) * mm.force_velocity(vm) * cos_a
    f_passive = muscles.max_isometric_force * mm.passive_force_length(lm) * cos_a
    return f_active.T, f_passive.T, lm.T, vm.T


def torque_scale(data: GaitData) -> np.ndarray:
    """Per-dof scale of the torque constraint: the peak |torque| (at least 1 N*m)."""
    return np.maximum(np.max(np.abs(data.joint_torques), axis=0), 1.0)


def static_optimization(data: GaitData, times: np.ndarray, settings: dict[str, Any],
                        on_iteration: ProgressCallback | None = None) -> StaticSolution:
    """Solve static optimization at ``times`` (inside the data window).

    Activations are bounded below by ``settings["min_activation"]`` when present (0 otherwise), so
    that a dynamic formulation's guess and pinned a(t0) come from the same feasible set as its own.
    """
    started = time.perf_counter()
    muscles = MuscleSet.from_data(data, settings)
    inputs = sample_inputs(data, times)
    f_active, f_passive, lm, vm = rigid_force_components(muscles, inputs)
    n_times, n_muscles, n_dofs = len(times), muscles.size, data.n_dofs
    scale = torque_scale(data)

    z = ca.SX.sym("z", n_muscles + n_dofs, n_times)  # node-major: [a_k; R_k] per column
    a, reserves = z[:n_muscles, :], z[n_muscles:, :]
    forces = a * ca.DM(f_active.T) + ca.DM(f_passive.T)  # [M, K]
    rows = []
    for k in range(n_times):
        muscle_torque = ca.mtimes(ca.DM(inputs.moment_arms[k]), forces[:, k])
        rows.append((muscle_torque + reserves[:, k] * settings["reserve_scale"]
                     - ca.DM(inputs.joint_torques[k])) / ca.DM(scale))
    g = ca.vertcat(*rows)
    weights = trapezoid_weights(times) if n_times > 1 else np.ones(1)
    mean_h = float(np.mean(np.diff(times))) if n_times > 1 else 1.0
    integrand = ca.sum1(a ** 2) + settings["reserve_weight"] * ca.sum1(reserves ** 2)
    objective = ca.mtimes(integrand, ca.DM(weights))
    f_scaled = objective / mean_h

    lbx = np.vstack([np.full((n_muscles, n_times), float(settings.get("min_activation", 0.0))),
                     np.full((n_dofs, n_times), -np.inf)])
    ubx = np.vstack([np.ones((n_muscles, n_times)), np.full((n_dofs, n_times), np.inf)])
    x0 = np.vstack([np.full((n_muscles, n_times), 0.1), np.zeros((n_dofs, n_times))])
    zero = np.zeros(g.numel())
    outcome = solve_nlp(ca.vec(z), f_scaled, g, x0.ravel(order="F"), lbx.ravel(order="F"),
                        ubx.ravel(order="F"), zero, zero, settings, on_iteration, objective_scale=mean_h,
                        ipopt_extra={"hessian_constant": "yes", "jac_c_constant": "yes", "jac_d_constant": "yes"})
    solution = outcome.x.reshape((n_muscles + n_dofs, n_times), order="F")
    act, res = solution[:n_muscles].T, solution[n_muscles:].T * settings["reserve_scale"]
    return StaticSolution(
        inputs=inputs,
        activations=act,
        reserves=res,
        tendon_forces=act * f_active + f_passive,
        norm_fiber_lengths=lm,
        norm_fiber_velocities=vm,
        objective=outcome.f * mean_h,
        status=outcome.status,
        success=outcome.success,
        iterations=outcome.iterations,
        solve_seconds=outcome.solve_seconds,
        build_seconds=time.perf_counter() - started - outcome.solve_seconds,
        n_variables=int(z.numel()),
        n_constraints=int(g.numel()),
    )


def solve_static(data: GaitData, settings: dict[str, Any], on_iteration: ProgressCallback | None = None) -> Result:
    """The ``static`` method: at the data frames, or at mesh points when ``mesh_intervals`` is set."""
    started = time.perf_counter()
    intervals = settings.get("mesh_intervals")
    times = data.time if intervals is None else uniform_mesh(data, intervals)
    sol = static_optimization(data, times, settings, on_iteration)
    muscles = MuscleSet.from_data(data, settings)
    muscle_torques = np.einsum("kdm,km->kd", sol.inputs.moment_arms, sol.tendon_forces)
    torque_error = muscle_torques + sol.reserves - sol.inputs.joint_torques
    stats = {
        "iterations": sol.iterations,
        "solve_seconds": sol.solve_seconds,
        "total_seconds": time.perf_counter() - started,
        "n_variables": sol.n_variables,
        "n_constraints": sol.n_constraints,
        "max_torque_error": float(np.max(np.abs(torque_error))),
    }
    return Result(
        formulation="static",
        converged=sol.success,
        solver_status=sol.status,
        objective=sol.objective,
        objective_unit="s",
        time=times,
        dofs=list(data.dofs),
        muscles=list(data.muscle_names),
        excitations=sol.activations,
        activations=sol.activations,
        tendon_forces=sol.tendon_forces,
        fiber_lengths=sol.norm_fiber_lengths * muscles.optimal_fiber_length.T,
        fiber_velocities=sol.norm_fiber_velocities * (muscles.max_contraction_velocity
                                                       * muscles.optimal_fiber_length).T,
        reserve_torques=sol.reserves,
        muscle_torques=muscle_torques,
        stats=stats,
        settings={**settings, "tendon": "rigid"},
    )
