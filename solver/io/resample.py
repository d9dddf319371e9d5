"""A result on the problem's own frames: resample a dynamic result's collocation grid at the input times.

Dynamic methods answer on their collocation grid (with Hermite-Simpson, 2N+1 points: mesh nodes and
interval midpoints), not on the frames of the motion. :func:`at_frames` interpolates every per-point
array of a result (its JSON form) with a not-a-knot cubic spline through all collocation points, which
is as smooth as the Hermite-Simpson state interpolant and agrees with it to the mesh accuracy; a
result already on the frames is returned unchanged. Pure NumPy/SciPy on dicts: usable at any edge.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from scipy.interpolate import CubicSpline

from ..model.problem import ProblemError

#: Result keys that hold one row per point of ``time``.
PER_POINT_KEYS = ("excitations", "activations", "tendon_forces", "fiber_lengths", "fiber_velocities",
                  "passive_forces", "reserve_torques", "muscle_torques")
#: Frames may lie this far (s) outside the result's time span (rounding of the grid's ends).
TIME_SLACK = 1e-9


def _problem_time(problem: Mapping[str, Any]) -> np.ndarray:
    time = problem.get("time") if isinstance(problem, Mapping) else None
    if not isinstance(time, list) or not time:
        raise ProblemError("problem.time", "is needed to resample a result at the problem's frames")
    return np.asarray(time, dtype=float)


def _as_float(rows: Any) -> np.ndarray:
    """A JSON array of rows as floats, nulls as NaN."""
    return np.array([[np.nan if v is None else v for v in row] for row in rows], dtype=float)


def _jsonable(array: np.ndarray) -> list[list[float | None]]:
    return [[None if not np.isfinite(v) else float(v) for v in row] for row in array]


def at_frames(result: Mapping[str, Any], problem: Mapping[str, Any]) -> dict[str, Any]:
    """The result with ``time`` and every per-point array on the problem's frames (``sampled_at: frames``)."""
    frames = _problem_time(problem)
    grid = np.asarray(result.get("time") or [], dtype=float)
    out = dict(result)
    out["sampled_at"] = "frames"
    if grid.shape == frames.shape and np.allclose(grid, frames, rtol=0, atol=TIME_SLACK):
        out["time"] = frames.tolist()  # the same points: the frames' own times, to the bit
        return out
    if grid.size < 2:
        raise ProblemError("result.time", "has fewer than two points; nothing to resample")
    if frames[0] < grid[0] - TIME_SLACK or frames[-1] > grid[-1] + TIME_SLACK:
        raise ProblemError("problem.time", f"frames {frames[0]:g} to {frames[-1]:g} s lie outside the result's "
                                           f"{grid[0]:g} to {grid[-1]:g} s")
    at = np.clip(frames, grid[0], grid[-1])
    for key in PER_POINT_KEYS:
        rows = result.get(key)
        if not isinstance(rows, list) or len(rows) != grid.size:
            continue
        values = _as_float(rows)
        out[key] = _jsonable(CubicSpline(grid, values, axis=0)(at)) if values.size else [[] for _ in at]
    out["time"] = frames.tolist()
    return out
