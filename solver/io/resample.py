"""A result on the problem's own frames: resample a dynamic result's collocation grid at the input times.

Dynamic methods answer on their collocation grid (with Radau or Hermite-Simpson, 2N+1 points: mesh
nodes and one point inside each interval), not on the frames of the motion. :func:`at_frames`
interpolates every per-point column of a result with a not-a-knot cubic spline through all
collocation points, which agrees with the collocation polynomials to the mesh accuracy; a result
already on the frames keeps its values. Columns of muscles or dofs that hold gaps stay gaps.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.interpolate import CubicSpline

from ..model.problem import ProblemError
from ..result import COLUMNS, Result

#: Frames may lie this far (s) outside the result's time span (rounding of the grid's ends).
TIME_SLACK = 1e-9


def _spline(grid: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Each column through the grid's points, at ``at``; a column with a gap is NaN."""
    out = np.full((at.size, values.shape[1]), np.nan)
    finite = np.all(np.isfinite(values), axis=0)
    if np.any(finite):
        out[:, finite] = CubicSpline(grid, values[:, finite], axis=0)(at)
    return out


def at_frames(result: Result, frames: np.ndarray) -> Result:
    """The result with ``time`` and every column at ``frames`` (the problem's times; ``sampled_at: frames``)."""
    frames = np.asarray(frames, dtype=float)
    grid = result.time
    extra = {**result.extra, "sampled_at": "frames"}
    if grid.shape == frames.shape and np.allclose(grid, frames, rtol=0, atol=TIME_SLACK):
        return dataclasses.replace(result, time=frames, extra=extra)  # the same points: the frames' own times
    if grid.size < 2:
        raise ProblemError("result.time", "has fewer than two points; nothing to resample")
    if frames[0] < grid[0] - TIME_SLACK or frames[-1] > grid[-1] + TIME_SLACK:
        raise ProblemError("problem.time", f"frames {frames[0]:g} to {frames[-1]:g} s lie outside the result's "
                                           f"{grid[0]:g} to {grid[-1]:g} s")
    at = np.clip(frames, grid[0], grid[-1])
    columns = {}
    for column in COLUMNS:
        values = result.column(column.key)
        if values is not None and values.shape[0] == grid.size:
            columns[column.key] = _spline(grid, values, at) if values.size else np.zeros((at.size, 0))
    if isinstance(extra.get("metabolics"), dict):
        from ..analysis.energy import block_at

        extra["metabolics"] = block_at(extra["metabolics"], grid, at)
    return dataclasses.replace(result, time=frames, extra=extra, static_reference=None, **columns)
