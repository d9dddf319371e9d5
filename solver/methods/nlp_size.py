"""A problem's size before solving: NLP variables plus constraint rows, from its dimensions and method.

Pure arithmetic, so the service can refuse a request that would exhaust memory during set-up.
Per collocation point a dynamic formulation has about 4M + D variables (two muscle states, their
controls, the reserves) and 2M + D constraint rows (the dynamics and the torque balance); Hermite-Simpson
has 2N + 1 points on N mesh intervals, trapezoidal N + 1.
"""

from __future__ import annotations

from typing import Any, Mapping

#: Variables plus rows per node of the planar-leg parameter optimization (its few muscles and dofs).
PLANAR_LEG_PER_NODE = 60


def estimate_size(n_frames: int, n_dofs: int, n_muscles: int, method: str, settings: Mapping[str, Any]) -> int:
    """Estimated NLP variables plus constraint rows of a solve with full ``settings``."""
    m, d = n_muscles, n_dofs
    if method == "static":
        intervals = settings.get("mesh_intervals")
        points = n_frames if intervals is None else int(intervals) + 1
        return points * (m + 2 * d)
    if "nodes" in settings and "mesh_intervals" not in settings:
        return int(settings["nodes"]) * PLANAR_LEG_PER_NODE
    intervals = int(settings.get("mesh_intervals") or n_frames)
    points = 2 * intervals + 1 if settings.get("transcription") in ("hermite-simpson", "radau") else intervals + 1
    return points * ((4 * m + d) + (2 * m + d))
