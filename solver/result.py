"""The result object and its JSON form (the HTTP API serves exactly ``Result.to_dict()``).

Keys (arrays are frames x muscles unless noted):
``formulation``, ``converged``, ``solver_status``, ``objective``, ``objective_unit``, ``time`` [s],
``dofs``, ``muscles``, ``excitations``, ``activations``, ``tendon_forces`` [N],
``fiber_lengths`` [m], ``fiber_velocities`` [m/s], ``reserve_torques`` and ``muscle_torques``
(frames x dofs, N*m), ``stats`` (``iterations``, ``solve_seconds``, ``total_seconds``,
``n_variables``, ``n_constraints``, ``max_torque_error``, ...), ``settings`` (every setting used),
and method-specific ``extra`` keys merged at the top level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def _jsonable(value: Any) -> Any:
    """Arrays to nested lists, non-finite floats to None (JSON has no NaN)."""
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


@dataclass
class Result:
    """A solution (or the last iterate of a failed solve), with named columns and solver stats."""

    formulation: str
    converged: bool
    solver_status: str
    objective: float
    time: np.ndarray
    dofs: list[str]
    muscles: list[str]
    excitations: np.ndarray | None
    activations: np.ndarray
    tendon_forces: np.ndarray
    fiber_lengths: np.ndarray | None
    fiber_velocities: np.ndarray | None
    reserve_torques: np.ndarray | None
    muscle_torques: np.ndarray | None
    stats: dict[str, Any]
    settings: dict[str, Any]
    objective_unit: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out = {
            "formulation": self.formulation,
            "converged": bool(self.converged),
            "solver_status": self.solver_status,
            "objective": self.objective,
            "objective_unit": self.objective_unit,
            "time": self.time,
            "dofs": list(self.dofs),
            "muscles": list(self.muscles),
            "excitations": self.excitations,
            "activations": self.activations,
            "tendon_forces": self.tendon_forces,
            "fiber_lengths": self.fiber_lengths,
            "fiber_velocities": self.fiber_velocities,
            "reserve_torques": self.reserve_torques,
            "muscle_torques": self.muscle_torques,
            "stats": self.stats,
            "settings": self.settings,
        }
        out.update(self.extra)
        return _jsonable(out)
