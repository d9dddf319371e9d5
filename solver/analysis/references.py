"""What the trust report compares a result with: the ID torques on the solver's splines at the result's
times, and for a dynamic result the static-optimization solution at its points."""

from __future__ import annotations

import numpy as np

from .. import methods
from ..model.problem import GaitData, ProblemError
from ..model.settings import DYNAMIC_FORMULATIONS, MAX_MESH_INTERVALS, STATIC, settings_for
from ..numerics.splines import sample_torques
from ..result import Result

#: Settings a static comparison inherits from the result (the rest: static's defaults).
SHARED_SETTINGS = ("passive_fiber_forces", "reserve_weight", "reserve_scale", "tendon_stiffness")


def id_torques_at(result: Result, data: GaitData) -> np.ndarray | None:
    """The ID torques [points, result dofs] at the result's times (None when they lie outside the data)."""
    times = result.time
    if not times.size or not set(result.dofs) <= set(data.dofs):
        return None
    if times.min() < data.time[0] - 1e-9 or times.max() > data.time[-1] + 1e-9:
        return None
    sampled = sample_torques(data, np.clip(times, data.time[0], data.time[-1]))
    return sampled[:, [list(data.dofs).index(d) for d in result.dofs]]


def static_reference(result: Result, data: GaitData) -> Result | None:
    """Static optimization at a dynamic result's points (uniform over the window, as the result's), with its
    passive-force, reserve and tendon-stiffness settings; its own reference when it carries one."""
    if result.static_reference is not None:
        return result.static_reference
    if result.method not in DYNAMIC_FORMULATIONS or result.time.size < 2:
        return None
    options = {k: result.settings[k] for k in SHARED_SETTINGS if k in result.settings}
    options["mesh_intervals"] = int(min(result.time.size - 1, MAX_MESH_INTERVALS))
    try:
        return methods.solve(data, settings_for(STATIC, options))
    except ProblemError:
        return None
