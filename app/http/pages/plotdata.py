"""The job page's plot series: muscles grouped by the dofs they cross, forces, normalized fiber states, torques, EMG."""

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


def _emg(data: api.GaitData | None, time: np.ndarray, muscles: list[str]) -> list[list[float | None] | None] | None:
    """EMG per muscle at the result's times, from the problem's ``emg`` block (see the README):
    {time, channels, values[sample][channel], muscles: {channel: muscle}}."""
    block = data.extra.get("emg") if data is not None else None
    if not isinstance(block, dict):
        return None
    try:
        t = np.asarray(block["time"], dtype=float)
        names = [block["muscles"].get(channel) for channel in block["channels"]]
        values = np.asarray(block["values"], dtype=float)
    except (KeyError, TypeError, ValueError, AttributeError):
        return None
    if values.shape != (t.size, len(names)) or t.size < 2:
        return None
    out = []
    for m in muscles:
        if m in names:
            col = np.interp(time, t, values[:, names.index(m)], left=np.nan, right=np.nan)
            out.append(_series(col[:, None])[0])
        else:
            out.append(None)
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
    return {
        "time": _series(time[:, None])[0] if time.size else [],
        "dofs": dofs,
        "muscles": muscles,
        "groups": _groups(data, dofs, muscles),
        "excitations": _series(result.excitations),
        "activations": _series(result.activations),
        "emg": _emg(data, time, muscles),
        "tendon_forces": _series(result.tendon_forces),
        "passive_forces": _series(result.passive_forces),
        "norm_fiber_lengths": _series(None if lengths is None else lengths / lopt),
        "norm_fiber_velocities": _series(None if velocities is None else velocities / (vmax * lopt)),
        "reserve_torques": _series(reserves),
        "id_torques": _series(tau),
        "torque_errors": _series(error),
        "bounds": {"fiber_length": [0.5, 1.5], "fiber_velocity": [-1.0, 1.0]},
    }
