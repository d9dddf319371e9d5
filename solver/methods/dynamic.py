"""Direct-collocation dynamic optimization of the muscle redundancy problem (De Groote et al. 2016).

min  integral of sum_m e_m^2 + w sum_d (R_d / s_R)^2 + w_v sum_m vM~_m^2 dt (w_v: compliant tendons only)
s.t. da/dt = activation dynamics(e, a), contraction dynamics of the chosen formulation,
     sum_m r_dm F_T,m + R_d = tau_d at every point, Hill equilibrium (implicit formulations),
     a(t0) = static-optimization activation at t0 (``initial_activation: static``, the default).

Decision vector layout (opty-style, fixed here and decoded only by :class:`Layout`): one column per
collocation point, stacked column after column, each column holding
``[a (M); s (M, compliant only); e (M); v (M, implicit compliant only); R / s_R (D)]``.
The NLP is built as one CasADi SX graph from vectorized [M, K] expressions, so building is cheap
and the graph grows linearly with points and muscles; derivatives are exact (CasADi AD).
The cost is divided by the mean interval so its gradient is O(1) whatever the mesh.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..model import muscle as mm
from ..model.formulations import Formulation, TiledMuscles
from ..model.muscle_set import MuscleSet
from ..model.options import specs
from ..model.problem import GaitData
from ..model.settings import STATIC, DynamicSettings, StaticSettings, settings_for
from ..numerics.collocation import Transcription, defect_rows
from ..numerics.derivatives import NlpDerivatives, Segment, nlp_derivatives
from ..numerics.ipopt import IpoptOutcome, solve_nlp
from ..numerics.progress import ProgressCallback
from ..numerics.splines import SampledInputs, sample_inputs, torque_scale, uniform_mesh
from ..result import Result, SolveStats
from .static import StaticSolution, passive_share, static_optimization, static_result
from .tracking import Tracking, fits, initial_scales, tracking_at


@dataclass(frozen=True)
class Layout:
    """Row ranges of each variable block inside one column of the decision matrix."""

    n_muscles: int
    n_dofs: int
    has_state: bool
    has_extra_control: bool

    @property
    def blocks(self) -> dict[str, slice]:
        m, sizes = self.n_muscles, [("a", self.n_muscles)]
        if self.has_state:
            sizes.append(("s", m))
        sizes.append(("e", m))
        if self.has_extra_control:
            sizes.append(("v", m))
        sizes.append(("r", self.n_dofs))
        out, start = {}, 0
        for name, size in sizes:
            out[name] = slice(start, start + size)
            start += size
        return out

    @property
    def rows(self) -> int:
        return max(s.stop for s in self.blocks.values())

    def split(self, matrix: Any) -> dict[str, Any]:
        """The blocks of a [rows, K] decision matrix (SX or NumPy)."""
        return {name: matrix[rows, :] for name, rows in self.blocks.items()}

    def assemble(self, blocks: dict[str, np.ndarray], n_points: int) -> np.ndarray:
        """A [rows, K] NumPy matrix from per-block [size, K] arrays."""
        out = np.zeros((self.rows, n_points))
        for name, rows in self.blocks.items():
            out[rows, :] = blocks[name]
        return out


@dataclass
class DynamicProblem:
    """The transcribed NLP and what is needed to decode its solution."""

    data: GaitData
    formulation: Formulation
    transcription: Transcription
    inputs: SampledInputs
    muscles: MuscleSet
    layout: Layout
    settings: DynamicSettings
    tracking: Tracking
    x: ca.MX  # [vec(Z); q]: the decision matrix column after column, then the EMG scale factors
    objective: ca.MX  # the physical objective (integral)
    constraints: ca.MX
    lbg: np.ndarray
    ubg: np.ndarray
    outputs: ca.Function  # x -> (norm tendon force, norm fiber length, norm fiber velocity), each [M, K]
    objective_scale: float
    derivatives: NlpDerivatives  # per-point exact derivatives handed to IPOPT

    @property
    def n_points(self) -> int:
        return len(self.inputs.time)

    @property
    def n_z(self) -> int:
        """The decision matrix's entries (x without the globals)."""
        return self.layout.rows * self.n_points


def _moment_arm_pattern(data: GaitData) -> tuple[np.ndarray, np.ndarray]:
    """(dof, muscle) index pairs of the moment arms that are nonzero in some frame."""
    dofs, muscles = np.nonzero(data.crossing_pattern())
    return dofs, muscles


def _point_function(formulation: Formulation, muscles: MuscleSet, layout: Layout, settings: DynamicSettings,
                    pattern: tuple[np.ndarray, np.ndarray], scale: np.ndarray, tracking: Tracking) -> ca.Function:
    """Everything evaluated at one collocation point, as one SX function (mapped over the mesh).

    Inputs: the point's decision column w, its data p = [lMT (M); vMT (M); nonzero r (P); tau (D);
    tracking columns (see :class:`Tracking`)] and the globals q = [EMG scale factors].
    Outputs: state rates, equality path constraints (scaled torque balance; Hill equilibrium if
    implicit), inequality path constraints (-1 <= vM~ <= 1 where vM~ is not a bounded control, then the
    EMG band), the cost integrand, and the normalized tendon force, fiber length and fiber velocity.
    Only the nonzero moment arms enter, so the constraint Jacobian keeps the anatomy's sparsity.
    """
    m, d, n_pairs = muscles.size, layout.n_dofs, len(pattern[0])
    w = ca.SX.sym("w", layout.rows)
    n_base = 2 * m + n_pairs + d
    p = ca.SX.sym("p", n_base + tracking.n_data)
    q = ca.SX.sym("q", tracking.n_scales)
    v = layout.split(w)
    lmt, vmt, arms, tau = p[:m], p[m:2 * m], p[2 * m:2 * m + n_pairs], p[2 * m + n_pairs:n_base]
    tiled = TiledMuscles.tile(muscles, 1, ca.DM)
    contraction = formulation.contraction(v["a"], v.get("s"), v.get("v"), lmt, vmt, tiled)
    adot = mm.activation_derivative(v["e"], v["a"], settings.activation_time_constant,
                                    settings.deactivation_time_constant, settings.activation_smoothing)
    rates = [adot] + ([contraction.sdot] if formulation.has_state else [])
    force = contraction.norm_tendon_force * ca.DM(muscles.max_isometric_force)
    torque = [0] * d
    for j, (dof, mus) in enumerate(zip(*pattern)):
        torque[dof] = torque[dof] + arms[j] * force[mus]
    torque_balance = (ca.vertcat(*torque) + v["r"] * settings.reserve_scale - tau) / ca.DM(scale)
    path = [torque_balance] + ([contraction.residual] if contraction.residual is not None else [])
    inequalities = [contraction.norm_fiber_velocity] if formulation.velocity_path_constraint else []
    integrand = ca.sumsqr(v["e"]) + settings.reserve_weight * ca.sumsqr(v["r"])
    if formulation.has_state:  # with a rigid tendon vM~ follows the data: the penalty would be a constant
        integrand = integrand + settings.fiber_velocity_weight * ca.sumsqr(contraction.norm_fiber_velocity)
    emg_cost, emg_band, us_cost = _tracking_terms(tracking, v["e"], contraction.norm_fiber_length, p[n_base:], q)
    integrand = integrand + emg_cost + us_cost
    inequalities += emg_band
    return ca.Function("point", [w, p, q], [ca.vertcat(*rates), ca.vertcat(*path), ca.vertcat(*inequalities),
                                             integrand, contraction.norm_tendon_force, contraction.norm_fiber_length,
                                             contraction.norm_fiber_velocity],
                       ["w", "p", "q"], ["rates", "path", "inequalities", "integrand", "force", "length", "velocity"])


def _tracking_terms(tracking: Tracking, e: ca.SX, norm_length: ca.SX, columns: ca.SX, scales: ca.SX
                    ) -> tuple[ca.SX, list[ca.SX], ca.SX]:
    """The EMG cost, the EMG band rows and the ultrasound cost at one point (see :mod:`solver.methods.tracking`)."""
    n_e, n_u = len(tracking.emg_muscles), len(tracking.us_muscles)
    emg, emg_mask = columns[:n_e], columns[n_e:2 * n_e]
    us, us_mask = columns[2 * n_e:2 * n_e + n_u], columns[2 * n_e + n_u:]
    emg_cost, band, us_cost = ca.SX(0), [], ca.SX(0)
    if tracking.scales_enter:
        difference = (e[tracking.emg_muscles.tolist()] - scales * emg) * emg_mask
        if tracking.emg_weight > 0:
            emg_cost = tracking.emg_weight * ca.sumsqr(difference)
        if tracking.emg_band is not None:
            band = [difference]
    if n_u and tracking.us_weight > 0:
        us_cost = tracking.us_weight * ca.sumsqr((norm_length[tracking.us_muscles.tolist()] - us) * us_mask)
    return emg_cost, band, us_cost


def _subset(point: ca.Function, outputs: list[str]) -> ca.Function:
    """The point function restricted to some outputs; the SX graph keeps only what they need."""
    w, p, q = (ca.SX.sym(name, point.size1_in(i)) for i, name in enumerate(("w", "p", "q")))
    values = point.call({"w": w, "p": p, "q": q})
    return ca.Function(f"point_{'_'.join(outputs)}", [w, p, q], [values[name] for name in outputs],
                       ["w", "p", "q"], outputs)


def point_data(inputs: SampledInputs, pattern: tuple[np.ndarray, np.ndarray], tracking: Tracking) -> np.ndarray:
    """The p columns of the point function: [lMT; vMT; nonzero r; tau; tracking columns] per point ([rows, K])."""
    arms = inputs.moment_arms[:, pattern[0], pattern[1]]  # [K, P]
    base = np.hstack([inputs.muscle_tendon_lengths, inputs.muscle_tendon_velocities, arms, inputs.joint_torques]).T
    return np.vstack([base, tracking.columns()]) if tracking.n_data else base


def build_problem(data: GaitData, settings: DynamicSettings) -> DynamicProblem:
    """Transcribe the optimal control problem of the settings' formulation."""
    formulation = settings.formulation
    transcription = settings.scheme(uniform_mesh(data, settings.mesh_intervals))
    points = transcription.points()
    n_points = len(points)
    inputs = sample_inputs(data, points)
    muscles = MuscleSet.from_data(data, settings.tendon_stiffness, settings.passive_fiber_forces)
    layout = Layout(muscles.size, data.n_dofs, formulation.has_state,
                    formulation.has_state and formulation.implicit)
    pattern = _moment_arm_pattern(data)
    tracking = tracking_at(data, settings, points)
    point = _point_function(formulation, muscles, layout, settings, pattern, torque_scale(data), tracking)

    n_globals = tracking.n_scales
    x = ca.MX.sym("x", layout.rows * n_points + n_globals)
    z = ca.reshape(x[:layout.rows * n_points], layout.rows, n_points)
    q = x[layout.rows * n_points:]
    columns = point_data(inputs, pattern, tracking)
    data_columns = ca.DM(columns)

    def mapped(outputs: list[str]) -> ca.Function:  # one mapped function per use: IPOPT evaluates f and g apart
        return _subset(point, outputs).map(f"map_{'_'.join(outputs)}", "serial", n_points, [2], [])

    rates, path, inequalities = mapped(["rates", "path", "inequalities"])(z, data_columns, q)
    integrand = mapped(["integrand"])(z, data_columns, q)
    force, length, velocity = mapped(["force", "length", "velocity"])(z, data_columns, q)
    n_states = rates.size1()
    # where t0 is no collocation point (Radau) the excitation there would be free: the first activation
    # polynomial's slope must equal the activation dynamics at t0 (the contraction state's rate at t0
    # is already fixed by the path constraints there), so the start condition covers the activations
    m = muscles.size
    defects = defect_rows(transcription, z[:n_states, :], rates, m)
    constraints = ca.vertcat(defects, ca.vec(path), ca.vec(inequalities))
    n_equalities = defects.numel() + path.numel()
    low, high = _inequality_bounds(formulation, muscles.size, tracking, n_points)
    lbg = np.concatenate([np.zeros(n_equalities), low.ravel(order="F")])
    ubg = np.concatenate([np.zeros(n_equalities), high.ravel(order="F")])
    weights = transcription.quadrature_weights()
    objective = ca.mtimes(integrand, ca.DM(weights))
    outputs = ca.Function("outputs", [x], [force, length, velocity])
    scale = float(np.mean(transcription.h))
    segment = Segment(point, columns, transcription, layout.rows, m, weights)
    derivatives = nlp_derivatives([segment], n_globals, scale)
    return DynamicProblem(data, formulation, transcription, inputs, muscles, layout, settings, tracking, x,
                          objective, constraints, lbg, ubg, outputs, scale, derivatives)


def _inequality_bounds(formulation: Formulation, n_muscles: int, tracking: Tracking, n_points: int
                       ) -> tuple[np.ndarray, np.ndarray]:
    """[rows, K] bounds of the inequality rows: |vM~| <= 1 where it is a path constraint, then the EMG band."""
    low, high = [], []
    if formulation.velocity_path_constraint:
        low.append(np.full((n_muscles, n_points), -1.0))
        high.append(np.full((n_muscles, n_points), 1.0))
    if tracking.scales_enter and tracking.emg_band is not None:
        band = np.full((len(tracking.emg_muscles), n_points), tracking.emg_band)
        low.append(-band)
        high.append(band)
    if not low:
        return np.zeros((0, n_points)), np.zeros((0, n_points))
    return np.vstack(low), np.vstack(high)


def variable_bounds(problem: DynamicProblem, static: StaticSolution) -> tuple[np.ndarray, np.ndarray]:
    """Bounds as [rows, K] matrices; a(t0) is pinned when ``initial_activation`` is ``static``."""
    layout, muscles, n = problem.layout, problem.muscles, problem.n_points
    a_low = problem.settings.min_activation
    lower = {"a": np.full((muscles.size, n), a_low), "e": np.zeros((muscles.size, n)),
             "r": np.full((layout.n_dofs, n), -np.inf)}
    upper = {"a": np.ones((muscles.size, n)), "e": np.ones((muscles.size, n)),
             "r": np.full((layout.n_dofs, n), np.inf)}
    if layout.has_state:
        lower["s"], upper["s"] = problem.formulation.state_bounds(muscles, problem.inputs.muscle_tendon_lengths.T)
    if layout.has_extra_control:
        lo, hi = problem.formulation.control_bounds(muscles)
        lower["v"], upper["v"] = np.repeat(lo[:, None], n, 1), np.repeat(hi[:, None], n, 1)
    if problem.settings.initial_activation == "static":
        a0 = np.clip(static.activations[0], a_low, 1.0)
        lower["a"][:, 0] = upper["a"][:, 0] = a0
    return layout.assemble(lower, n), layout.assemble(upper, n)


def initial_guess(problem: DynamicProblem, static: StaticSolution) -> np.ndarray:
    """The [rows, K] starting point: from static optimization, or constant activity 0.1 (``constant``)."""
    layout, muscles, n = problem.layout, problem.muscles, problem.n_points
    formulation = problem.formulation
    tiled = TiledMuscles.tile(muscles, n)
    a_low = problem.settings.min_activation
    if problem.settings.initial_guess == "static":
        activation = np.clip(static.activations.T, a_low, 1.0)
        blocks = {"a": activation, "e": activation, "r": static.reserves.T / problem.settings.reserve_scale}
        norm_force = static.tendon_forces.T / muscles.max_isometric_force
        if layout.has_state:
            lmt = problem.inputs.muscle_tendon_lengths.T
            lo, hi = formulation.state_bounds(muscles, lmt)
            if formulation.implicit:
                state = formulation.state_from_force(norm_force, lmt, tiled)
            else:  # explicit ones invert the equilibrium for vM: start where it holds at rest, so vM = 0 is finite
                state = formulation.isometric_state(activation, lmt, tiled, lo, hi)
            blocks["s"] = np.clip(state, lo, hi)
        if layout.has_extra_control:
            rate = np.gradient(blocks["s"], problem.inputs.time, axis=1)
            lo, hi = formulation.control_bounds(muscles)
            blocks["v"] = np.clip(formulation.control_from_state_rate(rate, tiled), lo[:, None], hi[:, None])
    else:  # a = e = 0.1, R = 0, contraction state isometric (fiber and tendon balance at zero velocity)
        blocks = {"a": np.full((muscles.size, n), 0.1), "e": np.full((muscles.size, n), 0.1),
                  "r": np.zeros((layout.n_dofs, n))}
        if layout.has_state:
            lo, hi = formulation.state_bounds(muscles, problem.inputs.muscle_tendon_lengths.T)
            state = formulation.isometric_state(blocks["a"], problem.inputs.muscle_tendon_lengths.T, tiled, lo, hi)
            blocks["s"] = np.clip(state, lo, hi)
        if layout.has_extra_control:
            blocks["v"] = np.zeros((muscles.size, n))
    guess = layout.assemble(blocks, n)
    lower, upper = variable_bounds(problem, static)
    return np.clip(guess, lower, upper)


def _global_start(problem: DynamicProblem, static: StaticSolution) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The EMG scale factors' start (least squares on the static activations) and bounds."""
    settings, tracking = problem.settings, problem.tracking
    n = tracking.n_scales
    if not n:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    start = static.emg_scales if static.emg_scales.size == n else initial_scales(
        tracking, static.activations, settings.emg_scale_min, settings.emg_scale_max)
    return start, np.full(n, settings.emg_scale_min), np.full(n, settings.emg_scale_max)


def solve_problem(problem: DynamicProblem, static: StaticSolution,
                  on_iteration: ProgressCallback | None = None) -> IpoptOutcome:
    lower, upper = variable_bounds(problem, static)
    guess = initial_guess(problem, static)
    start, low, high = _global_start(problem, static)
    return solve_nlp(problem.x, problem.objective / problem.objective_scale, problem.constraints,
                     np.concatenate([guess.ravel(order="F"), start]),
                     np.concatenate([lower.ravel(order="F"), low]), np.concatenate([upper.ravel(order="F"), high]),
                     problem.lbg, problem.ubg, problem.settings, on_iteration, objective_scale=problem.objective_scale,
                     ipopt_extra=start_options(problem.settings.initial_guess),
                     nlpsol_extra=problem.derivatives.options())


def start_options(initial_guess: str) -> dict[str, Any]:
    """IPOPT's barrier strategy and step refinement for a starting point (the README's Speed section has figures).

    The static-optimization guess is close to the optimum: a small fixed barrier (monotone, mu_init
    1e-3) suits it, and the steps are refined only when IPOPT's residual test asks for it
    (``min_refinement_steps`` 0). From the constant guess, far from the optimum, the adaptive
    barrier and IPOPT's default single refinement are the robust choice.
    """
    if initial_guess == "static":
        return {"mu_strategy": "monotone", "mu_init": 1e-3, "min_refinement_steps": 0}
    return {"mu_strategy": "adaptive"}


def make_result(problem: DynamicProblem, outcome: IpoptOutcome, started: float, static: StaticSolution) -> Result:
    """Decode the NLP solution into the result object (physical units, time-major arrays)."""
    layout, muscles = problem.layout, problem.muscles
    values = layout.split(outcome.x[:problem.n_z].reshape((layout.rows, problem.n_points), order="F"))
    norm_force, norm_length, norm_velocity = (np.asarray(o) for o in problem.outputs(outcome.x))
    forces = (norm_force * muscles.max_isometric_force).T
    cos_alpha = mm.cos_pennation(norm_length, muscles.sin_alpha0)
    passive = (muscles.max_isometric_force * muscles.passive_scale * mm.passive_force_length(norm_length) * cos_alpha).T
    reserves = (values["r"] * problem.settings.reserve_scale).T
    muscle_torques = np.einsum("kdm,km->kd", problem.inputs.moment_arms, forces)
    torque_error = muscle_torques + reserves - problem.inputs.joint_torques
    stats = SolveStats(iterations=outcome.iterations, solve_seconds=outcome.solve_seconds,
                       total_seconds=time.perf_counter() - started, build_seconds=outcome.build_seconds,
                       n_variables=int(problem.x.numel()), n_constraints=int(problem.constraints.numel()),
                       max_torque_error=float(np.max(np.abs(torque_error))),
                       extra={"static_guess_iterations": static.iterations,
                              "passive_share": passive_share(passive, forces)})
    return Result(
        method=problem.settings.method,
        status=outcome.status,
        solver_status=outcome.ipopt_status,
        message=outcome.message,
        passive_forces=passive,
        objective=outcome.f * problem.objective_scale,
        objective_unit="s",
        time=problem.inputs.time,
        dofs=list(problem.data.dofs),
        muscles=list(muscles.names),
        excitations=values["e"].T,
        activations=values["a"].T,
        tendon_forces=forces,
        fiber_lengths=(norm_length * muscles.optimal_fiber_length).T,
        fiber_velocities=(norm_velocity * muscles.max_contraction_velocity * muscles.optimal_fiber_length).T,
        reserve_torques=reserves,
        muscle_torques=muscle_torques,
        stats=stats,
        settings=problem.settings.to_dict(),
        static_reference=static_result(problem.data, static, problem.settings, started),
        extra=_measurement_fits(problem, outcome.x[problem.n_z:], values["e"].T,
                                (norm_length * muscles.optimal_fiber_length).T),
    )


def _measurement_fits(problem: DynamicProblem, scales: np.ndarray, excitations: np.ndarray,
                      fiber_lengths: np.ndarray) -> dict[str, Any]:
    """The result's EMG and ultrasound keys: the estimated scales when EMG entered the solve, and the fits."""
    estimated = None
    if problem.tracking.n_scales:
        names = [problem.data.muscle_names[m] for m in problem.tracking.emg_muscles]
        estimated = dict(zip(names, map(float, scales)))
    return fits(problem.data, problem.settings, problem.inputs.time, excitations, fiber_lengths, estimated)


def solve_dynamic(data: GaitData, settings: DynamicSettings,
                  on_iteration: ProgressCallback | None = None) -> Result:
    """Solve one dynamic formulation: static optimization at the points (guess, a(t0)), then the NLP."""
    started = time.perf_counter()
    problem = build_problem(data, settings)
    static = static_optimization(data, problem.inputs.time, _static_guess_settings(settings, problem.tracking),
                                 min_activation=settings.min_activation)
    outcome = solve_problem(problem, static, on_iteration)
    return make_result(problem, outcome, started, static)


def _static_guess_settings(settings: DynamicSettings, tracking: Tracking) -> DynamicSettings | StaticSettings:
    """The settings of the static guess: the dynamic ones (each frame's QP), or, when EMG enters the solve,
    static optimization with the same EMG terms (its scale factors couple the frames)."""
    if not tracking.scales_enter:
        return settings
    shared = {k: v for k, v in settings.to_dict().items() if k in specs(StaticSettings) and k != "mesh_intervals"}
    return settings_for(STATIC, {**shared, "tolerance": 1e-8, "max_wall_time": None})
