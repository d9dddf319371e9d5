"""The checked solver input: gait data (schema ``muscle-redundancy/gait-data@1``) as frozen dataclasses.

``GaitData.from_dict`` is the single place where a problem object is validated; every
violation raises :class:`ProblemError` naming the offending field (a JSON-path-like string)
and the reason, so the CLI and the HTTP API can report it without a traceback.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from .checks import finite_array, number
from .errors import ProblemError
from .limits import MAX_DOFS, MAX_FRAMES, MAX_MUSCLES, MIN_FRAMES, SCHEMA
from .measurements import EmgBlock, UltrasoundBlock, parse_emg, parse_ultrasound

REQUIRED_KEYS = ("time", "dofs", "joint_torques", "muscles", "muscle_tendon_lengths", "moment_arms")
MUSCLE_REQUIRED_KEYS = (
    "name",
    "max_isometric_force",
    "optimal_fiber_length",
    "tendon_slack_length",
    "pennation_angle_at_optimal",
)
#: Optional per-muscle keys and their defaults.
MUSCLE_OPTIONAL_KEYS = {"max_contraction_velocity": 10.0, "tendon_stiffness": 35.0}
#: Descriptive top-level keys that are accepted and carried along but not needed by every method.
KNOWN_EXTRA_KEYS = (
    "schema",
    "name",
    "description",
    "source",
    "joint_angles",
    "joint_velocities",
    "joint_accelerations",
    "gait_events",
    "planar_leg",
    "metadata",
    "emg",
    "ultrasound",
)


@dataclass(frozen=True)
class MuscleParameters:
    """Hill-model parameters of one muscle-tendon unit (SI units, angles in rad)."""

    name: str
    max_isometric_force: float
    optimal_fiber_length: float
    tendon_slack_length: float
    pennation_angle_at_optimal: float
    max_contraction_velocity: float = 10.0  # optimal fiber lengths per second
    tendon_stiffness: float = 35.0  # kT of the DeGroote-Fregly tendon curve


@dataclass(frozen=True, eq=False)
class GaitData:
    """Inverse-dynamics torques and muscle-tendon geometry over a time window.

    Arrays: ``time`` [N], ``joint_torques`` [N, D], ``muscle_tendon_lengths`` [N, M],
    ``moment_arms`` [N, D, M] with the redundancy equation sum_m r[t,d,m] F_m = tau[t,d].
    """

    time: np.ndarray
    dofs: tuple[str, ...]
    joint_torques: np.ndarray
    muscles: tuple[MuscleParameters, ...]
    muscle_tendon_lengths: np.ndarray
    moment_arms: np.ndarray
    name: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)
    #: The plausibility warnings, once checked (None: not checked yet; see ``methods.checked``).
    warnings: tuple[str, ...] | None = None
    #: Measured EMG and ultrasound fiber lengths (see :mod:`solver.model.measurements`), when the problem has them.
    emg: EmgBlock | None = None
    ultrasound: UltrasoundBlock | None = None

    @property
    def n_frames(self) -> int:
        return int(self.time.shape[0])

    @property
    def n_dofs(self) -> int:
        return len(self.dofs)

    @property
    def n_muscles(self) -> int:
        return len(self.muscles)

    @property
    def muscle_names(self) -> list[str]:
        return [m.name for m in self.muscles]

    def muscle_array(self, attribute: str) -> np.ndarray:
        """One parameter of every muscle as an array [M]."""
        return np.array([getattr(m, attribute) for m in self.muscles], dtype=float)

    def crossing_pattern(self) -> np.ndarray:
        """Boolean [D, M]: True where the moment arm is nonzero in at least one frame."""
        return np.any(self.moment_arms != 0.0, axis=0)

    @classmethod
    def from_dict(cls, data: Any) -> "GaitData":
        """Validate a gait-data object (as parsed from JSON) and build the dataclass."""
        return _parse(data)


def _array(data: Mapping[str, Any], key: str, shape: tuple[int, ...]) -> np.ndarray:
    """``data[key]`` as a finite float array of ``shape``, the first bad element named in the error."""
    return finite_array(data[key], key, shape)


def _parse_muscle(raw: Any, index: int) -> MuscleParameters:
    path = f"muscles[{index}]"
    if not isinstance(raw, dict):
        raise ProblemError(path, "must be an object with the muscle's parameters")
    known = MUSCLE_REQUIRED_KEYS + tuple(MUSCLE_OPTIONAL_KEYS)
    for key in raw:  # as for the top-level keys: an unknown key is usually a misspelling
        if key not in known:
            close = difflib.get_close_matches(str(key), known, n=1)
            hint = f"did you mean {close[0]!r}?" if close else f"known keys: {', '.join(known)}"
            raise ProblemError(f"{path}.{key}", f"is not a key of a muscle; {hint}")
    for key in MUSCLE_REQUIRED_KEYS:
        if key not in raw:
            raise ProblemError(f"{path}.{key}", "is required")
    name = raw["name"]
    if not isinstance(name, str) or not name.strip():
        raise ProblemError(f"{path}.name", "must be a non-empty string")
    values: dict[str, float] = {}
    for key in MUSCLE_REQUIRED_KEYS[1:] + tuple(MUSCLE_OPTIONAL_KEYS):
        if key in raw:
            values[key] = number(raw[key], f"{path}.{key}")
        elif key in MUSCLE_OPTIONAL_KEYS:
            values[key] = MUSCLE_OPTIONAL_KEYS[key]
    for key in ("max_isometric_force", "optimal_fiber_length", "tendon_slack_length",
                "max_contraction_velocity", "tendon_stiffness"):
        if values[key] <= 0:
            raise ProblemError(f"{path}.{key}", f"must be positive, got {values[key]:g}")
    alpha0 = values["pennation_angle_at_optimal"]
    if not 0.0 <= alpha0 < math.pi / 2 - 1e-3:
        raise ProblemError(f"{path}.pennation_angle_at_optimal", f"must lie in [0, pi/2) rad, got {alpha0:g}")
    return MuscleParameters(name=name, **values)


def _check_keys(data: Any) -> None:
    """A JSON object of the schema with every required key; an unknown key is refused with a suggestion."""
    if not isinstance(data, dict):
        raise ProblemError("problem", "must be a JSON object with the gait data")
    schema = data.get("schema")
    if schema is not None and schema != SCHEMA:
        raise ProblemError("schema", f"unsupported schema {schema!r}; expected {SCHEMA!r}")
    for key in data:  # an unknown key is usually a misspelling
        if key not in REQUIRED_KEYS and key not in KNOWN_EXTRA_KEYS:
            known = REQUIRED_KEYS + KNOWN_EXTRA_KEYS
            close = difflib.get_close_matches(key, known, n=1)
            hint = f"did you mean {close[0]!r}?" if close else f"known keys: {', '.join(known)}"
            raise ProblemError(key if key.strip() else "problem", f"{key!r} is not a key of gait data; {hint}")
    for key in REQUIRED_KEYS:
        if key not in data:
            raise ProblemError(key, "is required")


def _parse_time(data: Mapping[str, Any]) -> np.ndarray:
    """Strictly increasing frame times (s), MIN_FRAMES to MAX_FRAMES of them."""
    time_raw = data["time"]
    if not isinstance(time_raw, list):
        raise ProblemError("time", "must be a list of numbers (s)")
    n_frames = len(time_raw)
    if n_frames < MIN_FRAMES:
        raise ProblemError("time", f"needs at least {MIN_FRAMES} frames, got {n_frames}")
    if n_frames > MAX_FRAMES:
        raise ProblemError("time", f"has {n_frames} frames; the limit is {MAX_FRAMES}")
    time = _array(data, "time", (n_frames,))
    steps = np.diff(time)
    if np.any(steps <= 0):
        raise ProblemError(f"time[{int(np.argmax(steps <= 0)) + 1}]", "must be strictly increasing")
    return time


def _parse_names(value: Any, key: str, what: str, limit: int) -> list[str]:
    """A non-empty list of unique, non-empty names."""
    if not isinstance(value, list) or not value:
        raise ProblemError(key, f"must be a non-empty list of {what}")
    if len(value) > limit:
        raise ProblemError(key, f"has {len(value)} entries; the limit is {limit}")
    for i, name in enumerate(value):
        if not isinstance(name, str) or not name:
            raise ProblemError(f"{key}[{i}]", "must be a non-empty string")
    if len(set(value)) != len(value):
        raise ProblemError(key, "names must be unique")
    return list(value)


def _parse_muscles(data: Mapping[str, Any]) -> tuple[MuscleParameters, ...]:
    muscles_raw = data["muscles"]
    if not isinstance(muscles_raw, list) or not muscles_raw:
        raise ProblemError("muscles", "must be a non-empty list of muscle parameter objects")
    if len(muscles_raw) > MAX_MUSCLES:
        raise ProblemError("muscles", f"has {len(muscles_raw)} entries; the limit is {MAX_MUSCLES}")
    muscles = tuple(_parse_muscle(m, i) for i, m in enumerate(muscles_raw))
    names = [m.name for m in muscles]
    if len(set(names)) != len(names):
        raise ProblemError("muscles", "muscle names must be unique")
    return muscles


def _parse_geometry(data: Mapping[str, Any], n_frames: int, n_dofs: int, n_muscles: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint torques [N, D], muscle-tendon lengths [N, M] (positive) and moment arms [N, D, M] (under 1 m)."""
    torques = _array(data, "joint_torques", (n_frames, n_dofs))
    lengths = _array(data, "muscle_tendon_lengths", (n_frames, n_muscles))
    if np.any(lengths <= 0):
        t, m = np.argwhere(lengths <= 0)[0]
        raise ProblemError(f"muscle_tendon_lengths[{t}][{m}]", "must be positive (m)")
    moment_arms = _array(data, "moment_arms", (n_frames, n_dofs, n_muscles))
    if np.any(np.abs(moment_arms) > 1.0):
        t, d, m = np.argwhere(np.abs(moment_arms) > 1.0)[0]
        raise ProblemError(f"moment_arms[{t}][{d}][{m}]", "is larger than 1 m; moment arms are in metres")
    for key in ("joint_angles", "joint_velocities", "joint_accelerations"):  # optional, but numeric when given
        if key in data:
            _array(data, key, (n_frames, n_dofs))
    return torques, lengths, moment_arms


def _parse(data: Any) -> GaitData:
    _check_keys(data)
    time = _parse_time(data)
    dofs = _parse_names(data["dofs"], "dofs", "coordinate names", MAX_DOFS)
    muscles = _parse_muscles(data)
    torques, lengths, moment_arms = _parse_geometry(data, len(time), len(dofs), len(muscles))
    names = [m.name for m in muscles]
    emg = parse_emg(data["emg"], names) if "emg" in data else None
    ultrasound = parse_ultrasound(data["ultrasound"], names) if "ultrasound" in data else None
    name = data.get("name", "")
    return GaitData(time=time, dofs=tuple(dofs), joint_torques=torques, muscles=muscles,
                    muscle_tendon_lengths=lengths, moment_arms=moment_arms, name=name if isinstance(name, str) else "",
                    extra={k: v for k, v in data.items() if k not in REQUIRED_KEYS}, emg=emg, ultrasound=ultrasound)
