"""Muscle-tendon parameters estimated over several trials (MRS's parameter estimation, De Groote et al. 2016;
Falisse et al. 2017): one NLP with each trial's states and controls and the parameters they share.

The globals q are the estimated parameters' scale factors (one per muscle group and parameter, within its
bounds) followed by the EMG scale factors (one per EMG-driven muscle, shared by every trial). In every
trial the pennation geometry, the slack hold of short units and the tendon curve use the scaled
parameters; the cost sums the trials' integrals (effort, reserves, EMG and ultrasound tracking). The trials
share nothing else, so the NLP is block-diagonal but for the globals' few dense columns.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..model.calibration import ESTIMABLE, CalibrationRequest, Estimate
from ..model.muscle_set import MuscleSet
from ..model.problem import GaitData
from ..model.settings import DynamicSettings
from ..numerics.derivatives import may_compile
from ..numerics.ipopt import IpoptOutcome, solve_nlp
from ..numerics.progress import ProgressCallback
from ..result import Result, SolveStatus, jsonable
from .collocated import CollocatedNlp, Globals, assemble, transcribe_trial
from .dynamic import initial_guess, start_options, static_guess_settings, trial_result, variable_bounds
from .static import StaticSolution, static_optimization
from .tracking import tracking_at


@dataclass(frozen=True)
class GlobalIndex:
    """Where every estimated scale factor lives in q, by parameter and muscle, and the EMG scales by muscle."""

    parameters: dict[str, dict[str, int]]  # parameter -> muscle -> q index
    emg: dict[str, int]  # muscle -> q index
    bounds: tuple[np.ndarray, np.ndarray]
    groups: list[tuple[str, tuple[str, ...]]] = field(default_factory=list)  # q index i -> (parameter, muscles)

    @property
    def size(self) -> int:
        return len(self.bounds[0])

    def for_trial(self, data: GaitData, settings: DynamicSettings, times: np.ndarray) -> Globals:
        """The trial's view of q: per parameter and muscle its index, per tracked muscle its EMG scale's."""
        names = data.muscle_names
        parameters = {p: np.array([index.get(n, -1) for n in names]) for p, index in self.parameters.items()}
        tracking = tracking_at(data, settings, times)
        emg = np.array([self.emg[names[m]] for m in tracking.emg_muscles], dtype=int) if tracking.n_scales else \
            np.zeros(0, int)
        return Globals(self.size, emg, parameters)


def global_index(request: CalibrationRequest) -> GlobalIndex:
    """q's layout: every estimate's groups in order, then the EMG-driven muscles of all trials."""
    parameters: dict[str, dict[str, int]] = {}
    low, high, groups = [], [], []
    for estimate in request.estimates:
        for group in estimate.groups:
            for muscle in group:
                parameters.setdefault(estimate.parameter, {})[muscle] = len(low)
            low.append(estimate.bounds[0])
            high.append(estimate.bounds[1])
            groups.append((estimate.parameter, group))
    settings = request.settings
    emg: dict[str, int] = {}
    if settings.emg_weight > 0 or settings.emg_band is not None:
        for data in request.trials:
            if data.emg is not None:
                for muscle in data.muscle_names:
                    if muscle in data.emg.channel_of() and muscle not in emg:
                        emg[muscle] = len(low)
                        low.append(settings.emg_scale_min)
                        high.append(settings.emg_scale_max)
    return GlobalIndex(parameters, emg, (np.array(low), np.array(high)), groups)


def scaled_muscles(muscles: MuscleSet, index: GlobalIndex, q: np.ndarray) -> MuscleSet:
    """A trial's muscles with the estimated parameters of ``q``."""
    values = {}
    for parameter, by_muscle in index.parameters.items():
        factors = np.array([q[by_muscle[n]] if n in by_muscle else 1.0 for n in muscles.names])[:, None]
        values[parameter] = getattr(muscles, parameter) * factors
    return dataclasses.replace(muscles, **values)


@dataclass(frozen=True)
class Calibration:
    """The estimated parameters, the trials' solutions and how the solve ended."""

    request: CalibrationRequest
    status: SolveStatus
    solver_status: str
    message: str
    objective: float
    scales: dict[str, dict[str, float]]  # parameter -> muscle -> scale factor
    emg_scales: dict[str, float]
    results: tuple[Result, ...]
    stats: dict[str, Any]
    #: Per trial, the generic and calibrated fits without data terms (see :mod:`.calibration_check`), if asked.
    validation: list[dict[str, Any]] | None = None

    @property
    def converged(self) -> bool:
        return self.status is SolveStatus.CONVERGED

    def parameters(self) -> dict[str, dict[str, dict[str, float]]]:
        """muscle -> parameter -> {value, scale, model_value}."""
        model = {m.name: m for m in self.request.trials[0].muscles}
        out: dict[str, dict[str, dict[str, float]]] = {}
        for parameter, by_muscle in self.scales.items():
            for muscle, scale in by_muscle.items():
                nominal = getattr(model[muscle], parameter)
                out.setdefault(muscle, {})[parameter] = {"value": nominal * scale, "scale": scale,
                                                         "model_value": nominal}
        return out

    def calibrated_trials(self) -> list[GaitData]:
        """The trials with the calibrated muscles (what each result was solved with)."""
        parameters = self.parameters()
        return [with_parameters(data, parameters) for data in self.request.trials]

    def calibrated_muscles(self) -> list[dict[str, Any]]:
        """The subject's complete muscle list in the problem schema, estimated values substituted."""
        estimated = self.parameters()
        out = []
        for muscle in self.request.trials[0].muscles:
            entry = dataclasses.asdict(muscle)
            for parameter, value in estimated.get(muscle.name, {}).items():
                entry[parameter] = value["value"]
            out.append(entry)
        return out

    def to_dict(self, arrays: bool = False) -> dict[str, Any]:
        """The JSON form (``arrays``: float arrays kept, as :meth:`Result.to_dict`)."""
        trials = []
        for name, result in zip(self.request.trial_names, self.results):
            trials.append({"name": name, "status": result.status.value, "objective": result.objective,
                           "max_torque_error": result.stats.max_torque_error,
                           "peak_reserve_torques": np.max(np.abs(result.reserve_torques), axis=0).tolist(),
                           **{k: result.extra[k] for k in ("emg_fit", "ultrasound_fit") if k in result.extra}})
        return jsonable({
            "kind": "calibration", "method": self.request.method, "name": self.request.name,
            "status": self.status.value, "converged": self.converged, "message": self.message,
            "solver_status": self.solver_status, "objective": self.objective,
            "parameters": self.parameters(), "muscles": self.calibrated_muscles(), "emg_scales": self.emg_scales,
            "estimate": {e.parameter: {"groups": [list(g) for g in e.groups], "bounds": list(e.bounds)}
                         for e in self.request.estimates},
            "trials": trials, "results": [r.to_dict(arrays) for r in self.results], "stats": self.stats,
            "settings": self.request.settings.to_dict(), "validation": self.validation,
            "warnings": list(self.request.warnings)}, arrays)


def _static_guesses(request: CalibrationRequest, nlp: CollocatedNlp) -> list[StaticSolution]:
    settings = request.settings
    return [static_optimization(t.data, t.inputs.time, static_guess_settings(settings, t.physics.tracking),
                                min_activation=settings.min_activation) for t in nlp.trials]


def _start(request: CalibrationRequest, nlp: CollocatedNlp, index: GlobalIndex,
           statics: list[StaticSolution]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x0 and its bounds: each trial's static start, the parameter scales at 1, the EMG scales from the guesses."""
    starts, lows, highs = [], [], []
    for trial, static in zip(nlp.trials, statics):
        low, high = variable_bounds(trial, static)
        starts.append(initial_guess(trial, static).ravel(order="F"))
        lows.append(low.ravel(order="F"))
        highs.append(high.ravel(order="F"))
    q0 = np.clip(np.ones(index.size), *index.bounds)
    for muscle, i in index.emg.items():
        values = []
        for trial, static in zip(nlp.trials, statics):
            tracking = trial.physics.tracking
            names = [trial.data.muscle_names[m] for m in tracking.emg_muscles]
            if muscle in names and static.emg_scales.size == len(names):
                values.append(static.emg_scales[names.index(muscle)])
        if values:
            q0[i] = float(np.clip(np.mean(values), index.bounds[0][i], index.bounds[1][i]))
    return (np.concatenate([*starts, q0]), np.concatenate([*lows, index.bounds[0]]),
            np.concatenate([*highs, index.bounds[1]]))


def build(request: CalibrationRequest) -> tuple[CollocatedNlp, GlobalIndex]:
    """The calibration's NLP: every trial transcribed with the shared globals."""
    index = global_index(request)
    trials = []
    for data in request.trials:
        times = request.settings.scheme(np.linspace(data.time[0], data.time[-1],
                                                    request.settings.mesh_intervals + 1)).points()
        trials.append(transcribe_trial(data, request.settings, index.for_trial(data, request.settings, times)))
    return assemble(trials, index.size, may_compile(request.settings.max_wall_time)), index


def calibrate(request: CalibrationRequest, on_iteration: ProgressCallback | None = None) -> Calibration:
    """Estimate the request's parameters from all its trials at once."""
    started = time.perf_counter()
    nlp, index = build(request)
    statics = _static_guesses(request, nlp)
    x0, low, high = _start(request, nlp, index, statics)
    settings = request.settings
    outcome = solve_nlp(nlp.x, nlp.objective / nlp.objective_scale, nlp.constraints, x0, low, high, nlp.lbg, nlp.ubg,
                        settings, on_iteration, objective_scale=nlp.objective_scale,
                        ipopt_extra=start_options(settings.initial_guess), nlpsol_extra=nlp.derivatives.options())
    calibration = _decode(request, nlp, index, outcome, statics, started)
    if request.validate and calibration.converged:
        from .calibration_check import validate

        held_out = request.validation_trials or None
        checks = validate(calibration, held_out, on_iteration=on_iteration)
        stats = {**calibration.stats, "total_seconds": time.perf_counter() - started}
        calibration = dataclasses.replace(calibration, validation=checks, stats=stats)
    return calibration


def _decode(request: CalibrationRequest, nlp: CollocatedNlp, index: GlobalIndex, outcome: IpoptOutcome,
            statics: list[StaticSolution], started: float) -> Calibration:
    q = nlp.globals_of(outcome.x)
    scales: dict[str, dict[str, float]] = {}
    for parameter, by_muscle in index.parameters.items():
        scales[parameter] = {muscle: float(q[i]) for muscle, i in by_muscle.items()}
    results = tuple(trial_result(nlp, i, outcome, started, static, scaled_muscles(t.physics.muscles, index, q))
                    for i, (t, static) in enumerate(zip(nlp.trials, statics)))
    stats = {"iterations": outcome.iterations, "solve_seconds": outcome.solve_seconds,
             "build_seconds": outcome.build_seconds, "total_seconds": time.perf_counter() - started,
             "n_variables": int(nlp.x.numel()), "n_constraints": int(nlp.constraints.numel()),
             "n_trials": len(nlp.trials), "n_estimated": len(index.groups), "n_emg_scales": len(index.emg)}
    return Calibration(request, outcome.status, outcome.ipopt_status, outcome.message,
                       outcome.f * nlp.objective_scale, scales, {m: float(q[i]) for m, i in index.emg.items()},
                       results, stats)


def with_parameters(data: GaitData, parameters: dict[str, dict[str, dict[str, float]]]) -> GaitData:
    """The trial with the calibrated values (muscle -> parameter -> {value, ...}) substituted by name."""
    muscles = tuple(dataclasses.replace(m, **{p: v["value"] for p, v in parameters.get(m.name, {}).items()})
                    for m in data.muscles)
    return dataclasses.replace(data, muscles=muscles, warnings=None)


def calibrated_problem(problem: dict[str, Any], calibration: dict[str, Any]) -> dict[str, Any]:
    """A problem of the subject with the calibrated muscles substituted (by name; other muscles kept)."""
    by_name = {m["name"]: m for m in calibration.get("muscles", [])}
    muscles = [{**m, **{k: v for k, v in by_name.get(m["name"], {}).items() if k in ESTIMABLE}}
               for m in problem["muscles"]]
    return {**problem, "muscles": muscles}


def estimate_of(request: CalibrationRequest, parameter: str) -> Estimate | None:
    return next((e for e in request.estimates if e.parameter == parameter), None)
