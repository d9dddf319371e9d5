"""Physical plausibility of gait data, checked before any solve (one implementation for CLI and API).

Impossible values raise :class:`ProblemError` naming the field, the muscle or dof, the time, the
value and a likely cause; borderline values become warnings carried in the result. The fiber
length here is the rigid-tendon one, lM~ = sqrt(((lMT - lTs) / lMopt)^2 + sin^2 alpha0): a
compliant tendon can only shorten it by its strain, so a value far outside [0, 3] means the
lengths, the tendon slack lengths or the units are wrong.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .problem import GaitData, ProblemError
from .slack import shortest_taut_length, slack_spans


@dataclass(frozen=True)
class Range:
    """A quantity's refused and warned ranges: outside [refuse_low, refuse_high] is an error."""

    refuse_low: float
    warn_low: float
    warn_high: float
    refuse_high: float


#: Normalized rigid-tendon fiber length lM / lMopt (below the shortest taut length the tendon goes slack instead).
FIBER_LENGTH = Range(-np.inf, 0.3, 1.8, 3.0)
#: A unit shorter than this share of its tendon slack length cannot be a slack tendon: its data are wrong.
SLACK_FLOOR = 0.5
#: |moment arm| (m): the largest in the human lower limb are below 0.1 m.
MOMENT_ARM = Range(-np.inf, -np.inf, 0.1, 0.2)
#: |joint torque| (N*m, or N for a translational dof).
JOINT_TORQUE = Range(-np.inf, -np.inf, 1000.0, 20000.0)
#: Max isometric force (N): the strongest human muscles in scaled models stay below about 10 kN.
MAX_ISOMETRIC_FORCE = Range(0.0, 1.0, 20000.0, 100000.0)
#: Optimal fiber and tendon slack lengths (m).
OPTIMAL_FIBER_LENGTH = Range(0.0, 0.005, 0.6, 2.0)
TENDON_SLACK_LENGTH = Range(0.0, 0.0005, 1.0, 3.0)
#: Max contraction velocity (optimal fiber lengths per second): models use 10; below 1 the fibers can hardly move.
MAX_CONTRACTION_VELOCITY = Range(1.0, 2.0, 20.0, 100.0)
#: Tendon stiffness kT of the DeGroote-Fregly curve (dimensionless), bounded as the option tendon_stiffness is:
#: 35 is a 4.9 % strain at the max isometric force, 5 about 36 %, 200 about 0.4 %.
TENDON_STIFFNESS = Range(1.0, 5.0, 200.0, 1000.0)
#: Frame spacing (s): no motion capture samples faster than 1 MHz; frames over 1 s apart are not gait data.
FRAME_SPACING = Range(1e-6, -np.inf, 1.0, np.inf)
#: The largest time (s) and window duration (s) on a gait lab's clock: about 11.6 days and one day.
MAX_TIME = 1e6
MAX_DURATION = 86400.0
#: |joint angle| (rad): more than a full turn at a human joint means degrees read as radians.
JOINT_ANGLE = Range(-np.inf, -np.inf, np.pi, 2 * np.pi)

UNITS_HINT = "angles in degrees read as radians, lengths in mm or cm, or the wrong model's parameters?"
PARAMETER_HINT = "check the model's muscle parameters and their units (N, m, optimal fiber lengths per second)"
TIME_HINT = "time in ms read as s, sample numbers or clock timestamps rather than seconds?"
#: The checked muscle parameters: their ranges and what else the reason says.
MUSCLE_PARAMETERS = (("max_isometric_force", MAX_ISOMETRIC_FORCE, PARAMETER_HINT),
                     ("optimal_fiber_length", OPTIMAL_FIBER_LENGTH, PARAMETER_HINT),
                     ("tendon_slack_length", TENDON_SLACK_LENGTH, PARAMETER_HINT),
                     ("max_contraction_velocity", MAX_CONTRACTION_VELOCITY, PARAMETER_HINT),
                     ("tendon_stiffness", TENDON_STIFFNESS,
                      "kT is dimensionless and bounded as the option tendon_stiffness is (35: a 4.9 % tendon strain "
                      "at the max isometric force)"))


def rigid_fiber_lengths(data: GaitData) -> np.ndarray:
    """Normalized rigid-tendon fiber lengths [N, M], signed by (lMT - lTs)."""
    lts = data.muscle_array("tendon_slack_length")
    lopt = data.muscle_array("optimal_fiber_length")
    sin_a0 = np.sin(data.muscle_array("pennation_angle_at_optimal"))
    projected = (data.muscle_tendon_lengths - lts) / lopt
    return np.sign(projected) * np.sqrt(projected ** 2 + sin_a0 ** 2)


def _first_outside(values: np.ndarray, low: float, high: float) -> tuple[int, ...] | None:
    bad = np.argwhere((values < low) | (values > high))
    return tuple(int(i) for i in bad[0]) if bad.size else None


def _refused(value: float, limits: Range) -> str | None:
    """Why a muscle parameter is impossible (not positive, below or above its refused bounds), or None."""
    if value <= 0 or value < limits.refuse_low:
        return f"below {limits.refuse_low:g}" if limits.refuse_low > 0 else "not positive"
    if value > limits.refuse_high:
        return f"above {limits.refuse_high:g}"
    return None


def _muscle_parameter_checks(data: GaitData) -> list[str]:
    """Refuse a muscle parameter outside its possible range; warn of one outside its typical range."""
    warnings = []
    for key, limits, hint in MUSCLE_PARAMETERS:
        values = data.muscle_array(key)
        for m, value in enumerate(values):
            name = data.muscle_names[m]
            why = _refused(value, limits)
            if why is not None:
                raise ProblemError(f"muscles[{m}].{key}",
                                   f"{value:g} for muscle {name} is not physically possible ({why}; limits "
                                   f"{limits.refuse_low:g} to {limits.refuse_high:g}); {hint}")
            if not limits.warn_low <= value <= limits.warn_high:
                warnings.append(f"muscles[{m}].{key}: {value:g} for muscle {name} is unusual "
                                f"(typical {limits.warn_low:g} to {limits.warn_high:g})")
    return warnings


def _time_checks(data: GaitData) -> list[str]:
    """Refuse frames closer than 1 us or times beyond a lab's clock (a solve meets NaN there); warn of sparse frames."""
    time, steps = data.time, np.diff(data.time)
    closest = int(np.argmin(steps))
    if steps[closest] < FRAME_SPACING.refuse_low:
        raise ProblemError("time", f"frames {closest} and {closest + 1} are only {steps[closest]:.3g} s apart; frames "
                                   f"closer than {FRAME_SPACING.refuse_low:g} s (1 us: no motion capture samples "
                                   f"faster than 1 MHz) are not possible; {TIME_HINT}")
    peak, duration = float(np.max(np.abs(time))), float(time[-1] - time[0])
    if peak > MAX_TIME or duration > MAX_DURATION:
        raise ProblemError("time", f"runs from {time[0]:.7g} to {time[-1]:.7g} s; a gait lab's trial lasts less than "
                                   f"a day ({MAX_DURATION:g} s) and its times stay below {MAX_TIME:g} s; {TIME_HINT}")
    typical = float(np.median(steps))
    if typical > FRAME_SPACING.warn_high:
        return [f"time: frames are {typical:.4g} s apart (median), unusually sparse for gait data (typical below "
                f"{FRAME_SPACING.warn_high:g} s); {TIME_HINT}"]
    return []


def _slack_checks(data: GaitData) -> list[str]:
    """Refuse a unit far shorter than its tendon; warn, per muscle, of the time spans where its tendon is slack."""
    lts = data.muscle_array("tendon_slack_length")
    short = _first_outside(data.muscle_tendon_lengths / lts, SLACK_FLOOR, np.inf)
    if short is not None:
        t, m = short
        raise ProblemError(
            f"muscle_tendon_lengths[{t}][{m}]",
            f"muscle {data.muscle_names[m]} at t = {data.time[t]:.4g} s: lMT = {data.muscle_tendon_lengths[t, m]:.4g} "
            f"m is less than {SLACK_FLOOR:g} of its tendon slack length ({lts[m]:.4g} m); {UNITS_HINT}")
    shortest = shortest_taut_length(data.muscle_array("optimal_fiber_length"), lts,
                                    np.sin(data.muscle_array("pennation_angle_at_optimal")))
    warnings = []
    for name, spans in zip(data.muscle_names, slack_spans(data.time, data.muscle_tendon_lengths, shortest)):
        if spans:
            when = ", ".join(f"{a:.3f}-{b:.3f} s" for a, b in spans)
            warnings.append(f"muscle {name}: slack tendon at {when} (lMT shorter than its tendon slack length plus "
                            "its shortest fiber): it carries almost no force there")
    return warnings


def _fiber_length_checks(data: GaitData) -> list[str]:
    lengths = rigid_fiber_lengths(data)
    bad = _first_outside(lengths, FIBER_LENGTH.refuse_low, FIBER_LENGTH.refuse_high)
    if bad is not None:
        t, m = bad
        raise ProblemError(
            f"muscle_tendon_lengths[{t}][{m}]",
            f"muscle {data.muscle_names[m]} at t = {data.time[t]:.4g} s: "
            f"lMT = {data.muscle_tendon_lengths[t, m]:.4g} m "
            f"needs a fiber of {lengths[t, m]:.3g} optimal lengths with a rigid tendon (possible: up to "
            f"{FIBER_LENGTH.refuse_high:g}); {UNITS_HINT}")
    warnings = []
    for m, name in enumerate(data.muscle_names):
        low, high = float(lengths[:, m].min()), float(lengths[:, m].max())
        if low < FIBER_LENGTH.warn_low or high > FIBER_LENGTH.warn_high:
            t = int(np.argmax(lengths[:, m])) if high > FIBER_LENGTH.warn_high else int(np.argmin(lengths[:, m]))
            warnings.append(f"muscle {name}: rigid-tendon fiber length {low:.2f} to {high:.2f} lMopt (extreme at "
                            f"t = {data.time[t]:.4g} s); outside {FIBER_LENGTH.warn_low:g} to "
                            f"{FIBER_LENGTH.warn_high:g}, its passive or active force may be unphysiological")
    return warnings


def _signal_checks(data: GaitData) -> list[str]:
    warnings = []
    signals = [("moment_arms", np.abs(data.moment_arms), MOMENT_ARM, "m"),
               ("joint_torques", np.abs(data.joint_torques), JOINT_TORQUE, "N*m")]
    angles = data.extra.get("joint_angles")
    if angles is not None:
        array = np.asarray(angles, dtype=float)
        if array.shape == (data.n_frames, data.n_dofs) and np.all(np.isfinite(array)):
            signals.append(("joint_angles", np.abs(array), JOINT_ANGLE, "rad"))
    for key, values, limits, unit in signals:
        bad = _first_outside(values, -np.inf, limits.refuse_high)
        index = bad or np.unravel_index(int(np.argmax(values)), values.shape)
        where = _describe(data, key, index)
        peak = float(values[tuple(index)])
        if bad is not None:
            raise ProblemError(f"{key}" + "".join(f"[{i}]" for i in index),
                               f"|{peak:.4g}| {unit} {where} is not physically possible (limit "
                               f"{limits.refuse_high:g} {unit}); {UNITS_HINT}")
        if peak > limits.warn_high:
            warnings.append(f"{key}: |{peak:.4g}| {unit} {where} is unusually large (typical below "
                            f"{limits.warn_high:g} {unit})")
    return warnings


def _describe(data: GaitData, key: str, index: tuple[int, ...]) -> str:
    t = index[0]
    text = f"at t = {data.time[t]:.4g} s"
    if key == "moment_arms":
        return f"of muscle {data.muscle_names[index[2]]} about {data.dofs[index[1]]} {text}"
    return f"for {data.dofs[index[1]]} {text}"


def checked(data: GaitData) -> GaitData:
    """The data with its plausibility checked (ProblemError for impossible values) and its warnings attached."""
    if data.warnings is not None:
        return data
    return dataclasses.replace(data, warnings=tuple(check_plausibility(data)))


def check_plausibility(data: GaitData) -> list[str]:
    """Raise ProblemError for impossible values; return warnings for borderline ones."""
    return (_time_checks(data) + _muscle_parameter_checks(data) + _signal_checks(data) + _slack_checks(data)
            + _fiber_length_checks(data))
