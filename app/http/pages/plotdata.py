"""The job page's plot series: muscles grouped by the dofs they cross, forces, normalized fiber states, torques,
and the measurements: s·EMG over the excitations, ultrasound fiber lengths over the model's."""

from __future__ import annotations

from typing import Any

import numpy as np

from solver import api

DIGITS = 5  # significant digits sent to the browser (plots, not analysis: the JSON route has full precision)


def _series(arr: np.ndarray | None) -> list[list[float | None]] | None:
    """Column-major lists (one per muscle or dof), each column rounded to ``DIGITS`` significant digits, NaN as null."""
    if arr is None:
        return None
    finite = np.isfinite(arr)
    peak = np.max(np.where(finite, np.abs(arr), 0.0), axis=0)
    decimals = DIGITS - 1 - np.floor(np.log10(np.where(peak > 0, peak, 1.0))).astype(int)
    cols = []
    for j in range(arr.shape[1]):
        col = np.round(arr[:, j], int(decimals[j])).tolist()
        if not finite[:, j].all():
            col = [v if ok else None for v, ok in zip(col, finite[:, j])]
        cols.append(col)
    return cols


def _groups(data: api.GaitData | None, dofs: list[str], muscles: list[str]) -> list[dict[str, Any]]:
    """One group per dof with the muscles whose moment arm about it is ever nonzero; the rest in 'other'."""
    names = list(data.dofs) if data is not None else []
    pnames = data.muscle_names if data is not None else []
    crossing = data.crossing_pattern() if data is not None else None
    groups, placed = [], set()
    for dof in dofs:
        members = []
        if crossing is not None and dof in names:
            members = [j for j, m in enumerate(muscles) if m in pnames and crossing[names.index(dof), pnames.index(m)]]
        placed.update(members)
        groups.append({"dof": dof, "muscles": members})
    rest = [j for j in range(len(muscles)) if j not in placed]
    if rest:
        groups.append({"dof": None, "muscles": rest})
    return [g for g in groups if g["muscles"]]


def _emg(result: api.Result, data: api.GaitData | None) -> tuple[list[Any] | None, dict[str, float] | None]:
    """s·EMG per muscle at the result's times (None for a muscle without EMG), and the scales s: the EMG as the
    solve saw it (normalized and delayed as its settings say), scaled by the result's ``emg_scales``."""
    if data is None or data.emg is None:
        return None, None
    settings = result.settings
    known = [m for m in result.muscles if m in data.muscle_names]
    measured = data.emg.at(known, result.time, bool(settings.get("emg_normalize", False)),
                           float(settings.get("emg_delay") or 0.0))
    scales = {m: float(v) for m, v in (result.extra.get("emg_scales") or {}).items()}
    out: list[Any] = []
    for m in result.muscles:
        column = measured[:, known.index(m)] if m in known else None
        if column is None or not np.isfinite(column).any():
            out.append(None)
            continue
        out.append(_series((scales.get(m, 1.0) * column)[:, None])[0])
    if all(v is None for v in out):
        return None, None
    return out, {m: scales.get(m, 1.0) for m, v in zip(result.muscles, out) if v is not None}


def _ultrasound(result: api.Result, data: api.GaitData | None, lopt: np.ndarray) -> list[Any] | None:
    """The measured fiber length per muscle at the result's times over lMopt (None for an unmeasured muscle)."""
    if data is None or data.ultrasound is None:
        return None
    measured = data.ultrasound.at(list(result.muscles), result.time) / lopt
    out = [_series(measured[:, [j]])[0] if np.isfinite(measured[:, j]).any() else None
           for j in range(len(result.muscles))]
    return out if any(v is not None for v in out) else None


def plot_data(result: api.Result, data: api.GaitData | None, id_torques: list[list[float]] | None) -> dict[str, Any]:
    """Everything the job page draws, as plain lists; missing quantities are None."""
    time, dofs, muscles = result.time, list(result.dofs), list(result.muscles)
    params = {m.name: m for m in data.muscles} if data is not None else {}
    lopt = np.array([params[n].optimal_fiber_length if n in params else np.nan for n in muscles])
    vmax = np.array([params[n].max_contraction_velocity if n in params else np.nan for n in muscles])
    lengths, velocities = result.fiber_lengths, result.fiber_velocities
    reserves, muscle_torques = result.reserve_torques, result.muscle_torques
    tau = None if id_torques is None else api.as_array(id_torques, (time.size, len(dofs)))
    error = None if tau is None or reserves is None or muscle_torques is None else muscle_torques + reserves - tau
    emg, emg_scales = _emg(result, data)
    return {
        "time": _series(time[:, None])[0] if time.size else [],
        "dofs": dofs,
        "muscles": muscles,
        "groups": _groups(data, dofs, muscles),
        "excitations": _series(result.excitations),
        "activations": _series(result.activations),
        "emg": emg,
        "emg_scales": emg_scales,
        "ultrasound": _ultrasound(result, data, lopt),
        "tendon_forces": _series(result.tendon_forces),
        "passive_forces": _series(result.passive_forces),
        "norm_fiber_lengths": _series(None if lengths is None else lengths / lopt),
        "norm_fiber_velocities": _series(None if velocities is None else velocities / (vmax * lopt)),
        "reserve_torques": _series(reserves),
        "id_torques": _series(tau),
        "torque_errors": _series(error),
        "bounds": {"fiber_length": [0.5, 1.5], "fiber_velocity": [-1.0, 1.0]},
        "metabolics": _metabolics(result),
        "joint_loads": _joint_loads(result),
    }


def _metabolics(result: api.Result) -> dict[str, Any] | None:
    """Per energy model, the total rate over time (W, W/kg with a body mass) and each muscle's mean rate."""
    block = result.extra.get("metabolics")
    if not isinstance(block, dict) or not block.get("models"):
        return None
    models = {}
    for name in block["models"]:
        summary = block.get(name) or {}
        models[name] = {"total_rate": summary.get("total_rate"), "mean_rate": summary.get("mean_rate"),
                        "total_mean_rate": summary.get("total_mean_rate"),
                        "mean_rate_per_kg": summary.get("mean_rate_per_kg")}
    return {"time": block.get("time"), "body_mass": block.get("body_mass"), "models": models}


def _joint_loads(result: api.Result) -> dict[str, Any] | None:
    """Per joint, the reaction force (x, y, z and magnitude, body weights) over time."""
    block = result.extra.get("joint_loads")
    if not isinstance(block, dict) or not block.get("joints"):
        return None
    joints = {}
    for joint, values in block["joints"].items():
        force = np.array(values.get("force_bw") or [], dtype=float)
        joints[joint] = {"components": force.T.tolist() if force.size else [],
                         "magnitude": values.get("force_magnitude_bw"), "peak_force_bw": values.get("peak_force_bw"),
                         "peak_time": values.get("peak_time")}
    return {"time": block.get("time"), "frame": block.get("frame"), "joints": joints}
