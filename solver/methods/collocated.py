"""Transcribed trials and the NLP they make: the physics at one collocation point, and the trials assembled.

min  sum over trials of the integral of sum_m e_m^2 + w sum_d (R_d / s_R)^2 + w_v sum_m vM~_m^2
     + the tracking terms (:mod:`solver.methods.tracking`) dt
s.t. da/dt = activation dynamics(e, a), contraction dynamics of the chosen formulation,
     sum_m r_dm F_T,m + R_d = tau_d at every point, Hill equilibrium (implicit formulations).

Decision vector layout (opty-style, fixed here and decoded only by :class:`Layout` and
:class:`CollocatedNlp`): ``x = [vec(Z_1); ...; vec(Z_T); q]``, one decision matrix per trial with one
column per collocation point, each column ``[a (M); s (M, compliant only); e (M); v (M, implicit
compliant only); R / s_R (D)]``, then the global variables ``q`` the trials share (:class:`Globals`:
estimated muscle-parameter scale factors, EMG scale factors). Each trial's NLP part is one CasADi SX
point function mapped over its points; derivatives are exact and assembled per point
(:mod:`solver.numerics.derivatives`). The cost is divided by the mean interval so its gradient is O(1)
whatever the mesh.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..model import muscle as mm
from ..model.formulations import MAX_FIBER_LENGTH, TENDON_FORCE_BOUNDS, Formulation, TiledMuscles
from ..model.muscle_set import MuscleSet
from ..model.problem import GaitData
from ..model.settings import DynamicSettings
from ..model.slack import effective_lengths, shortest_taut_length
from ..numerics.collocation import Transcription, defect_rows
from ..numerics.derivatives import NlpDerivatives, PointFunctions, Segment, map_points, nlp_derivatives, point_functions
from ..numerics.splines import SampledInputs, sample_inputs, torque_scale, uniform_mesh
from .tracking import Tracking, tracking_at

#: The muscle parameters a calibration can estimate (as scale factors of the model's own values).
ESTIMABLE = ("optimal_fiber_length", "tendon_slack_length", "tendon_stiffness")


@dataclass(frozen=True)
class Layout:
    """Row ranges of each variable block inside one column of a trial's decision matrix."""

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


@dataclass(frozen=True)
class Globals:
    """Where one trial finds its global variables in q (-1: not a variable)."""

    size: int = 0
    #: [E] the q index of each EMG-tracked muscle's scale factor (in the trial's tracking order)
    emg: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    #: per estimable parameter, [M] the q index of each muscle's scale factor of it
    parameters: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def estimates_parameters(self) -> bool:
        return any(np.any(index >= 0) for index in self.parameters.values())


def _scaled(values: np.ndarray, index: np.ndarray | None, q: ca.SX) -> Any:
    """[M, 1] parameter values, times their scale factor q[index] where the index is a variable's."""
    if index is None or not np.any(index >= 0):
        return ca.DM(values)
    factors = [q[int(i)] if i >= 0 else 1 for i in index]
    return ca.DM(values) * ca.vertcat(*factors)


def point_muscles(muscles: MuscleSet, globals_: Globals, q: ca.SX) -> TiledMuscles:
    """The point's muscle parameters: the model's, or estimated ones (a scale factor in q times the model's)."""
    index = globals_.parameters
    return TiledMuscles(
        optimal_fiber_length=_scaled(muscles.optimal_fiber_length, index.get("optimal_fiber_length"), q),
        tendon_slack_length=_scaled(muscles.tendon_slack_length, index.get("tendon_slack_length"), q),
        sin_alpha0=ca.DM(muscles.sin_alpha0), max_contraction_velocity=ca.DM(muscles.max_contraction_velocity),
        tendon_stiffness=_scaled(muscles.tendon_stiffness, index.get("tendon_stiffness"), q),
        passive_scale=ca.DM(muscles.passive_scale))


def _derived_bounds(formulation: Formulation, muscles: MuscleSet) -> tuple[list[str], np.ndarray, np.ndarray]:
    """With estimated parameters the one feasible set is kept by path rows: the derived state in its box."""
    if not formulation.has_state:
        return [], np.zeros(0), np.zeros(0)
    if formulation.state_kind == "tendon_force":  # the fiber length follows from the force and the parameters
        low, high = muscles.min_norm_fiber_length.ravel(), np.full(muscles.size, MAX_FIBER_LENGTH)
        return ["length"], low, high
    return ["force"], np.full(muscles.size, TENDON_FORCE_BOUNDS[0]), np.full(muscles.size, TENDON_FORCE_BOUNDS[1])


@dataclass(frozen=True)
class TrialPhysics:
    """What the point function of one trial is built from."""

    formulation: Formulation
    muscles: MuscleSet
    layout: Layout
    settings: DynamicSettings
    pattern: tuple[np.ndarray, np.ndarray]
    torque_scale: np.ndarray
    tracking: Tracking
    globals: Globals


def point_function(physics: TrialPhysics) -> ca.Function:
    """Everything evaluated at one collocation point, as one SX function (mapped over the mesh).

    Inputs: the point's decision column w, its data p = [lMT (M); vMT (M); nonzero r (P); tau (D);
    tracking columns (see :class:`Tracking`)] and the globals q. Outputs: state rates, equality path
    constraints (scaled torque balance; Hill equilibrium if implicit), inequality path constraints
    (-1 <= vM~ <= 1 where vM~ is not a bounded control; with estimated parameters the derived state in its
    box; the EMG band), the cost integrand, and the normalized tendon force, fiber length and fiber velocity.
    With estimated parameters lMT and vMT are the measured ones, made effective (:mod:`solver.model.slack`)
    with the estimated lengths. Only nonzero moment arms enter: the Jacobian keeps the anatomy's sparsity.
    """
    f, muscles, layout, settings = physics.formulation, physics.muscles, physics.layout, physics.settings
    m, d, n_pairs = muscles.size, layout.n_dofs, len(physics.pattern[0])
    w = ca.SX.sym("w", layout.rows)
    n_base = 2 * m + n_pairs + d
    p = ca.SX.sym("p", n_base + physics.tracking.n_data)
    q = ca.SX.sym("q", physics.globals.size)
    v = layout.split(w)
    lmt, vmt, arms, tau = p[:m], p[m:2 * m], p[2 * m:2 * m + n_pairs], p[2 * m + n_pairs:n_base]
    tiled = point_muscles(muscles, physics.globals, q)
    if physics.globals.estimates_parameters:
        shortest = shortest_taut_length(tiled.optimal_fiber_length, tiled.tendon_slack_length, muscles.sin_alpha0)
        lmt, vmt = effective_lengths(lmt, vmt, shortest, tiled.optimal_fiber_length)
    contraction = f.contraction(v["a"], v.get("s"), v.get("v"), lmt, vmt, tiled)
    adot = mm.activation_derivative(v["e"], v["a"], settings.activation_time_constant,
                                    settings.deactivation_time_constant, settings.activation_smoothing)
    rates = [adot] + ([contraction.sdot] if f.has_state else [])
    force = contraction.norm_tendon_force * ca.DM(muscles.max_isometric_force)
    torque = [0] * d
    for j, (dof, mus) in enumerate(zip(*physics.pattern)):
        torque[dof] = torque[dof] + arms[j] * force[mus]
    torque_balance = (ca.vertcat(*torque) + v["r"] * settings.reserve_scale - tau) / ca.DM(physics.torque_scale)
    path = [torque_balance] + ([contraction.residual] if contraction.residual is not None else [])
    inequalities = [contraction.norm_fiber_velocity] if f.velocity_path_constraint else []
    if physics.globals.estimates_parameters:
        derived = {"length": contraction.norm_fiber_length, "force": contraction.norm_tendon_force}
        inequalities += [derived[name] for name in _derived_bounds(f, muscles)[0]]
    integrand = ca.sumsqr(v["e"]) + settings.reserve_weight * ca.sumsqr(v["r"])
    if f.has_state:  # with a rigid tendon vM~ follows the data: the penalty would be a constant
        integrand = integrand + settings.fiber_velocity_weight * ca.sumsqr(contraction.norm_fiber_velocity)
    length_scale = tiled.optimal_fiber_length / ca.DM(muscles.optimal_fiber_length)  # 1 unless estimated
    emg_cost, emg_band, us_cost = _tracking_terms(physics.tracking, v["e"],
                                                  contraction.norm_fiber_length * length_scale, p[n_base:],
                                                  q[physics.globals.emg.tolist()])
    inequalities += emg_band
    return ca.Function("point", [w, p, q], [ca.vertcat(*rates), ca.vertcat(*path), ca.vertcat(*inequalities),
                                             integrand + emg_cost + us_cost, contraction.norm_tendon_force,
                                             contraction.norm_fiber_length, contraction.norm_fiber_velocity],
                       ["w", "p", "q"], ["rates", "path", "inequalities", "integrand", "force", "length", "velocity"])


def _tracking_terms(tracking: Tracking, e: ca.SX, length: ca.SX, columns: ca.SX, scales: ca.SX
                    ) -> tuple[ca.SX, list[ca.SX], ca.SX]:
    """The EMG cost, the EMG band rows and the ultrasound cost at one point; ``length`` is lM over the model's
    lMopt (the measurement's normalization)."""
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
        us_cost = tracking.us_weight * ca.sumsqr((length[tracking.us_muscles.tolist()] - us) * us_mask)
    return emg_cost, band, us_cost


def inequality_bounds(physics: TrialPhysics, n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """[rows, K] bounds of the point function's inequality rows, in its order."""
    f, tracking, m = physics.formulation, physics.tracking, physics.muscles.size
    low, high = [], []
    if f.velocity_path_constraint:
        low.append(np.full(m, -1.0))
        high.append(np.full(m, 1.0))
    if physics.globals.estimates_parameters:
        names, lo, hi = _derived_bounds(f, physics.muscles)
        if names:
            low.append(lo)
            high.append(hi)
    if tracking.scales_enter and tracking.emg_band is not None:
        low.append(np.full(len(tracking.emg_muscles), -tracking.emg_band))
        high.append(np.full(len(tracking.emg_muscles), tracking.emg_band))
    if not low:
        return np.zeros((0, n_points)), np.zeros((0, n_points))
    return (np.repeat(np.concatenate(low)[:, None], n_points, 1), np.repeat(np.concatenate(high)[:, None], n_points, 1))


def start_states(physics: TrialPhysics) -> list[int]:
    """The activations whose first polynomial's slope must equal the dynamics at t0 where t0 is no collocation
    point (Radau): every muscle's but the EMG-driven ones' (their e(t0) is measured, so that condition would
    fix a(t0) to a first-order-accurate value)."""
    tracking = physics.tracking
    driven = set(tracking.emg_muscles.tolist()) if tracking.scales_enter and tracking.emg_band is not None else set()
    return [m for m in range(physics.muscles.size) if m not in driven]


def point_data(inputs: SampledInputs, pattern: tuple[np.ndarray, np.ndarray], tracking: Tracking,
               lengths: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """The p columns of the point function per point ([rows, K]); ``lengths`` replaces the effective lMT, vMT."""
    arms = inputs.moment_arms[:, pattern[0], pattern[1]]  # [K, P]
    lmt, vmt = lengths or (inputs.muscle_tendon_lengths, inputs.muscle_tendon_velocities)
    base = np.hstack([lmt, vmt, arms, inputs.joint_torques]).T
    return np.vstack([base, tracking.columns()]) if tracking.n_data else base


@dataclass(frozen=True)
class Trial:
    """One transcribed trial: its data, mesh, inputs at the points, physics and point function."""

    data: GaitData
    transcription: Transcription
    inputs: SampledInputs
    physics: TrialPhysics
    point: ca.Function
    columns: np.ndarray

    @property
    def n_points(self) -> int:
        return len(self.inputs.time)

    @property
    def size(self) -> int:
        return self.physics.layout.rows * self.n_points


def transcribe_trial(data: GaitData, settings: DynamicSettings, globals_: Globals | None = None,
                     muscles: MuscleSet | None = None) -> Trial:
    """One trial on its uniform mesh; ``globals_`` defaults to its own EMG scale factors (a single-trial solve)."""
    formulation = settings.formulation
    transcription = settings.scheme(uniform_mesh(data, settings.mesh_intervals))
    points = transcription.points()
    inputs = sample_inputs(data, points)
    muscles = muscles or MuscleSet.from_data(data, settings.tendon_stiffness, settings.passive_fiber_forces)
    layout = Layout(muscles.size, data.n_dofs, formulation.has_state, formulation.has_state and formulation.implicit)
    tracking = tracking_at(data, settings, points)
    if globals_ is None:
        globals_ = Globals(tracking.n_scales, np.arange(tracking.n_scales))
    pattern = tuple(np.nonzero(data.crossing_pattern()))
    physics = TrialPhysics(formulation, muscles, layout, settings, pattern, torque_scale(data), tracking, globals_)
    # with estimated parameters the point function makes the measured lengths effective with the estimated ones
    raw = sample_raw_lengths(data, points) if globals_.estimates_parameters else None
    columns = point_data(inputs, pattern, tracking, raw)
    return Trial(data, transcription, inputs, physics, point_function(physics), columns)


def sample_raw_lengths(data: GaitData, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The measured lMT and its rate at ``times`` (the splines of :func:`sample_inputs`, without the slack hold)."""
    from scipy.interpolate import CubicSpline

    spline = CubicSpline(data.time, data.muscle_tendon_lengths, axis=0)
    return spline(times), spline(times, 1)


@dataclass(frozen=True)
class CollocatedNlp:
    """The NLP of one or more trials sharing global variables, and how to read its x."""

    trials: tuple[Trial, ...]
    n_globals: int
    x: ca.MX
    objective: ca.MX  # the physical objective: the trials' integrals, summed
    constraints: ca.MX
    lbg: np.ndarray
    ubg: np.ndarray
    outputs: tuple[ca.Function, ...]  # per trial: x -> (norm tendon force, norm fiber length, norm velocity)
    objective_scale: float
    derivatives: NlpDerivatives

    def offsets(self) -> list[int]:
        """Where each trial's decision matrix starts in x."""
        return list(np.cumsum([0] + [t.size for t in self.trials])[:-1])

    def matrix(self, x: np.ndarray, trial: int) -> np.ndarray:
        """Trial ``trial``'s [rows, K] decision matrix in x."""
        start, t = self.offsets()[trial], self.trials[trial]
        return np.asarray(x[start:start + t.size]).reshape((t.physics.layout.rows, t.n_points), order="F")

    def globals_of(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x[len(x) - self.n_globals:]) if self.n_globals else np.zeros(0)


def assemble(trials: list[Trial], n_globals: int, compile_missing: bool = True) -> CollocatedNlp:
    """The NLP of the trials: their costs summed, their constraints stacked, one x (see the module docstring);
    ``compile_missing``: point functions not in the compile cache may be compiled (see ``derivatives.may_compile``)."""
    sizes = [t.size for t in trials]
    x = ca.MX.sym("x", sum(sizes) + n_globals)
    q = x[sum(sizes):]
    objective, constraints, lbg, ubg, outputs, segments, functions = 0, [], [], [], [], [], []
    start = 0
    for trial in trials:
        segment = Segment(trial.point, trial.columns, trial.transcription, trial.physics.layout.rows,
                          tuple(start_states(trial.physics)), trial.transcription.quadrature_weights())
        own = point_functions(segment, n_globals, compile_missing)
        z = ca.reshape(x[start:start + trial.size], trial.physics.layout.rows, trial.n_points)
        start += trial.size
        g, low, high, integral, output = _trial_expressions(trial, own, z, q, x)
        constraints.append(g)
        lbg.append(low)
        ubg.append(high)
        objective = objective + integral
        outputs.append(output)
        segments.append(segment)
        functions.append(own)
    scale = float(np.mean(np.concatenate([t.transcription.h for t in trials])))
    return CollocatedNlp(tuple(trials), n_globals, x, objective, ca.vertcat(*constraints), np.concatenate(lbg),
                         np.concatenate(ubg), tuple(outputs), scale,
                         nlp_derivatives(segments, n_globals, scale, functions))


def _trial_expressions(trial: Trial, functions: PointFunctions, z: ca.MX, q: ca.MX, x: ca.MX
                       ) -> tuple[ca.MX, np.ndarray, np.ndarray, ca.MX, ca.Function]:
    """One trial's constraints, their bounds, its cost integral and its output function of x (the constraints and
    the integral from the point functions IPOPT evaluates at trial points, compiled where the derivatives are)."""
    n = trial.n_points
    data_columns = ca.DM(trial.columns)

    def mapped(function: ca.Function) -> ca.Function:  # one mapped function per use: IPOPT evaluates f and g apart
        return map_points(function, n, q.numel())

    rates, path, inequalities = mapped(functions.values)(z, data_columns, q)
    integrand = mapped(functions.integrand).call([z, data_columns, q])[0]
    w, p, g = (ca.SX.sym(s, trial.point.size1_in(i)) for i, s in enumerate(("w", "p", "q")))
    outputs = ["force", "length", "velocity"]
    values = trial.point.call({"w": w, "p": p, "q": g})
    subset = ca.Function("point_outputs", [w, p, g], [values[k] for k in outputs], ["w", "p", "q"], outputs)
    force, length, velocity = mapped(subset)(z, data_columns, q)
    # where t0 is no collocation point (Radau) the excitation there would be free: the first activation
    # polynomial's slope must equal the activation dynamics at t0 (the contraction state's rate at t0
    # is already fixed by the path constraints there), so the start condition covers the activations
    defects = defect_rows(trial.transcription, z[:rates.size1(), :], rates, start_states(trial.physics))
    n_equalities = defects.numel() + path.numel()
    low, high = inequality_bounds(trial.physics, n)
    g = ca.vertcat(defects, ca.vec(path), ca.vec(inequalities))
    lbg = np.concatenate([np.zeros(n_equalities), low.ravel(order="F")])
    ubg = np.concatenate([np.zeros(n_equalities), high.ravel(order="F")])
    integral = ca.mtimes(integrand, ca.DM(trial.transcription.quadrature_weights()))
    return g, lbg, ubg, integral, ca.Function("outputs", [x], [force, length, velocity])
