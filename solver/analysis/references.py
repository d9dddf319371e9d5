"""What the trust report compares a result with: ID torques on the solver's splines and a static solution at its times."""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .. import methods
from ..numerics.splines import sample_inputs
from ..model.options import DYNAMIC_FORMULATIONS, MAX_MESH_INTERVALS
from ..model.problem import ProblemError

#: Settings a static comparison inherits from the result (the rest: static's defaults).
SHARED_SETTINGS = ("passive_fiber_forces", "reserve_weight", "reserve_scale", "tendon_stiffness")


def report_inputs(result: Mapping[str, Any], problem: Mapping[str, Any], compare_static: bool = True,
                  static_reference: Mapping[str, Any] | None = None
                  ) -> tuple[np.ndarray | None, dict[str, Any] | None]:
    """ID torques at the result's times (None when they cannot be sampled) and, for dynamic methods, a static result.

    ``static_reference`` (a dynamic solve's own static solution at its points) replaces the static solve.
    """
    try:
        data, _ = methods.prepare(problem, "static", {})
    except ProblemError:
        return None, None
    times = np.asarray(result.get("time") or [], dtype=float)
    dofs = list(result.get("dofs") or [])
    torques = None
    if times.size and set(dofs) <= set(data.dofs) and times.min() >= data.time[0] - 1e-9 \
            and times.max() <= data.time[-1] + 1e-9:
        sampled = sample_inputs(data, np.clip(times, data.time[0], data.time[-1])).joint_torques
        torques = sampled[:, [list(data.dofs).index(d) for d in dofs]]
    static = None
    if compare_static and static_reference is not None:
        static = dict(static_reference)
    elif compare_static and result.get("method") in DYNAMIC_FORMULATIONS and times.size > 1:
        settings = result.get("settings") or {}
        options = {k: settings[k] for k in SHARED_SETTINGS if k in settings}
        # Uniform points over the data window, like the result's; the report interpolates where they differ.
        options["mesh_intervals"] = int(min(times.size - 1, MAX_MESH_INTERVALS))
        try:
            data_s, full = methods.prepare(problem, "static", options)
            static = methods.run(data_s, "static", full, None).to_dict()
        except ProblemError as exc:
            static = {"converged": False, "message": str(exc)}
    return torques, static
