"""Static optimization: per frame, min sum a^2 + reserve penalty s.t. muscles + reserves = ID torques.

Rigid tendon at slack length: fiber length from lMT - lTs, fiber velocity from dlMT/dt (spline).
Tendon force is affine in activation, F = a * F_active + F_passive, so each frame is a small
convex QP; all frames go to IPOPT as one block-diagonal NLP. Also the default initial guess of
the dynamic formulations.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy import sparse

from ..model import muscle as mm
from ..model.muscle_set import MuscleSet
from ..model.problem import GaitData
from ..model.settings import RedundancyOptions, StaticSettings
from ..numerics.casadi_arrays import diagonal_dm, sparse_dm
from ..numerics.collocation import trapezoid_weights
from ..numerics.frame_qp import solve_frame_qps
from ..numerics.ipopt import IMPLAUSIBLE_INPUT, IpoptOutcome, solve_nlp
from ..numerics.progress import ProgressCallback
from ..numerics.quadratic import quadratic_derivatives
from ..numerics.splines import SampledInputs, sample_inputs, torque_scale, uniform_mesh
from ..result import Result, SolveStats, SolveStatus
from .tracking import Tracking, fits, tracking_at


@dataclass(frozen=True)
class StaticSolution:
    """Static-optimization activations and reserves at K times ([K, M], [K, D]) plus rigid-tendon states."""

    inputs: SampledInputs
    activations: np.ndarray
    reserves: np.ndarray
    tendon_forces: np.ndarray  # N
    passive_forces: np.ndarray  # N, along the tendon
    norm_fiber_lengths: np.ndarray
    norm_fiber_velocities: np.ndarray
    objective: float
    status: SolveStatus
    ipopt_status: str
    message: str
    iterations: int
    solve_seconds: float
    build_seconds: float
    n_variables: int
    n_constraints: int
    #: The EMG scale factors of the tracked muscles, when EMG entered the solve (see :class:`Tracking`).
    emg_scales: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tracking: Tracking = field(default_factory=Tracking)


def rigid_force_components(muscles: MuscleSet, inputs: SampledInputs) -> tuple[np.ndarray, ...]:
    """Active and passive tendon-force parts (F = a F_act + F_pas, [K, M] in N) and normalized lM, vM."""
    lmt = inputs.muscle_tendon_lengths.T
    vmt = inputs.muscle_tendon_velocities.T
    lm, vm, cos_a = mm.rigid_tendon_state(lmt, vmt, muscles.optimal_fiber_length, muscles.tendon_slack_length,
                                          muscles.sin_alpha0, muscles.max_contraction_velocity)
    f_active = muscles.max_isometric_force * mm.active_force_length(lm) * mm.force_velocity(vm) * cos_a
    f_passive = muscles.max_isometric_force * muscles.passive_scale * mm.passive_force_length(lm) * cos_a
    return f_active.T, f_passive.T, lm.T, vm.T


def passive_share(passive_forces: np.ndarray, tendon_forces: np.ndarray) -> list[float]:
    """Per muscle, the passive part of its force over the window: sum |F_passive| / sum |F_tendon| ([K, M] in)."""
    total = np.sum(np.abs(tendon_forces), axis=0)
    return (np.sum(np.abs(passive_forces), axis=0) / np.maximum(total, 1e-12)).tolist()


def frame_torque_balance(inputs: SampledInputs, f_active: np.ndarray, f_passive: np.ndarray,
                         scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each frame's scaled torque balance A_k a_k + (s_R / scale) R_k = b_k: A [K, D, M] and b [K, D].

    A_kdm = r_kdm F_act,km / scale_d and b_kd = (tau_kd - sum_m r_kdm F_pas,km) / scale_d.
    """
    arms = inputs.moment_arms * f_active[:, None, :] / scale[None, :, None]
    rhs = (inputs.joint_torques - np.einsum("kdm,km->kd", inputs.moment_arms, f_passive)) / scale[None, :]
    return arms, rhs


def torque_balance_matrix(inputs: SampledInputs, f_active: np.ndarray, f_passive: np.ndarray, scale: np.ndarray,
                          reserve_scale: float) -> tuple[sparse.csc_matrix, np.ndarray]:
    """The frames' torque balances as one A z = b for the node-major z = [a_k; R_k]_k, a row per (frame, dof).

    Moment arms that are zero stay out of the sparsity pattern.
    """
    n_times, n_dofs, n_muscles = inputs.moment_arms.shape
    arms, rhs = frame_torque_balance(inputs, f_active, f_passive, scale)
    per_point = n_muscles + n_dofs
    k, d, m = np.nonzero(inputs.moment_arms)
    rows = np.concatenate([k * n_dofs + d, np.arange(n_times * n_dofs)])
    kk, dd = np.divmod(np.arange(n_times * n_dofs), n_dofs)
    cols = np.concatenate([k * per_point + m, kk * per_point + n_muscles + dd])
    values = np.concatenate([arms[k, d, m], np.full(n_times * n_dofs, reserve_scale) / scale[dd]])
    matrix = sparse.csc_matrix((values, (rows, cols)), shape=(n_times * n_dofs, n_times * per_point))
    return matrix, rhs.ravel()


def static_optimization(data: GaitData, times: np.ndarray, settings: RedundancyOptions,
                        on_iteration: ProgressCallback | None = None, min_activation: float = 0.0) -> StaticSolution:
    """Solve static optimization at ``times`` (inside the data window), activations in [min_activation, 1].

    :class:`StaticSettings` (the ``static`` method) solve all frames as one NLP with IPOPT (progress,
    time limit); any other settings (a dynamic method's guess, with its own ``min_activation`` so that
    the guess and the pinned a(t0) lie in its feasible set) solve each frame's QP exactly by dual
    Newton (:mod:`solver.numerics.frame_qp`).
    """
    started = time.perf_counter()
    muscles = MuscleSet.from_data(data, settings.tendon_stiffness, settings.passive_fiber_forces)
    inputs = sample_inputs(data, times)
    f_active, f_passive, lm, vm = rigid_force_components(muscles, inputs)
    scale = torque_scale(data)
    tracking, scales = Tracking(), np.zeros(0)
    if isinstance(settings, StaticSettings):
        tracking = tracking_at(data, settings, times)
        act, reserves, scales, outcome = _solve_stacked_nlp(inputs, f_active, f_passive, scale, settings,
                                                            on_iteration, min_activation, tracking)
    else:
        act, reserves, outcome = _solve_frames(inputs, f_active, f_passive, scale, settings, min_activation)
    weights = trapezoid_weights(times)
    objective = float(np.dot(weights, np.sum(act ** 2, axis=1)
                             + settings.reserve_weight * np.sum(reserves ** 2, axis=1)))
    return StaticSolution(
        inputs=inputs,
        activations=act,
        reserves=reserves * settings.reserve_scale,
        tendon_forces=act * f_active + f_passive,
        passive_forces=f_passive,
        norm_fiber_lengths=lm,
        norm_fiber_velocities=vm,
        objective=objective,
        status=outcome.status,
        ipopt_status=outcome.ipopt_status,
        message=outcome.message,
        iterations=outcome.iterations,
        solve_seconds=outcome.solve_seconds,
        build_seconds=time.perf_counter() - started - outcome.solve_seconds,
        n_variables=act.size + reserves.size + scales.size,
        n_constraints=reserves.size,
        emg_scales=scales,
        tracking=tracking,
    )


def _solve_stacked_nlp(inputs: SampledInputs, f_active: np.ndarray, f_passive: np.ndarray, scale: np.ndarray,
                       settings: StaticSettings, on_iteration: ProgressCallback | None, min_activation: float,
                       tracking: Tracking) -> tuple[np.ndarray, np.ndarray, np.ndarray, IpoptOutcome]:
    """All frames as one NLP for IPOPT: ([K, M] activations, [K, D] scaled reserves, EMG scales, outcome).

    Block-diagonal in the frames, unless EMG enters the solve: its scale factors are shared by all frames.
    """
    times = inputs.time
    n_times, n_dofs, n_muscles = inputs.moment_arms.shape
    rows_per_point, n_scales = n_muscles + n_dofs, tracking.n_scales
    z = ca.SX.sym("z", rows_per_point * n_times)  # node-major: [a_k (M); R_k (D)] for k = 0..K-1
    scales = ca.SX.sym("s", n_scales)
    matrix, rhs = torque_balance_matrix(inputs, f_active, f_passive, scale, settings.reserve_scale)
    balance = sparse_dm(matrix)
    g = ca.mtimes(balance, z) - ca.DM(rhs)
    weights = trapezoid_weights(times)
    mean_h = float(np.mean(np.diff(times))) if n_times > 1 else 1.0
    per_variable = np.vstack([np.ones((n_muscles, 1)), np.full((n_dofs, 1), settings.reserve_weight)])
    cost_weights = (per_variable * weights[None, :]).ravel(order="F") / mean_h
    f_scaled = ca.dot(ca.DM(cost_weights), z ** 2)
    lbg, ubg = np.zeros(g.numel()), np.zeros(g.numel())
    if n_scales:
        activations = ca.reshape(z, rows_per_point, n_times)[tracking.emg_muscles.tolist(), :]
        difference = (activations - ca.repmat(scales, 1, n_times) * ca.DM(tracking.emg.T)) * ca.DM(tracking.emg_mask.T)
        if tracking.emg_weight > 0:
            root = ca.repmat(ca.DM(np.sqrt(weights / mean_h)).T, difference.size1(), 1)
            f_scaled += tracking.emg_weight * ca.sumsqr(difference * root)
        if tracking.emg_band is not None:
            g = ca.vertcat(g, ca.vec(difference))
            band = np.full(difference.numel(), tracking.emg_band)
            lbg, ubg = np.concatenate([lbg, -band]), np.concatenate([ubg, band])

    lbx = np.vstack([np.full((n_muscles, n_times), float(min_activation)),
                     np.full((n_dofs, n_times), -np.inf)])
    ubx = np.vstack([np.ones((n_muscles, n_times)), np.full((n_dofs, n_times), np.inf)])
    x0 = np.vstack([np.full((n_muscles, n_times), 0.1), np.zeros((n_dofs, n_times))])
    s0 = np.full(n_scales, np.clip(1.0, settings.emg_scale_min, settings.emg_scale_max))
    x = ca.vertcat(z, scales)
    # a QP: its constant derivatives given, so that nlpsol differentiates nothing
    if n_scales:
        jacobian, hessian = tracking_qp_matrices(matrix, cost_weights, tracking, rows_per_point, weights / mean_h)
        hessian = sparse_dm(hessian)
        derivatives = quadratic_derivatives(x, f_scaled, g, sparse_dm(jacobian), hessian, ca.mtimes(hessian, x))
    else:
        hessian = diagonal_dm(2 * cost_weights)
        derivatives = quadratic_derivatives(x, f_scaled, g, balance, hessian, ca.mtimes(hessian, z))
    outcome = solve_nlp(x, f_scaled, g, np.concatenate([x0.ravel(order="F"), s0]),
                        np.concatenate([lbx.ravel(order="F"), np.full(n_scales, settings.emg_scale_min)]),
                        np.concatenate([ubx.ravel(order="F"), np.full(n_scales, settings.emg_scale_max)]),
                        lbg, ubg, settings, on_iteration, objective_scale=mean_h,
                        ipopt_extra=_qp_options(feasible=tracking.emg_band is None or not n_scales),
                        nlpsol_extra=derivatives)
    solution = outcome.x[:z.numel()].reshape((rows_per_point, n_times), order="F")
    return solution[:n_muscles].T, solution[n_muscles:].T, outcome.x[z.numel():], outcome


def tracking_qp_matrices(balance: sparse.csc_matrix, cost_weights: np.ndarray, tracking: Tracking,
                         rows_per_point: int, time_weights: np.ndarray) -> tuple[sparse.csc_matrix, sparse.csc_matrix]:
    """The constant Jacobian of the constraints and Hessian of the objective of the stacked frames with EMG in the
    solve, for x = [z; s] (z node-major, s the E scale factors).

    The tracking term is ``emg_weight * sum_jk time_weights_k * d_jk^2`` with ``d_jk = (a_{m_j,k} - s_j e_kj) mask_kj``;
    an EMG band adds the rows ``d`` (in the order of ``vec(d)``, j fastest) to the torque balances. Both are linear
    in x, so the objective is ``x' H x / 2`` exactly and its gradient ``H x``."""
    n_times, n_emg = tracking.emg.shape
    n_z = balance.shape[1]
    n_x = n_z + n_emg
    a_index = np.arange(n_times)[:, None] * rows_per_point + tracking.emg_muscles[None, :]  # [K, E] into x
    s_index = np.broadcast_to(n_z + np.arange(n_emg), (n_times, n_emg))
    emg, mask = tracking.emg, tracking.emg_mask
    rows, cols, values = [np.arange(n_z)], [np.arange(n_z)], [2 * cost_weights]
    if tracking.emg_weight > 0:
        c = 2 * tracking.emg_weight * time_weights[:, None] * mask ** 2  # [K, E], d2/da2 of the term
        rows += [a_index.ravel(), a_index.ravel(), s_index.ravel(), s_index[0]]
        cols += [a_index.ravel(), s_index.ravel(), a_index.ravel(), s_index[0]]
        values += [c.ravel(), (-c * emg).ravel(), (-c * emg).ravel(), (c * emg ** 2).sum(axis=0)]
    hessian = sparse.csc_matrix((np.concatenate(values), (np.concatenate(rows), np.concatenate(cols))),
                                shape=(n_x, n_x))  # duplicates summed
    jacobian = sparse.hstack([balance, sparse.csc_matrix((balance.shape[0], n_emg))])
    if tracking.emg_band is not None:
        band_rows = (np.arange(n_times)[:, None] * n_emg + np.arange(n_emg)[None, :]).ravel()  # vec(d): j fastest
        band = sparse.csc_matrix((np.concatenate([mask.ravel(), (-emg * mask).ravel()]),
                                  (np.concatenate([band_rows, band_rows]),
                                   np.concatenate([a_index.ravel(), s_index.ravel()]))),
                                 shape=(n_times * n_emg, n_x))
        jacobian = sparse.vstack([jacobian, band])
    hessian.eliminate_zeros()
    jacobian = sparse.csc_matrix(jacobian)
    jacobian.eliminate_zeros()
    return jacobian, hessian


def _qp_options(feasible: bool) -> dict[str, str]:
    """IPOPT's options for the stacked frames, a convex QP: constant derivatives and, when it is always feasible
    (the reserves are free; no EMG band), Mehrotra's predictor-corrector, which IPOPT's documentation says usually
    works very well for convex QPs. It has no line search, so an EMG band, which can make the QP infeasible, keeps
    the line search."""
    options = {"hessian_constant": "yes", "jac_c_constant": "yes", "jac_d_constant": "yes"}
    return {**options, "mehrotra_algorithm": "yes"} if feasible else options


def _solve_frames(inputs: SampledInputs, f_active: np.ndarray, f_passive: np.ndarray, scale: np.ndarray,
                  settings: RedundancyOptions, min_activation: float) -> tuple[np.ndarray, np.ndarray, IpoptOutcome]:
    """Each frame's QP exactly (dual Newton), with an outcome in the stacked NLP's terms."""
    started = time.perf_counter()
    arms, rhs = frame_torque_balance(inputs, f_active, f_passive, scale)
    solution = solve_frame_qps(arms, settings.reserve_scale / scale, rhs, settings.reserve_weight, min_activation)
    if solution.converged:
        status, word = SolveStatus.CONVERGED, "Solve_Succeeded"
        message = f"converged in {solution.iterations} iterations"
    elif np.isfinite(solution.max_residual):
        status, word = SolveStatus.NOT_CONVERGED, "Maximum_Iterations_Exceeded"
        message = f"the frame QPs did not converge (torque residual {solution.max_residual:.1e})"
    else:
        status, word = SolveStatus.ERROR, "Invalid_Number_Detected"
        message = f"the model evaluated to NaN or Inf; {IMPLAUSIBLE_INPUT}"
    outcome = IpoptOutcome(x=np.empty(0), f=float("nan"), status=status, ipopt_status=word,
                           iterations=solution.iterations, solve_seconds=time.perf_counter() - started,
                           build_seconds=0.0, message=message)
    return solution.activations, solution.reserves, outcome


def solve_static(data: GaitData, settings: StaticSettings, on_iteration: ProgressCallback | None = None) -> Result:
    """The ``static`` method: at the data frames, or at mesh points when ``mesh_intervals`` is set."""
    started = time.perf_counter()
    intervals = settings.mesh_intervals
    times = data.time if intervals is None else uniform_mesh(data, intervals)
    sol = static_optimization(data, times, settings, on_iteration)
    return static_result(data, sol, settings, started)


def static_result(data: GaitData, sol: StaticSolution, settings: RedundancyOptions, started: float) -> Result:
    """A static solution as a result (the ``static`` method's, or a dynamic method's static reference)."""
    muscles = MuscleSet.from_data(data, settings.tendon_stiffness, settings.passive_fiber_forces)
    muscle_torques = np.einsum("kdm,km->kd", sol.inputs.moment_arms, sol.tendon_forces)
    torque_error = muscle_torques + sol.reserves - sol.inputs.joint_torques
    stats = SolveStats(iterations=sol.iterations, solve_seconds=sol.solve_seconds,
                       total_seconds=time.perf_counter() - started, n_variables=sol.n_variables,
                       n_constraints=sol.n_constraints, max_torque_error=float(np.max(np.abs(torque_error))),
                       extra={"passive_share": passive_share(sol.passive_forces, sol.tendon_forces)})
    return Result(
        method="static",
        status=sol.status,
        solver_status=sol.ipopt_status,
        message=sol.message,
        passive_forces=sol.passive_forces,
        objective=sol.objective,
        objective_unit="s",
        time=sol.inputs.time,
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
        settings={**settings.to_dict(), "tendon": "rigid"},
        extra=_measurement_fits(data, sol, settings, muscles),
    )


def _measurement_fits(data: GaitData, sol: StaticSolution, settings: RedundancyOptions,
                      muscles: MuscleSet) -> dict:
    """The result's EMG and ultrasound keys (static: excitations are the activations, fibers rigid)."""
    if not isinstance(settings, StaticSettings):
        return {}
    estimated = None
    if sol.tracking.n_scales:
        estimated = dict(zip([data.muscle_names[m] for m in sol.tracking.emg_muscles], map(float, sol.emg_scales)))
    return fits(data, settings, sol.inputs.time, sol.activations,
                sol.norm_fiber_lengths * muscles.optimal_fiber_length.T, estimated)
