"""The typed solution of every method (Moco's ``MocoSolution`` idea) and its JSON form.

``Result`` is frozen: it carries named columns, the outcome as a :class:`SolveStatus` and the
solver's statistics. ``to_dict()`` is called only at the edges (HTTP, CLI, storage). JSON keys
(arrays are frames x muscles unless noted):
``method``, ``status``, ``converged``, ``solver_status`` (IPOPT's own word, for the curious),
``objective``, ``objective_unit``, ``time`` [s], ``dofs``, ``muscles``, ``excitations``,
``activations``, ``tendon_forces`` [N], ``fiber_lengths`` [m], ``fiber_velocities`` [m/s],
``reserve_torques`` and ``muscle_torques`` (frames x dofs, N*m), ``passive_forces`` [N] (the
passive fiber force along the tendon), ``message`` (how the solve ended), ``stats`` (``iterations``,
``solve_seconds``, ``total_seconds``, ``n_variables``, ``n_constraints``, ``max_torque_error``, ...),
``settings`` (every setting used), ``warnings``, and method-specific ``extra`` keys at the top level.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class SolveStatus(str, enum.Enum):
    """How a solve ended; mapped from IPOPT's return status once, in :mod:`solver.ipopt`."""

    #: The optimality conditions hold at the requested tolerance.
    CONVERGED = "converged"
    #: The iteration limit, a stall or restoration failure ended the solve; the last iterate is kept.
    NOT_CONVERGED = "not_converged"
    #: IPOPT found the constraints locally infeasible.
    INFEASIBLE = "infeasible"
    #: The wall-time limit (``max_wall_time``) ended the solve.
    TIME_LIMIT = "time_limit"
    #: The progress callback asked the solver to stop (a cancel or a shutdown).
    STOPPED = "stopped"
    #: The problem could not be evaluated (NaN or Inf in the model) or IPOPT itself failed.
    ERROR = "error"


def _jsonable(value: Any) -> Any:
    """Arrays to nested lists, non-finite floats to None (JSON has no NaN)."""
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


@dataclass(frozen=True)
class SolveStats:
    """Counts and timings of one solve (``extra`` holds method-specific figures)."""

    iterations: int
    solve_seconds: float
    total_seconds: float
    n_variables: int
    n_constraints: int
    max_torque_error: float | None = None
    build_seconds: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out = {"iterations": self.iterations, "solve_seconds": self.solve_seconds,
               "total_seconds": self.total_seconds, "n_variables": self.n_variables,
               "n_constraints": self.n_constraints}
        if self.max_torque_error is not None:
            out["max_torque_error"] = self.max_torque_error
        if self.build_seconds is not None:
            out["build_seconds"] = self.build_seconds
        out.update(self.extra)
        return out


def static_reference(time: Any, muscles: list[str], tendon_forces: Any, converged: bool) -> dict[str, Any]:
    """A dynamic result's static solution in the JSON shape of a static result (see ``Result.static_reference``)."""
    return {"time": np.asarray(time).tolist(), "muscles": list(muscles),
            "tendon_forces": np.asarray(tendon_forces).tolist(), "converged": bool(converged)}


@dataclass(frozen=True, eq=False)
class Result:
    """A solution (or the last iterate of a failed solve), with named columns and solver stats."""

    method: str
    status: SolveStatus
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
    stats: SolveStats
    settings: dict[str, Any]
    objective_unit: str = ""
    #: One sentence on how the solve ended (the reason when it did not converge).
    message: str = ""
    #: Per frame and muscle, the passive fiber force along the tendon (N), where the method models it.
    passive_forces: np.ndarray | None = None
    warnings: tuple[str, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)
    #: Dynamic methods: the static-optimization solution they started from, at the same points, in
    #: the JSON shape of a static result (time, muscles, tendon_forces, converged). The trust report
    #: compares with it, so that it needs no second static solve; not part of ``to_dict()``.
    static_reference: dict[str, Any] | None = None

    @property
    def converged(self) -> bool:
        return self.status is SolveStatus.CONVERGED

    def to_dict(self) -> dict[str, Any]:
        """The JSON form served by the API and written by the CLI."""
        out = {
            "method": self.method,
            "status": self.status.value,
            "converged": self.converged,
            "message": self.message,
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
            "passive_forces": self.passive_forces,
            "stats": self.stats.to_dict(),
            "settings": self.settings,
            "warnings": list(self.warnings),
        }
        out.update(self.extra)
        return _jsonable(out)
