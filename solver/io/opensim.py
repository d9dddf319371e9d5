"""Build a gait-data problem (schema ``muscle-redundancy/gait-data@1``) from OpenSim files.

``import_problem(model, ik, id, ...)`` reads a model (``.osim``), its inverse kinematics (``.mot``) and
inverse dynamics (``.sto``) with OpenSim's own readers, poses the model at every IK frame with every
IK coordinate, and returns muscle-tendon lengths (path lengths), moment arms (``computeMomentArm``,
exactly 0 for a pair the muscle does not cross), the muscles' parameters and the ID generalized forces
(``<dof>_moment``, or ``<dof>_force`` for a translational dof) interpolated linearly to the IK times.

This is the only module that imports ``opensim``, and only inside functions: without the optional
extra (``pip install '.[opensim]'``) the rest of the solver works and the importer raises
:class:`OpenSimUnavailableError`. OpenSim's wheel bundles its own build of CasADi under the casadi
wheel's library name, so the two cannot load in one process (whichever comes second fails with
"undefined symbol"); ``import_problem`` therefore runs OpenSim in a fresh interpreter by default
(``python -m solver.opensim_import REQUEST.json OUTCOME.json``) and re-raises its errors here.

Bad input raises :class:`ProblemError` whose field is the input (``model``, ``ik``, ``id``, ``dofs``,
``side``, ``start``, ``end``, ``muscles``) and whose reason names the file, the column or the muscle.
What the importer had to assume (a coordinate missing from the IK file, a locked or clamped one, a
header with no ``inDegrees`` line) is listed in the problem's ``metadata.import_warnings``.
"""

from __future__ import annotations

import difflib
import json
import math
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Sequence

import numpy as np

from ..model.problem import SCHEMA, GaitData, ProblemError
from .sto import cell_text, first_non_finite, read_header

#: The usual sagittal dofs chosen by ``side``, in the shared files' order (``_r`` then ``_l`` for both).
SIDE_DOFS = ("hip_flexion", "knee_angle", "ankle_angle")
SIDES = {"r": ("r",), "l": ("l",), "both": ("r", "l")}
#: A muscle is selected by default when |moment arm| about a chosen dof exceeds this at some frame (m).
MOMENT_ARM_THRESHOLD = 1e-4
#: A muscle-dof pair whose |moment arm| stays below this at every frame is not crossed: stored as 0 (m).
CROSSING_TOLERANCE = 1e-10
#: IK and ID times this close count as the same instant (OpenSim's ID times drift by about 1e-6 s).
TIME_TOLERANCE = 1e-5
#: The ID column suffixes tried for a dof: rotational generalized forces, then translational ones.
TORQUE_SUFFIXES = ("_moment", "_force")
INSTALL_HINT = "pip install '.[opensim]'"
#: How a fresh interpreter runs the import, and the folder that holds the ``solver`` package.
MODULE = "solver.io.opensim"
PACKAGE_ROOT = Path(__file__).resolve().parents[1]
#: Bound on one isolated import (s); the 92-muscle gait2392, both legs, takes about 3 s.
DEFAULT_TIMEOUT = 600.0


class OpenSimUnavailableError(ImportError):
    """OpenSim's Python package is missing (the optional extra ``opensim``) or cannot load here."""


def load_opensim() -> ModuleType:
    """The ``opensim`` module, quiet (see :func:`_silence`), or an error saying how to install it."""
    try:
        import opensim
    except ImportError as exc:
        if "casadi" in sys.modules and "undefined symbol" in str(exc):
            raise OpenSimUnavailableError(
                "OpenSim cannot load in a process that has loaded casadi: its wheel ships another build of "
                "libcasadi under the same name (libcasadi.so.3.7); run the import with isolate=True "
                f"(a fresh interpreter). The import failed with: {exc}") from exc
        raise OpenSimUnavailableError(
            f"importing OpenSim files needs OpenSim's Python package (opensim>=4.6,<5): {INSTALL_HINT} "
            f"(or pip install 'opensim>=4.6,<5'); the import failed with: {exc}") from exc
    _silence(opensim)
    return opensim


def _silence(osim: ModuleType) -> None:
    """Log errors only, and to no file: OpenSim logs to stdout (which a CLI's JSON output shares), warns
    about display meshes (.vtp) that play no part in the geometry, and would write ``opensim.log`` into
    the working directory. Restoring the level later would itself log, so it is left so."""
    osim.Logger.removeFileSink()
    osim.Logger.setLevelString("Error")


@dataclass(frozen=True)
class Table:
    """A time table read by OpenSim: labels, times [N], values [N, C] and its ``inDegrees`` header."""

    path: str
    labels: list[str]
    time: np.ndarray
    values: np.ndarray
    in_degrees: bool | None  # None: the header has no inDegrees line (old SIMM-style files)

    def column(self, label: str) -> np.ndarray:
        """One column by label."""
        return self.values[:, self.labels.index(label)]


def _existing(path: str | Path, role: str) -> str:
    """The path as text, or a ProblemError when no such file exists."""
    if not Path(path).is_file():
        raise ProblemError(role, f"{path}: no such file")
    return str(path)


def read_table(osim: ModuleType, path: str | Path, role: str) -> Table:
    """Read a ``.mot``/``.sto`` file with OpenSim's TimeSeriesTable (which also reads SIMM headers).

    The header is checked first: OpenSim 4.6's reader loops forever on some files with no ``endheader``.
    """
    source = _existing(path, role)
    try:
        read_header(source)
    except ProblemError as exc:
        raise ProblemError(role, f"{source}: {exc.reason}") from None
    try:
        table = osim.TimeSeriesTable(source)
    except RuntimeError as exc:
        raise ProblemError(role, f"{source}: OpenSim cannot read it as a table: {str(exc).strip()}") from None
    in_degrees = (table.getTableMetaDataAsString("inDegrees").strip().lower() == "yes"
                  if table.hasTableMetaDataKey("inDegrees") else None)
    time = np.array(table.getIndependentColumn(), dtype=float)
    values = table.getMatrix().to_numpy().reshape(len(time), table.getNumColumns())
    labels = list(table.getColumnLabels())
    check_finite(role, source, labels, time, values)
    if len(time) < 2 or np.any(np.diff(time) <= 0):
        raise ProblemError(role, f"{source}: the time column must hold at least 2 strictly increasing times")
    return Table(source, labels, time, values, in_degrees)


def check_finite(role: str, source: str, labels: list[str], time: np.ndarray, values: np.ndarray) -> None:
    """ProblemError on the role naming the first value that is not a finite number (OpenSim reads ``abc``, ``inf``
    and ``nan`` alike as NaN) by column, row and time, quoting the file's own text of it."""
    reason = first_non_finite(["time", *labels], np.column_stack([time, values]),
                              lambda row, column: cell_text(source, row, column))
    if reason is not None:
        raise ProblemError(role, f"{source}: {reason}")


def _load_model(osim: ModuleType, path: str | Path) -> tuple[Any, Any]:
    """The model and its initialized default state."""
    source = _existing(path, "model")
    try:
        model = osim.Model(source)
        state = model.initSystem()
    except RuntimeError as exc:
        raise ProblemError("model", f"{source}: OpenSim cannot load the model: {str(exc).strip()}") from None
    return model, state


def _close(name: str, known: Sequence[str]) -> str:
    """A 'did you mean' hint for an unknown name."""
    matches = difflib.get_close_matches(name, known, n=3)
    return f"; did you mean {', '.join(map(repr, matches))}?" if matches else ""


def choose_dofs(coordinates: Sequence[str], model: str, dofs: Sequence[str] | None = None,
                side: str | None = None) -> list[str]:
    """The chosen coordinate names: given by name, or the hip, knee and ankle of a side."""
    if dofs is not None and side is not None:
        raise ProblemError("side", "choose the dofs by name or by side, not both")
    if side is not None:
        if side not in SIDES:
            raise ProblemError("side", f"must be one of {', '.join(SIDES)}; got {side!r}")
        dofs = [f"{dof}_{s}" for s in SIDES[side] for dof in SIDE_DOFS]
    if not dofs:
        raise ProblemError("dofs", "choose at least one dof by name, or a side ('r', 'l' or 'both')")
    dofs = [str(d) for d in dofs]
    for dof in dofs:
        if dof not in coordinates:
            raise ProblemError("dofs", f"{dof!r} is not a coordinate of {model}{_close(dof, coordinates)}")
    if len(set(dofs)) != len(dofs):
        raise ProblemError("dofs", f"names a dof twice: {dofs}")
    return dofs


def _ik_columns(labels: Sequence[str]) -> dict[str, int]:
    """IK column index per coordinate name; state paths (``/jointset/j/q/value``) count as ``q``."""
    columns = {}
    for index, label in enumerate(labels):
        parts = label.split("/")
        name = parts[-2] if label.startswith("/") and len(parts) > 2 and parts[-1] == "value" else label
        columns.setdefault(name, index)
    return columns


def frame_indices(ik: Table, id_table: Table, start: float | None = None, end: float | None = None) -> np.ndarray:
    """The IK frames inside both files' time ranges and the requested window (TIME_TOLERANCE slack)."""
    low, high = max(ik.time[0], id_table.time[0]), min(ik.time[-1], id_table.time[-1])
    span = (f"{ik.path} covers {ik.time[0]:g}-{ik.time[-1]:g} s and {id_table.path} "
            f"{id_table.time[0]:g}-{id_table.time[-1]:g} s")
    if low > high + TIME_TOLERANCE:
        raise ProblemError("id", f"the IK and ID times do not overlap: {span}")
    for field, value in (("start", start), ("end", end)):
        if value is not None and not low - TIME_TOLERANCE <= value <= high + TIME_TOLERANCE:
            raise ProblemError(field, f"{value:g} s is outside the data: {span}; both cover {low:g}-{high:g} s")
    if start is not None and end is not None and end <= start:
        raise ProblemError("end", f"must be after start ({start:g} s), got {end:g} s")
    first = low if start is None else max(low, start)
    last = high if end is None else min(high, end)
    frames = np.flatnonzero((ik.time >= first - TIME_TOLERANCE) & (ik.time <= last + TIME_TOLERANCE))
    if frames.size == 0:
        raise ProblemError("start", f"no frame of {ik.path} lies in {first:g}-{last:g} s")
    return frames


def torque_labels(id_table: Table, dofs: Sequence[str]) -> list[str]:
    """The ID column of each dof: ``<dof>_moment``, else ``<dof>_force``; ProblemError naming the file."""
    labels = []
    for dof in dofs:
        label = next((dof + s for s in TORQUE_SUFFIXES if dof + s in id_table.labels), None)
        if label is None:
            raise ProblemError("id", f"{id_table.path} has no column '{dof}_moment' (or '{dof}_force') "
                                     f"for the dof {dof!r}")
        labels.append(label)
    return labels


def interpolate_torques(id_table: Table, dofs: Sequence[str], times: np.ndarray) -> np.ndarray:
    """ID generalized forces [N, D] of the dofs, linearly interpolated to the given times (held at the ends)."""
    return np.column_stack([np.interp(times, id_table.time, id_table.column(label))
                            for label in torque_labels(id_table, dofs)])


def _ik_values(osim: ModuleType, coordinate: Any, ik: Table, column: int, frames: np.ndarray) -> np.ndarray:
    """One coordinate's IK values in model units: degrees to rad for rotational ones unless inDegrees=no."""
    values = ik.values[frames, column]
    rotational = coordinate.getMotionType() == osim.Coordinate.Rotational
    return np.deg2rad(values) if rotational and ik.in_degrees is not False else values


def _coordinate_values(osim: ModuleType, coordinate: Any, state: Any, ik: Table, columns: dict[str, int],
                       frames: np.ndarray, warnings: list[str]) -> np.ndarray:
    """A coordinate's values at the frames: IK, or its default when missing or locked; clamped to range."""
    name, default = coordinate.getName(), coordinate.getDefaultValue()
    if name not in columns:
        warnings.append(f"coordinate {name!r} is not in {ik.path}; it stays at its default value {default:g}")
        return np.full(frames.size, default)
    values = _ik_values(osim, coordinate, ik, columns[name], frames)
    if coordinate.getLocked(state):
        if np.any(np.abs(values - default) > 1e-9):
            warnings.append(f"coordinate {name!r} is locked in the model; its value {default:g} was kept, "
                            f"not the differing values of {ik.path}")
        return np.full(frames.size, default)
    low, high = coordinate.getRangeMin(), coordinate.getRangeMax()
    outside = (values < low) | (values > high)
    if coordinate.getClamped(state) and np.any(outside):
        warnings.append(f"coordinate {name!r} is clamped to [{low:g}, {high:g}]; {int(outside.sum())} frame(s) "
                        f"of {ik.path} outside that range were clamped")
        values = np.clip(values, low, high)
    return values


@dataclass(frozen=True)
class Posing:
    """Sets a model's coordinates frame by frame (assembling when it has enforced constraints)."""

    model: Any
    state: Any
    coordinates: list[Any]
    values: np.ndarray  # [N, all coordinates], model units

    def pose(self, frame: int) -> None:
        """Pose the model at one frame and realize positions."""
        for coordinate, value in zip(self.coordinates, self.values[frame]):
            if not coordinate.getLocked(self.state):
                coordinate.setValue(self.state, float(value), False)
        if _has_constraints(self.model, self.state):
            self.model.assemble(self.state)
        self.model.realizePosition(self.state)


def _has_constraints(model: Any, state: Any) -> bool:
    """True when any kinematic constraint is enforced (then poses are assembled)."""
    constraints = model.getConstraintSet()
    return any(constraints.get(i).isEnforced(state) for i in range(constraints.getSize()))


def _posing(osim: ModuleType, model: Any, state: Any, ik: Table, frames: np.ndarray,
            warnings: list[str]) -> Posing:
    """Every coordinate's values at the chosen frames, ready to pose the model."""
    if ik.in_degrees is None:
        warnings.append(f"{ik.path} has no inDegrees header line; its angles were read as degrees "
                        "(OpenSim's convention for such files)")
    coordinates = _coordinates(model)
    columns = _ik_columns(ik.labels)
    values = np.column_stack([_coordinate_values(osim, c, state, ik, columns, frames, warnings)
                              for c in coordinates])
    return Posing(model, state, coordinates, values)


def _coordinates(model: Any) -> list[Any]:
    """The model's coordinates in model order."""
    coordinate_set = model.getCoordinateSet()
    return [coordinate_set.get(i) for i in range(coordinate_set.getSize())]


def _muscles(model: Any) -> list[Any]:
    """The model's muscles in model order."""
    muscle_set = model.getMuscles()
    return [muscle_set.get(i) for i in range(muscle_set.getSize())]


def candidate_muscles(model: Any, model_path: str, names: Sequence[str] | None) -> list[Any]:
    """Every muscle of the model, or the named ones in the given order (ProblemError for unknown names)."""
    muscles = _muscles(model)
    if names is None:
        return muscles
    by_name = {m.getName(): m for m in muscles}
    names = [str(n) for n in names]
    for name in names:
        if name not in by_name:
            raise ProblemError("muscles", f"{name!r} is not a muscle of {model_path}{_close(name, list(by_name))}")
    if len(set(names)) != len(names) or not names:
        raise ProblemError("muscles", f"must name each muscle once, got {names}")
    return [by_name[n] for n in names]


def measure(posing: Posing, muscles: Sequence[Any], dofs: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint values [N, D], path lengths [N, M] and moment arms [N, D, M] at every frame."""
    coordinates = [posing.model.getCoordinateSet().get(d) for d in dofs]
    n = posing.values.shape[0]
    angles, lengths = np.zeros((n, len(dofs))), np.zeros((n, len(muscles)))
    arms = np.zeros((n, len(dofs), len(muscles)))
    for k in range(n):
        posing.pose(k)
        angles[k] = [c.getValue(posing.state) for c in coordinates]
        for m, muscle in enumerate(muscles):
            lengths[k, m] = muscle.getLength(posing.state)
            arms[k, :, m] = [muscle.computeMomentArm(posing.state, c) for c in coordinates]
    crossed = np.any(np.abs(arms) > CROSSING_TOLERANCE, axis=0)
    return angles, lengths, np.where(crossed[None], arms, 0.0)


def select_muscles(arms: np.ndarray, dofs: Sequence[str], model_path: str) -> np.ndarray:
    """Indices of the muscles with |moment arm| > MOMENT_ARM_THRESHOLD about a chosen dof at some frame."""
    chosen = np.flatnonzero(np.any(np.abs(arms) > MOMENT_ARM_THRESHOLD, axis=(0, 1)))
    if chosen.size == 0:
        raise ProblemError("muscles", f"no muscle of {model_path} has a moment arm above "
                                      f"{MOMENT_ARM_THRESHOLD:g} m about {list(dofs)}")
    return chosen


def muscle_parameters(muscle: Any) -> dict[str, Any]:
    """The Hill parameters of one muscle as stored in the model (SI units, rad)."""
    return {
        "name": muscle.getName(),
        "max_isometric_force": muscle.getMaxIsometricForce(),
        "optimal_fiber_length": muscle.getOptimalFiberLength(),
        "tendon_slack_length": muscle.getTendonSlackLength(),
        "pennation_angle_at_optimal": muscle.getPennationAngleAtOptimalFiberLength(),
        "max_contraction_velocity": muscle.getMaxContractionVelocity(),
    }


@dataclass(frozen=True)
class Inputs:
    """The loaded files and the validated choices of one import."""

    osim: ModuleType
    model_path: str
    model: Any
    state: Any
    ik: Table
    id: Table
    dofs: list[str]
    frames: np.ndarray
    muscles: list[Any]
    muscles_given: bool


def load_inputs(model: str | Path, ik: str | Path, id_path: str | Path, dofs: Sequence[str] | None,
                side: str | None, start: float | None, end: float | None,
                muscles: Sequence[str] | None) -> Inputs:
    """Read the three files and check the dofs, the time window and the muscles against them."""
    osim = load_opensim()
    osim_model, state = _load_model(osim, model)
    ik_table, id_table = read_table(osim, ik, "ik"), read_table(osim, id_path, "id")
    chosen = choose_dofs([c.getName() for c in _coordinates(osim_model)], str(model), dofs, side)
    missing = [d for d in chosen if d not in _ik_columns(ik_table.labels)]
    if missing:
        raise ProblemError("ik", f"{ik_table.path} has no column for the chosen dof {missing[0]!r}")
    frames = frame_indices(ik_table, id_table, start, end)
    torque_labels(id_table, chosen)
    return Inputs(osim, str(model), osim_model, state, ik_table, id_table, chosen, frames,
                  candidate_muscles(osim_model, str(model), muscles), muscles is not None)


def _description(model: str, dofs: Sequence[str], n_muscles: int, time: np.ndarray) -> str:
    """One sentence saying what was imported."""
    return (f"Imported from {Path(model).name} with OpenSim: {', '.join(dofs)}, {n_muscles} muscles, "
            f"{time.size} IK frames from {time[0]:g} to {time[-1]:g} s.")


def _problem(inputs: Inputs, name: str, warnings: list[str]) -> dict[str, Any]:
    """Pose, measure, select the muscles and lay the problem out in the gait-data schema."""
    time = inputs.ik.time[inputs.frames]
    posing = _posing(inputs.osim, inputs.model, inputs.state, inputs.ik, inputs.frames, warnings)
    angles, lengths, arms = measure(posing, inputs.muscles, inputs.dofs)
    keep = (np.arange(len(inputs.muscles)) if inputs.muscles_given
            else select_muscles(arms, inputs.dofs, inputs.model_path))
    return {
        "schema": SCHEMA,
        "name": name,
        "description": _description(inputs.model_path, inputs.dofs, keep.size, time),
        "source": {"model": Path(inputs.model_path).name, "ik": Path(inputs.ik.path).name,
                   "id": Path(inputs.id.path).name, "computed_with": f"OpenSim {inputs.osim.__version__}"},
        "time": time.tolist(),
        "dofs": list(inputs.dofs),
        "joint_angles": angles.tolist(),
        "joint_torques": interpolate_torques(inputs.id, inputs.dofs, time).tolist(),
        "muscles": [muscle_parameters(inputs.muscles[i]) for i in keep],
        "muscle_tendon_lengths": lengths[:, keep].tolist(),
        "moment_arms": arms[:, :, keep].tolist(),
        "metadata": {"import_warnings": warnings, "body_mass": model_mass(inputs.model), "muscle_selection": (
            "given" if inputs.muscles_given else f"|moment arm| > {MOMENT_ARM_THRESHOLD:g} m about a chosen dof")},
    }


def model_mass(model: Any) -> float:
    """The model's total mass (kg): the sum of its bodies' masses (what the metabolic rates per kg divide by)."""
    bodies = model.getBodySet()
    return float(sum(bodies.get(i).getMass() for i in range(bodies.getSize())))


def _seconds(field: str, value: Any) -> float | None:
    """A window bound as a float (s), or None; ProblemError naming the field otherwise."""
    if value is None:
        return None
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        raise ProblemError(field, f"must be a time in s, got {value!r}") from None
    if not math.isfinite(seconds):
        raise ProblemError(field, f"must be a finite time in s, got {value!r}")
    return seconds


def _names(values: str | Sequence[str] | None) -> list[str] | None:
    """A list of names; a lone string is one name (not a sequence of letters)."""
    if values is None:
        return None
    return [values] if isinstance(values, str) else [str(v) for v in values]


def _request(model: str | Path, ik: str | Path, id_path: str | Path, dofs: Sequence[str] | None,
             side: str | None, start: float | None, end: float | None, muscles: Sequence[str] | None,
             name: str | None) -> dict[str, Any]:
    """The import's arguments as plain JSON data (what a fresh interpreter is handed)."""
    return {"model": str(model), "ik": str(ik), "id": str(id_path), "dofs": _names(dofs), "side": side,
            "start": _seconds("start", start), "end": _seconds("end", end), "muscles": _names(muscles),
            "name": name}


def _import_here(request: dict[str, Any]) -> dict[str, Any]:
    """The import in this process (OpenSim loaded here)."""
    inputs = load_inputs(request["model"], request["ik"], request["id"], request["dofs"], request["side"],
                         request["start"], request["end"], request["muscles"])
    problem = _problem(inputs, request["name"] or Path(request["ik"]).stem, [])
    GaitData.from_dict(problem)
    return problem


def run_fresh_python(arguments: Sequence[str], timeout: float | None = None) -> subprocess.CompletedProcess:
    """Run ``python <arguments>`` in a new interpreter that imports this same ``solver`` package."""
    paths = [str(PACKAGE_ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]
    return subprocess.run([sys.executable, *arguments], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONPATH": os.pathsep.join(paths)}, check=False)


def run_isolated(module: str, request: dict[str, Any], timeout: float | None, what: str) -> dict[str, Any]:
    """``python -m module REQUEST.json OUTCOME.json`` in a fresh interpreter; the outcome, its errors raised here
    (ProblemError, OpenSimUnavailableError; TimeoutError, RuntimeError when the process itself fails)."""
    with tempfile.TemporaryDirectory(prefix="mrs-opensim-") as folder:
        request_path, outcome_path = Path(folder, "request.json"), Path(folder, "outcome.json")
        request_path.write_text(json.dumps(request))
        try:
            done = run_fresh_python(["-m", module, str(request_path), str(outcome_path)], timeout)
        except subprocess.TimeoutExpired:
            raise TimeoutError(f"{what} did not finish within {timeout:g} s") from None
        if not outcome_path.exists():
            raise RuntimeError(f"{what} ended with code {done.returncode}: {done.stderr.strip()[-2000:]}")
        outcome = json.loads(outcome_path.read_text())
    if outcome.get("error") == "ProblemError":
        raise ProblemError(outcome["field"], outcome["reason"])
    if outcome.get("error"):
        raise OpenSimUnavailableError(outcome["message"])
    return outcome


def answer(handler: Any, request_path: str, outcome_path: str) -> int:
    """The fresh interpreter's side of :func:`run_isolated`: run ``handler(request)`` and write
    ``{"value": ...}`` or the error as JSON."""
    try:
        outcome: dict[str, Any] = {"value": handler(json.loads(Path(request_path).read_text()))}
    except ProblemError as exc:
        outcome = {"error": "ProblemError", "field": exc.field, "reason": exc.reason}
    except OpenSimUnavailableError as exc:
        outcome = {"error": "OpenSimUnavailableError", "message": str(exc)}
    Path(outcome_path).write_text(json.dumps(outcome))
    return 0


def import_problem(model: str | Path, ik: str | Path, id: str | Path, *,  # noqa: A002 (the ID file)
                   dofs: Sequence[str] | None = None, side: str | None = None, start: float | None = None,
                   end: float | None = None, muscles: Sequence[str] | None = None, name: str | None = None,
                   isolate: bool = True, timeout: float | None = DEFAULT_TIMEOUT) -> dict[str, Any]:
    """A gait-data problem from an OpenSim model, IK (.mot) and ID (.sto), checked by GaitData.from_dict.

    Choose ``dofs`` by coordinate name or ``side`` (``r``, ``l``, ``both``: hip_flexion, knee_angle,
    ankle_angle, ``_r`` first); ``start``/``end`` (s) narrow the IK-ID overlap; ``muscles`` lists the
    muscles (default: those with |r| > 1e-4 m about a chosen dof at some frame, in model order).
    ``isolate`` (default) runs OpenSim in a fresh interpreter, because OpenSim and casadi cannot share a
    process; ``timeout`` (s, None for none) bounds that process. ``isolate=False`` loads OpenSim here.
    """
    request = _request(model, ik, id, dofs, side, start, end, muscles, name)
    if not isolate:
        return _import_here(request)
    return run_isolated(MODULE, request, timeout, "the OpenSim import")["value"]


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(f"usage: python -m {MODULE} REQUEST.json OUTCOME.json (import_problem's fresh interpreter)")
    sys.exit(answer(_import_here, sys.argv[1], sys.argv[2]))
