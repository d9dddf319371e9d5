"""The job page's plot series: muscles grouped by the dofs they cross, forces, normalized fiber states, torques, EMG."""

from __future__ import annotations

from typing import Any

import numpy as np

DIGITS = 5  # significant digits sent to the browser (plots, not analysis: the JSON route has full precision)


def _rows(value: Any, k: int, n: int) -> np.ndarray | None:
    try:
        arr = np.array([[np.nan if x is None else x for x in row] for row in value], dtype=float)
    except (TypeError, ValueError):
        return None
    return arr if arr.shape == (k, n) else None


def _series(arr: np.ndarray | None) -> list[list[float | None]] | None:
    """Column-major lists (one per muscle or dof), rounded to ``DIGITS`` significant digits of each column, NaN as null."""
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


def _groups(problem: dict[str, Any], dofs: list[str], muscles: list[str]) -> list[dict[str, Any]]:
    """One group per dof with the muscles whose moment arm about it is ever nonzero; the rest in 'other'."""
    names = list(problem.get("dofs") or [])
    pnames = [m.get("name") for m in problem.get("muscles") or []]
    try:
        arms = np.abs(np.asarray(problem["moment_arms"], dtype=float))  # [frames][dofs][muscles]
        crossing = arms.max(axis=0) > 0
    except (KeyError, TypeError, ValueError):
        crossing = None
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


def _emg(problem: dict[str, Any], time: np.ndarray, muscles: list[str]) -> list[list[float | None] | None] | None:
    """EMG per muscle at the result's times, from the problem's ``emg`` block (see the README):
    {time, channels, values[sample][channel], muscles: {channel: muscle}}."""
    block = problem.get("emg")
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


def plot_data(result: dict[str, Any], problem: dict[str, Any], id_torques: list[list[float]] | None) -> dict[str, Any]:
    """Everything the job page draws, as plain lists; missing quantities are None."""
    time = np.asarray(result.get("time") or [], dtype=float)
    dofs, muscles = list(result.get("dofs") or []), list(result.get("muscles") or [])
    k, m, d = time.size, len(muscles), len(dofs)
    params = {p.get("name"): p for p in problem.get("muscles") or []}
    lopt = np.array([float(params.get(n, {}).get("optimal_fiber_length", np.nan)) for n in muscles])
    vmax = np.array([float(params.get(n, {}).get("max_contraction_velocity", 10.0)) for n in muscles])
    lengths = _rows(result.get("fiber_lengths"), k, m)
    velocities = _rows(result.get("fiber_velocities"), k, m)
    reserves = _rows(result.get("reserve_torques"), k, d)
    muscle_torques = _rows(result.get("muscle_torques"), k, d)
    tau = None if id_torques is None else _rows(id_torques, k, d)
    error = None if tau is None or reserves is None or muscle_torques is None else muscle_torques + reserves - tau
    return {
        "time": _series(time[:, None])[0] if k else [],
        "dofs": dofs,
        "muscles": muscles,
        "groups": _groups(problem, dofs, muscles),
        "excitations": _series(_rows(result.get("excitations"), k, m)),
        "activations": _series(_rows(result.get("activations"), k, m)),
        "emg": _emg(problem, time, muscles),
        "tendon_forces": _series(_rows(result.get("tendon_forces"), k, m)),
        "passive_forces": _series(_rows(result.get("passive_forces"), k, m)),
        "norm_fiber_lengths": _series(None if lengths is None else lengths / lopt),
        "norm_fiber_velocities": _series(None if velocities is None else velocities / (vmax * lopt)),
        "reserve_torques": _series(reserves),
        "id_torques": _series(tau),
        "torque_errors": _series(error),
        "bounds": {"fiber_length": [0.5, 1.5], "fiber_velocity": [-1.0, 1.0]},
    }
