"""The seed paper's Table 1 for one problem: per formulation, convergence, objective, mesh accuracy,
CPU time and initial-guess robustness.

- ``mesh_accuracy``: RMS difference of excitations between N and 2N mesh intervals, at N's points
  (which are also points of the 2N mesh), leaving out the first and last ``edge_seconds`` (50 ms);
  ``mesh_accuracy_full`` over the whole window.
- ``initial_guess_robustness``: RMS difference of excitations between the solutions from the
  ``static`` and ``constant`` initial guesses, same interior window.
- ``cpu_seconds``: process CPU time of the N-interval solve from the static guess.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any, Callable, Mapping

import numpy as np

from .. import methods
from ..model.problem import GaitData
from ..model.settings import (
    DYNAMIC_FORMULATIONS,
    PARAMETER_OPTIMIZATION,
    STATIC,
    DynamicSettings,
    MethodSettings,
    settings_for,
)
from ..result import Result

EDGE_SECONDS = 0.05
#: The study solves tightly so that differences measure the discretization, not the tolerance; at 1e-10 the
#: explicit formulations' scaled dual infeasibility sits at its rounding floor and IPOPT stops at an acceptable point.
STUDY_TOLERANCE = 1e-9


def rms_difference(time_a: np.ndarray, values_a: np.ndarray, time_b: np.ndarray, values_b: np.ndarray,
                   window: tuple[float, float] | None = None) -> float:
    """RMS of (a - b) at the times of ``a`` that also are times of ``b`` (within 1e-9 s), in ``window``."""
    time_a, time_b = np.asarray(time_a), np.asarray(time_b)
    index_b = np.searchsorted(time_b, time_a)
    index_b = np.clip(index_b, 0, len(time_b) - 1)
    common = np.abs(time_b[index_b] - time_a) < 1e-9
    if window is not None:
        common &= (time_a >= window[0] - 1e-12) & (time_a <= window[1] + 1e-12)
    if not np.any(common):
        raise ValueError("no common times to compare")
    diff = np.asarray(values_a)[common] - np.asarray(values_b)[index_b[common]]
    return float(np.sqrt(np.mean(diff ** 2)))


def _timed_solve(data: GaitData, settings: MethodSettings) -> tuple[Result, float]:
    cpu = time.process_time()
    result = methods.solve(data, settings)
    return result, time.process_time() - cpu


def _compare(a: Result, b: Result, window: tuple[float, float] | None) -> float:
    return rms_difference(a.time, a.excitations, b.time, b.excitations, window)


def formulation_row(data: GaitData, settings: DynamicSettings, window: tuple[float, float]) -> dict[str, Any]:
    """One table row: solves at N and 2N intervals from the static guess, and at N from the constant guess."""
    base, cpu = _timed_solve(data, replace(settings, initial_guess="static"))
    fine, _ = _timed_solve(data, replace(settings, initial_guess="static", mesh_intervals=2 * settings.mesh_intervals))
    constant, _ = _timed_solve(data, replace(settings, initial_guess="constant"))
    return {
        "method": settings.method,
        "converged": base.converged and fine.converged and constant.converged,
        "objective": base.objective,
        "mesh_accuracy": _compare(base, fine, window),
        "mesh_accuracy_full": _compare(base, fine, None),
        "cpu_seconds": cpu,
        "iterations": base.stats.iterations,
        "initial_guess_robustness": _compare(base, constant, window),
        "objective_constant_guess": constant.objective,
        "objective_2n": fine.objective,
        "peak_reserve_torques": np.max(np.abs(base.reserve_torques), axis=0).tolist(),
    }


def static_row(data: GaitData, settings: DynamicSettings, window: tuple[float, float]) -> dict[str, Any]:
    """The static-optimization reference row (at the N and 2N mesh points; no initial-guess dependence)."""
    shared = {k: getattr(settings, k) for k in ("reserve_weight", "reserve_scale", "tendon_stiffness",
                                               "passive_fiber_forces")}
    n = settings.mesh_intervals
    base, cpu = _timed_solve(data, settings_for(STATIC, {**shared, "mesh_intervals": n}))
    fine, _ = _timed_solve(data, settings_for(STATIC, {**shared, "mesh_intervals": 2 * n}))
    return {
        "method": STATIC,
        "converged": base.converged and fine.converged,
        "objective": base.objective,
        "mesh_accuracy": _compare(base, fine, window),
        "mesh_accuracy_full": _compare(base, fine, None),
        "cpu_seconds": cpu,
        "iterations": base.stats.iterations,
        "initial_guess_robustness": None,
        "peak_reserve_torques": np.max(np.abs(base.reserve_torques), axis=0).tolist(),
    }


def format_table(study: dict[str, Any]) -> str:
    """The rows as a fixed-width text table: the planar-leg table for a parameter-optimization study (rows by
    ``coordinates``), else Table 1 (rows by ``method``)."""
    rows = study["rows"]
    if rows and all("coordinates" in row for row in rows):
        return _planar_leg_table(study)
    return _formulation_table(rows)


def _formulation_table(rows: list[dict[str, Any]]) -> str:
    """Table 1's rows (one per formulation, then static) as fixed-width text."""
    head = f"{'method':24s} {'conv':>5s} {'objective':>10s} {'mesh_acc':>9s} {'mesh_full':>9s} " \
           f"{'cpu_s':>7s} {'iters':>5s} {'robustness':>10s}"
    lines = [head, "-" * len(head)]
    for row in rows:
        robust = row.get("initial_guess_robustness")
        lines.append(f"{row['method']:24s} {str(row['converged']):>5s} {row['objective']:10.6f} "
                     f"{row['mesh_accuracy']:9.2e} {row['mesh_accuracy_full']:9.2e} {row['cpu_seconds']:7.2f} "
                     f"{row['iterations']:5d} {('%.2e' % robust) if robust is not None else '-':>10s}")
    return "\n".join(lines)


def _planar_leg_table(study: dict[str, Any]) -> str:
    """The planar-leg study's rows (one per coordinate system: size, cost, seconds and iterations of the solves
    from the zero guess, the static guess and with activation dynamics) and the force difference, as text."""
    head = (f"{'coordinates':12s} {'conv':>5s} {'vars':>5s} {'eqs':>5s} {'cost':>10s} {'cost_act':>10s} "
            f"{'s_zero':>7s} {'s_static':>8s} {'s_act':>7s} {'it_zero':>7s} {'it_static':>9s} {'it_act':>6s}")
    lines = [head, "-" * len(head)]
    for row in study["rows"]:
        lines.append(f"{row['coordinates']:12s} {str(row['converged']):>5s} {row['n_variables']:5d} "
                     f"{row['n_constraints']:5d} {row['cost']:10.6g} {row['cost_activation_dynamics']:10.6g} "
                     f"{row['seconds_from_zero']:7.3f} {row['seconds_from_static']:8.3f} "
                     f"{row['seconds_activation_dynamics_from_static']:7.3f} {row['iterations_from_zero']:7d} "
                     f"{row['iterations_from_static']:9d} {row['iterations_activation_dynamics']:6d}")
    unit = study["rows"][0].get("cost_unit") or study.get("cost_unit") or ""
    lines.append(f"cost {study.get('cost', '?')} ({unit}); max |F_generalized - F_natural| "
                 f"{study['max_force_difference_N']:.3g} N ({study['max_force_difference_over_fmax']:.3g} Fmax)")
    return "\n".join(lines)


def run_study(problem: Mapping[str, Any] | GaitData, method: str | None = None,
              options: Mapping[str, Any] | None = None, report: Callable[[str], None] | None = None
              ) -> dict[str, Any]:
    """Table 1 of De Groote et al. (2016) for this data, or the planar-leg table for parameter optimization."""
    if method == PARAMETER_OPTIMIZATION:
        from ..methods import planar_leg

        data, _ = methods.validate(problem, PARAMETER_OPTIMIZATION, options)
        return planar_leg.study(data, options, report)
    formulations = [method] if method else list(DYNAMIC_FORMULATIONS)
    given = {"tolerance": STUDY_TOLERANCE, **dict(options or {})}
    rows = []
    data, settings = methods.validate(problem, formulations[0], given)
    window = (data.time[0] + EDGE_SECONDS, data.time[-1] - EDGE_SECONDS)
    for name in formulations:
        settings = settings_for(name, given)
        assert isinstance(settings, DynamicSettings)
        if report:
            report(f"solving {name} (N = {settings.mesh_intervals}, 2N, constant guess) ...")
        rows.append(formulation_row(data, settings, window))
    rows.append(static_row(data, settings, window))
    return {"rows": rows, "settings": {**settings.to_dict(), "edge_seconds": EDGE_SECONDS,
                                       "compared_window": list(window)}}
