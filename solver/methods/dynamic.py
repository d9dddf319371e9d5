"""Direct-collocation dynamic optimization of the muscle redundancy problem (De Groote et al. 2016), one trial.

The NLP (cost, constraints, decision vector layout) is :mod:`solver.methods.collocated`'s; here are its
bounds, its starting point, the solve and the decoding of one trial's solution into a :class:`Result`.
a(t0) is pinned to the static-optimization activation at t0 (``initial_activation: static``, the default).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..model import muscle as mm
from ..model.formulations import MAX_FIBER_LENGTH, TENDON_FORCE_BOUNDS, TiledMuscles
from ..model.muscle_set import MuscleSet
from ..model.options import specs
from ..model.problem import GaitData
from ..model.settings import STATIC, DynamicSettings, StaticSettings, settings_for
from ..numerics.derivatives import may_compile
from ..numerics.ipopt import IpoptOutcome, solve_nlp
from ..numerics.progress import ProgressCallback
from ..result import Result, SolveStats
from .collocated import CollocatedNlp, Trial, assemble, transcribe_trial
from .static import StaticSolution, passive_share, static_optimization, static_result
from .tracking import Tracking, fits, initial_scales


@dataclass(frozen=True)
class DynamicProblem:
    """One trial's transcribed NLP (its only globals: the EMG scale factors) and what decodes its solution."""

    nlp: CollocatedNlp

    @property
    def trial(self) -> Trial:
        return self.nlp.trials[0]

    @property
    def x(self) -> Any:
        return self.nlp.x

    @property
    def objective(self) -> Any:
        return self.nlp.objective

    @property
    def objective_scale(self) -> float:
        return self.nlp.objective_scale

    @property
    def constraints(self) -> Any:
        return self.nlp.constraints

    @property
    def derivatives(self) -> Any:
        return self.nlp.derivatives

    @property
    def inputs(self) -> Any:
        return self.trial.inputs

    @property
    def tracking(self) -> Tracking:
        return self.trial.physics.tracking

    @property
    def n_z(self) -> int:
        """The decision matrix's entries (x without the globals)."""
        return self.trial.size


def build_problem(data: GaitData, settings: DynamicSettings) -> DynamicProblem:
    """Transcribe the optimal control problem of the settings' formulation."""
    trial = transcribe_trial(data, settings)
    return DynamicProblem(assemble([trial], trial.physics.globals.size, may_compile(settings.max_wall_time)))


def _state_bounds(trial: Trial) -> tuple[np.ndarray, np.ndarray]:
    """[M, K] bounds of the contraction state: the one feasible set's, or, where parameters are estimated (the
    set then moves with them), the wide box of the state itself (path rows hold the derived one in its box)."""
    physics = trial.physics
    f, muscles, n = physics.formulation, physics.muscles, trial.n_points
    if not physics.globals.estimates_parameters:
        return f.state_bounds(muscles, trial.inputs.muscle_tendon_lengths.T)
    if f.state_kind == "tendon_force":
        return np.full((muscles.size, n), TENDON_FORCE_BOUNDS[0]), np.full((muscles.size, n), TENDON_FORCE_BOUNDS[1])
    return np.repeat(muscles.min_norm_fiber_length, n, 1), np.full((muscles.size, n), MAX_FIBER_LENGTH)


def variable_bounds(trial: Trial, static: StaticSolution) -> tuple[np.ndarray, np.ndarray]:
    """A trial's bounds as [rows, K] matrices; a(t0) is pinned when ``initial_activation`` is ``static``."""
    physics = trial.physics
    layout, muscles, n, settings = physics.layout, physics.muscles, trial.n_points, physics.settings
    a_low = settings.min_activation
    lower = {"a": np.full((muscles.size, n), a_low), "e": np.zeros((muscles.size, n)),
             "r": np.full((layout.n_dofs, n), -np.inf)}
    upper = {"a": np.ones((muscles.size, n)), "e": np.ones((muscles.size, n)),
             "r": np.full((layout.n_dofs, n), np.inf)}
    if layout.has_state:
        lower["s"], upper["s"] = _state_bounds(trial)
    if layout.has_extra_control:
        lo, hi = physics.formulation.control_bounds(muscles)
        lower["v"], upper["v"] = np.repeat(lo[:, None], n, 1), np.repeat(hi[:, None], n, 1)
    if settings.initial_activation == "static":  # but for EMG-driven muscles (a band): their e(t0) fixes a(t0)
        pinned = np.ones(muscles.size, bool)
        tracking = physics.tracking
        if tracking.scales_enter and tracking.emg_band is not None:
            pinned[tracking.emg_muscles] = False
        a0 = np.clip(static.activations[0], a_low, 1.0)
        lower["a"][pinned, 0] = upper["a"][pinned, 0] = a0[pinned]
    return layout.assemble(lower, n), layout.assemble(upper, n)


def initial_guess(problem: DynamicProblem | Trial, static: StaticSolution) -> np.ndarray:
    """A trial's [rows, K] starting point: from static optimization, or constant activity 0.1 (``constant``)."""
    trial = problem.trial if isinstance(problem, DynamicProblem) else problem
    physics = trial.physics
    layout, muscles, n, settings = physics.layout, physics.muscles, trial.n_points, physics.settings
    formulation = physics.formulation
    tiled = TiledMuscles.tile(muscles, n)
    lmt = trial.inputs.muscle_tendon_lengths.T
    if settings.initial_guess == "static":
        activation = np.clip(static.activations.T, settings.min_activation, 1.0)
        blocks = {"a": activation, "e": activation, "r": static.reserves.T / settings.reserve_scale}
        norm_force = static.tendon_forces.T / muscles.max_isometric_force
        if layout.has_state:
            lo, hi = formulation.state_bounds(muscles, lmt)
            if formulation.implicit:
                state = formulation.state_from_force(norm_force, lmt, tiled)
            else:  # explicit ones invert the equilibrium for vM: start where it holds at rest, so vM = 0 is finite
                state = formulation.isometric_state(activation, lmt, tiled, lo, hi)
            blocks["s"] = np.clip(state, lo, hi)
        if layout.has_extra_control:
            rate = np.gradient(blocks["s"], trial.inputs.time, axis=1)
            lo, hi = formulation.control_bounds(muscles)
            blocks["v"] = np.clip(formulation.control_from_state_rate(rate, tiled), lo[:, None], hi[:, None])
    else:  # a = e = 0.1, R = 0, contraction state isometric (fiber and tendon balance at zero velocity)
        blocks = {"a": np.full((muscles.size, n), 0.1), "e": np.full((muscles.size, n), 0.1),
                  "r": np.zeros((layout.n_dofs, n))}
        if layout.has_state:
            lo, hi = formulation.state_bounds(muscles, lmt)
            blocks["s"] = np.clip(formulation.isometric_state(blocks["a"], lmt, tiled, lo, hi), lo, hi)
        if layout.has_extra_control:
            blocks["v"] = np.zeros((muscles.size, n))
    guess = layout.assemble(blocks, n)
    lower, upper = variable_bounds(trial, static)
    return np.clip(guess, lower, upper)


def _global_start(trial: Trial, static: StaticSolution) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The EMG scale factors' start (the static guess's, or least squares on its activations) and bounds."""
    settings, tracking = trial.physics.settings, trial.physics.tracking
    n = tracking.n_scales
    if not n:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    start = static.emg_scales if static.emg_scales.size == n else initial_scales(
        tracking, static.activations, settings.emg_scale_min, settings.emg_scale_max)
    return start, np.full(n, settings.emg_scale_min), np.full(n, settings.emg_scale_max)


def solve_problem(problem: DynamicProblem, static: StaticSolution,
                  on_iteration: ProgressCallback | None = None) -> IpoptOutcome:
    trial, settings = problem.trial, problem.trial.physics.settings
    lower, upper = variable_bounds(trial, static)
    guess = initial_guess(trial, static)
    start, low, high = _global_start(trial, static)
    return solve_nlp(problem.x, problem.objective / problem.objective_scale, problem.constraints,
                     np.concatenate([guess.ravel(order="F"), start]),
                     np.concatenate([lower.ravel(order="F"), low]), np.concatenate([upper.ravel(order="F"), high]),
                     problem.nlp.lbg, problem.nlp.ubg, settings, on_iteration, objective_scale=problem.objective_scale,
                     ipopt_extra={**start_options(settings.initial_guess), **({} if start.size else KKT_ORDERING)},
                     nlpsol_extra=problem.derivatives.options())


#: MUMPS's fill-reducing ordering for a trial's KKT system without globals: QAMD (approximate minimum degree). The
#: points are chained in time: on gait2392 (one leg, 200 intervals) it orders in 0.06 s where METIS, MUMPS's own
#: choice, takes 0.45 s, and its factors do about the same work (4.0 instead of 4.3 M entries). With globals (EMG
#: scale factors, which couple every point) METIS stays: there QAMD's factors cost about 3x per iteration.
KKT_ORDERING = {"mumps_pivot_order": 6}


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


def trial_result(nlp: CollocatedNlp, index: int, outcome: IpoptOutcome, started: float, static: StaticSolution,
                 muscles: MuscleSet | None = None) -> Result:
    """Decode trial ``index`` of an NLP solution into a result (physical units, time-major arrays).

    ``muscles`` are the parameters it was solved with (the estimated ones of a calibration; default: the trial's)."""
    trial = nlp.trials[index]
    physics = trial.physics
    layout, settings = physics.layout, physics.settings
    muscles = muscles or physics.muscles
    values = layout.split(nlp.matrix(outcome.x, index))
    norm_force, norm_length, norm_velocity = (np.asarray(o) for o in nlp.outputs[index](outcome.x))
    forces = (norm_force * muscles.max_isometric_force).T
    cos_alpha = mm.cos_pennation(norm_length, muscles.sin_alpha0)
    passive = (muscles.max_isometric_force * muscles.passive_scale * mm.passive_force_length(norm_length) * cos_alpha).T
    reserves = (values["r"] * settings.reserve_scale).T
    muscle_torques = np.einsum("kdm,km->kd", trial.inputs.moment_arms, forces)
    torque_error = muscle_torques + reserves - trial.inputs.joint_torques
    stats = SolveStats(iterations=outcome.iterations, solve_seconds=outcome.solve_seconds,
                       total_seconds=time.perf_counter() - started, build_seconds=outcome.build_seconds,
                       n_variables=int(nlp.x.numel()), n_constraints=int(nlp.constraints.numel()),
                       max_torque_error=float(np.max(np.abs(torque_error))),
                       extra={"static_guess_iterations": static.iterations,
                              "passive_share": passive_share(passive, forces)})
    fiber_lengths = (norm_length * muscles.optimal_fiber_length).T
    return Result(
        method=settings.method, status=outcome.status, solver_status=outcome.ipopt_status, message=outcome.message,
        passive_forces=passive, objective=outcome.f * nlp.objective_scale, objective_unit="s",
        time=trial.inputs.time, dofs=list(trial.data.dofs), muscles=list(muscles.names),
        excitations=values["e"].T, activations=values["a"].T, tendon_forces=forces, fiber_lengths=fiber_lengths,
        fiber_velocities=(norm_velocity * muscles.max_contraction_velocity * muscles.optimal_fiber_length).T,
        reserve_torques=reserves, muscle_torques=muscle_torques, stats=stats, settings=settings.to_dict(),
        static_reference=static_result(trial.data, static, settings, started),
        extra=_measurement_fits(trial, nlp.globals_of(outcome.x), values["e"].T, fiber_lengths))


def _measurement_fits(trial: Trial, globals_: np.ndarray, excitations: np.ndarray,
                      fiber_lengths: np.ndarray) -> dict[str, Any]:
    """The result's EMG and ultrasound keys: the estimated scales when EMG entered the solve, and the fits."""
    estimated = None
    physics = trial.physics
    if physics.tracking.n_scales:
        names = [trial.data.muscle_names[m] for m in physics.tracking.emg_muscles]
        estimated = dict(zip(names, map(float, globals_[physics.globals.emg])))
    return fits(trial.data, physics.settings, trial.inputs.time, excitations, fiber_lengths, estimated)


def solve_dynamic(data: GaitData, settings: DynamicSettings,
                  on_iteration: ProgressCallback | None = None) -> Result:
    """Solve one dynamic formulation: static optimization at the points (guess, a(t0)), then the NLP."""
    started = time.perf_counter()
    problem = build_problem(data, settings)
    static = static_optimization(data, problem.inputs.time, static_guess_settings(settings, problem.tracking),
                                 min_activation=settings.min_activation)
    outcome = solve_problem(problem, static, on_iteration)
    return trial_result(problem.nlp, 0, outcome, started, static)


def static_guess_settings(settings: DynamicSettings, tracking: Tracking) -> DynamicSettings | StaticSettings:
    """The settings of the static guess: the dynamic ones (each frame's QP), or, when EMG enters the solve,
    static optimization with the same EMG terms (its scale factors couple the frames)."""
    if not tracking.scales_enter:
        return settings
    shared = {k: v for k, v in settings.to_dict().items() if k in specs(StaticSettings) and k != "mesh_intervals"}
    return settings_for(STATIC, {**shared, "tolerance": 1e-8, "max_wall_time": None})
