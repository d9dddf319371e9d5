"""The typed solution of every method (Moco's ``MocoSolution`` idea), its per-point columns and its JSON form.

``Result`` is frozen: it carries named columns, the outcome as a :class:`SolveStatus` and the
solver's statistics. :data:`COLUMNS` is the one list of its per-point columns (name, over muscles
or dofs, unit, what it is): JSON, CSV, ``.sto``, the group merge, resampling and the API's schema
all read it. ``to_dict()`` and ``from_dict()`` convert at the edges (HTTP, CLI, storage); JSON
``null`` is NaN in the arrays. Method-specific keys travel in ``extra`` at the JSON's top level.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field
from typing import Any, Literal, Mapping

import numpy as np


class SolveStatus(str, enum.Enum):
    """How a solve ended; mapped from IPOPT's return status once, in :mod:`solver.numerics.ipopt`."""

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


@dataclass(frozen=True)
class Column:
    """One per-point column of a result: a [points, muscles] or [points, dofs] array."""

    key: str
    #: The column's name in a tidy CSV (one row per point and muscle or dof).
    header: str
    over: Literal["muscles", "dofs"]
    unit: str
    description: str
    #: The name of its OpenSim Storage table (None: not written as a table of its own).
    sto_table: str | None = None


#: Every per-point column, in the order of the JSON, the CSV and the docs.
COLUMNS: tuple[Column, ...] = (
    Column("excitations", "excitation", "muscles", "", "neural excitation e, 0 to 1 (static: equal to the "
           "activation)", "excitations"),
    Column("activations", "activation", "muscles", "", "activation a, 0 to 1", "activations"),
    Column("tendon_forces", "tendon_force", "muscles", "N", "tendon force, the muscle-tendon unit's force",
           "tendon_forces"),
    Column("fiber_lengths", "fiber_length", "muscles", "m", "fiber length lM", "fiber_lengths"),
    Column("fiber_velocities", "fiber_velocity", "muscles", "m/s", "fiber velocity dlM/dt (positive when "
           "lengthening)", "fiber_velocities"),
    Column("passive_forces", "passive_force", "muscles", "N", "passive fiber force along the tendon",
           "passive_forces"),
    Column("reserve_torques", "reserve_torque", "dofs", "N*m", "reserve actuator torque (N for a translation)",
           "reserves"),
    Column("muscle_torques", "muscle_torque", "dofs", "N*m", "sum over the muscles of moment arm times tendon "
           "force"),
)
COLUMN_KEYS = tuple(c.key for c in COLUMNS)
#: Top-level JSON keys of a result other than its columns and ``extra``.
FIELD_KEYS = ("method", "status", "converged", "message", "solver_status", "objective", "objective_unit", "time",
              "dofs", "muscles", "stats", "settings", "warnings")


#: Element types a list may hold as they are in JSON (a float only when finite).
_PLAIN_SCALARS = {float, int, str, bool, type(None)}
_FLOAT = {float}


def jsonable(value: Any, arrays: bool = False) -> Any:
    """Arrays to nested lists, non-finite floats to None (JSON has no NaN).

    ``arrays``: float arrays stay arrays (C-contiguous, NaN kept), for a serializer that writes them itself with
    NaN as null (orjson's ``OPT_SERIALIZE_NUMPY``), which spares the nested lists."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f" and arrays:
            return np.ascontiguousarray(value, dtype=np.float64)
        if value.dtype.kind == "f":  # the common case, converted in C
            finite = np.isfinite(value)
            if finite.all():
                return value.tolist()
            with_none = value.astype(object)
            with_none[~finite] = None
            return with_none.tolist()
        if value.dtype.kind in "iub":
            return value.tolist()
        return jsonable(value.tolist())
    if isinstance(value, (list, tuple)):
        kinds = set(map(type, value))
        if kinds <= _PLAIN_SCALARS and (float not in kinds or math.isfinite(
                sum(value, 0.0) if kinds == _FLOAT else sum(v for v in value if type(v) is float))):
            return list(value)  # a row of plain finite numbers, texts or flags: nothing to convert
        return [jsonable(v, arrays) for v in value]
    if isinstance(value, dict):
        return {k: jsonable(v, arrays) for k, v in value.items()}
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


def as_array(rows: Any, shape: tuple[int, ...] | None = None) -> np.ndarray | None:
    """JSON rows (nulls for gaps) as a float array, NaN in the gaps; None when absent or not of ``shape``."""
    if rows is None:
        return None
    if isinstance(rows, np.ndarray):
        array = rows.astype(float)
    else:
        try:
            array = np.array(_nulls_to_nan(rows), dtype=float)
        except (TypeError, ValueError):
            return None
    if shape is not None and array.shape != shape:
        return None
    return array


def _nulls_to_nan(value: Any) -> Any:
    if value is None:
        return np.nan
    if isinstance(value, list):
        return [_nulls_to_nan(v) for v in value]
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

    @classmethod
    def from_dict(cls, stats: Mapping[str, Any] | None) -> "SolveStats":
        stats = dict(stats or {})
        known = {f.name for f in dataclasses.fields(cls)} - {"extra"}
        values = {key: stats.pop(key) for key in list(stats) if key in known}
        values.setdefault("iterations", 0)
        for key in ("solve_seconds", "total_seconds"):
            values[key] = float(values.get(key) or 0.0)
        for key in ("n_variables", "n_constraints"):
            values[key] = int(values.get(key) or 0)
        return cls(**values, extra=stats)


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
    activations: np.ndarray | None
    tendon_forces: np.ndarray | None
    fiber_lengths: np.ndarray | None
    fiber_velocities: np.ndarray | None
    reserve_torques: np.ndarray | None
    muscle_torques: np.ndarray | None
    stats: SolveStats
    settings: dict[str, Any]
    objective_unit: str = ""
    #: One sentence on how the solve ended (the reason when it did not converge).
    message: str = ""
    #: Per point and muscle, the passive fiber force along the tendon (N), where the method models it.
    passive_forces: np.ndarray | None = None
    warnings: tuple[str, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)
    #: Dynamic methods: the static-optimization solution they started from, at the same points. The
    #: trust report compares with it, so that it needs no second static solve; not part of ``to_dict()``.
    static_reference: "Result | None" = None

    @property
    def converged(self) -> bool:
        return self.status is SolveStatus.CONVERGED

    @property
    def rigid_tendon(self) -> bool:
        """Whether the tendons were rigid (``static``, or ``tendon: rigid``)."""
        return self.settings.get("tendon") == "rigid"

    def names(self, column: Column) -> list[str]:
        """The muscles or dofs a column's second axis runs over."""
        return self.muscles if column.over == "muscles" else self.dofs

    def column(self, key: str) -> np.ndarray | None:
        """The [points, muscles or dofs] array of a column (None where the method has none)."""
        return getattr(self, key)

    def to_dict(self, arrays: bool = False) -> dict[str, Any]:
        """The JSON form served by the API and written by the CLI (``arrays``: float arrays kept, see
        :func:`jsonable`)."""
        out: dict[str, Any] = {"method": self.method, "status": self.status.value, "converged": self.converged,
                               "message": self.message, "solver_status": self.solver_status,
                               "objective": self.objective, "objective_unit": self.objective_unit, "time": self.time,
                               "dofs": list(self.dofs), "muscles": list(self.muscles)}
        out.update({key: self.column(key) for key in COLUMN_KEYS})
        out.update({"stats": self.stats.to_dict(), "settings": self.settings, "warnings": list(self.warnings)})
        out.update(self.extra)
        return jsonable(out, arrays)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Result":
        """A result from its JSON form (``to_dict``), keeping unknown top-level keys in ``extra``."""
        time = as_array(data.get("time") or [])
        time = np.zeros(0) if time is None else time.reshape(-1)
        dofs, muscles = [str(d) for d in data.get("dofs") or []], [str(m) for m in data.get("muscles") or []]
        widths = {"muscles": len(muscles), "dofs": len(dofs)}
        columns = {c.key: as_array(data.get(c.key), (time.size, widths[c.over])) for c in COLUMNS}
        status = data.get("status")
        objective = data.get("objective")
        return cls(
            method=str(data.get("method", "")),
            status=SolveStatus(status) if status in SolveStatus._value2member_map_ else SolveStatus.ERROR,
            solver_status=str(data.get("solver_status") or ""),
            objective=float("nan") if objective is None else float(objective),
            time=time, dofs=dofs, muscles=muscles,
            stats=SolveStats.from_dict(data.get("stats")),
            settings=dict(data.get("settings") or {}),
            objective_unit=str(data.get("objective_unit") or ""),
            message=str(data.get("message") or ""),
            warnings=tuple(data.get("warnings") or ()),
            extra={k: v for k, v in data.items() if k not in FIELD_KEYS and k not in COLUMN_KEYS},
            **columns,
        )
