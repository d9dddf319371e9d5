"""A calibration request: several trials of one subject, the muscle parameters to estimate, what they track.

JSON (the same for ``mrs calibrate`` and ``POST /calibrations``)::

    {"trials": [<problem>, <problem>, ...],
     "method": "tendon-force-implicit",
     "estimate": {"optimal_fiber_length": {"muscles": ["med_gas_l", "lat_gas_l"], "bounds": [0.7, 1.5]},
                  "tendon_slack_length": {"muscles": [...], "bounds": [0.7, 1.5]},
                  "tendon_stiffness": {"muscles": [...], "bounds": [0.2, 1.2]}},
     "couple": {"optimal_fiber_length": [["med_gas_l", "lat_gas_l"]]},
     "track": {"ultrasound": {"weight": 1.0}, "emg": {"weight": 0.1, "band": null}},
     "options": {...}, "name": "subject 4", "validate": true}

The bounds are scale factors of the model's own value; muscles coupled for a parameter share one scale
factor. Every trial holds the same muscles (by name, with the same parameters: one subject's model); their
dofs and frames may differ. ``options`` are the dynamic method's; the tracking weights come from ``track``.
``validate`` (false by default) asks for each trial to be solved again without data terms, generic and
calibrated (true: the calibration's own trials; a list: those other trials of the subject, a fair test).
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from .errors import ProblemError
from .plausibility import checked
from .problem import GaitData
from .settings import DYNAMIC_FORMULATIONS, DynamicSettings, settings_for

ESTIMABLE = ("optimal_fiber_length", "tendon_slack_length", "tendon_stiffness")
REQUEST_KEYS = ("trials", "method", "estimate", "couple", "track", "options", "name", "validate")
#: The most trials one calibration takes.
MAX_TRIALS = 20
#: The options a calibration sets itself, from ``track``, and where in the request (its errors name that field).
TRACK_FIELDS = {"emg_weight": "track.emg.weight", "emg_band": "track.emg.band",
                "ultrasound_weight": "track.ultrasound.weight"}
TRACKING_OPTIONS = tuple(TRACK_FIELDS)


@dataclass(frozen=True)
class Estimate:
    """One muscle parameter to estimate: groups of muscles, one scale factor per group, within bounds."""

    parameter: str
    groups: tuple[tuple[str, ...], ...]
    bounds: tuple[float, float]

    @property
    def muscles(self) -> tuple[str, ...]:
        return tuple(m for group in self.groups for m in group)


@dataclass(frozen=True)
class CalibrationRequest:
    """A checked calibration request."""

    trials: tuple[GaitData, ...]
    trial_names: tuple[str, ...]
    method: str
    settings: DynamicSettings
    estimates: tuple[Estimate, ...]
    name: str = ""
    #: What the request asks for that the trials cannot give (tracking a measurement no trial has).
    warnings: tuple[str, ...] = ()
    #: Whether to validate (see :mod:`solver.methods.calibration_check`), and on which other trials (none: its own).
    validate: bool = False
    validation_trials: tuple[GaitData, ...] = ()

    @property
    def muscle_names(self) -> list[str]:
        """The subject's muscles, in the first trial's order."""
        return self.trials[0].muscle_names


def _check_keys(raw: Any) -> Mapping[str, Any]:
    if not isinstance(raw, dict):
        raise ProblemError("request", "must be a JSON object with trials, method and estimate")
    for key in raw:
        if key not in REQUEST_KEYS:
            close = difflib.get_close_matches(str(key), REQUEST_KEYS, n=1)
            hint = f"did you mean {close[0]!r}?" if close else f"known keys: {', '.join(REQUEST_KEYS)}"
            raise ProblemError(str(key) or "request", f"is not a key of a calibration request; {hint}")
    for key in ("trials", "method", "estimate"):
        if key not in raw:
            raise ProblemError(key, "is required")
    return raw


def _trial(raw: Any, index: int, path: str = "trials") -> GaitData:
    """One trial, checked like any problem; its errors named ``trials[i].<field>``."""
    try:
        return checked(GaitData.from_dict(raw))
    except ProblemError as exc:
        raise ProblemError(f"{path}[{index}].{exc.field}", exc.reason) from None


def _validation(raw: Any, first: GaitData) -> tuple[bool, tuple[GaitData, ...]]:
    """``validate``: false (default), true (the calibration's trials) or a list of other trials of the subject."""
    if raw is None or isinstance(raw, bool):
        return bool(raw), ()
    if not isinstance(raw, list) or not 1 <= len(raw) <= MAX_TRIALS:
        raise ProblemError("validate", f"must be true, false, or a list of 1 to {MAX_TRIALS} problems of the subject "
                                       "(trials the calibration does not see)")
    trials = [_trial(t, i, "validate") for i, t in enumerate(raw)]
    same_subject(first, trials, "validate", offset=0)
    return True, tuple(trials)


def same_subject(first: GaitData, others: Sequence[GaitData], path: str = "trials", offset: int = 1) -> None:
    """Every trial of ``others`` holds the muscles of ``first``, with the same parameters (one subject's model);
    errors name ``{path}[i + offset].muscles``."""
    reference = {m.name: m for m in first.muscles}
    for i, trial in enumerate(others, start=offset):
        names = {m.name: m for m in trial.muscles}
        missing, extra = sorted(set(reference) - set(names)), sorted(set(names) - set(reference))
        if missing or extra:
            what = f"lacks {missing[0]!r}" if missing else f"has {extra[0]!r}, which trials[0] has not"
            raise ProblemError(f"{path}[{i}].muscles", f"every trial must hold the same muscles: it {what}")
        for name, muscle in names.items():
            if muscle != reference[name]:
                raise ProblemError(f"{path}[{i}].muscles", f"muscle {name!r} has other parameters than in "
                                                           "trials[0]; the trials must be one subject's model")


def _estimates(raw: Any, couple: Any, muscles: list[str]) -> tuple[Estimate, ...]:
    if not isinstance(raw, dict) or not raw:
        raise ProblemError("estimate", f"must name at least one parameter of {', '.join(ESTIMABLE)}")
    if couple is not None and not isinstance(couple, dict):
        raise ProblemError("couple", "must map a parameter to lists of muscles that share one scale factor")
    couple = couple or {}
    for parameter in couple:
        if parameter not in raw:
            raise ProblemError(f"couple.{parameter}", "is not a parameter of estimate")
    out = []
    for parameter, spec in raw.items():
        path = f"estimate.{parameter}"
        if parameter not in ESTIMABLE:
            raise ProblemError(path, f"is not an estimable parameter ({', '.join(ESTIMABLE)})")
        if not isinstance(spec, dict) or set(spec) - {"muscles", "bounds"} or "muscles" not in spec:
            raise ProblemError(path, 'must be {"muscles": [...], "bounds": [low, high]}')
        names = spec["muscles"]
        if not isinstance(names, list) or not names or len(set(map(str, names))) != len(names):
            raise ProblemError(f"{path}.muscles", "must be a non-empty list of distinct muscle names")
        for i, name in enumerate(names):
            if name not in muscles:
                close = difflib.get_close_matches(str(name), muscles, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise ProblemError(f"{path}.muscles[{i}]", f"{name!r} is not a muscle of the trials{hint}")
        bounds = _bounds(spec.get("bounds", [0.5, 1.5]), f"{path}.bounds")
        out.append(Estimate(parameter, _groups(parameter, couple.get(parameter), names), bounds))
    return tuple(out)


def _bounds(value: Any, path: str) -> tuple[float, float]:
    """[low, high] scale factors around the model's value: 0 < low <= 1 <= high <= 10."""
    numbers = isinstance(value, list) and len(value) == 2 and all(
        isinstance(b, (int, float)) and not isinstance(b, bool) for b in value)
    if not numbers or not 0 < value[0] <= 1 <= value[1] <= 10:
        raise ProblemError(path, "must be [low, high] scale factors with 0 < low <= 1 <= high <= 10")
    return float(value[0]), float(value[1])


def _groups(parameter: str, couple: Any, names: list[str]) -> tuple[tuple[str, ...], ...]:
    """The muscles of one parameter as groups: each coupled list one group, every other muscle its own."""
    path = f"couple.{parameter}"
    if couple is None:
        return tuple((n,) for n in names)
    if not isinstance(couple, list) or not all(isinstance(g, list) and g for g in couple):
        raise ProblemError(path, "must be a list of non-empty lists of muscles")
    seen: set[str] = set()
    for i, group in enumerate(couple):
        for name in group:
            if name not in names:
                raise ProblemError(f"{path}[{i}]", f"{name!r} is not one of estimate.{parameter}.muscles")
            if name in seen:
                raise ProblemError(f"{path}[{i}]", f"{name!r} is in two groups")
            seen.add(name)
    return tuple(tuple(g) for g in couple) + tuple((n,) for n in names if n not in seen)


def _tracking(track: Any, options: Mapping[str, Any]) -> dict[str, Any]:
    """The tracking options ``track`` sets: emg_weight, emg_band, ultrasound_weight."""
    if track is None:
        return {}
    if not isinstance(track, dict) or set(track) - {"emg", "ultrasound"}:
        raise ProblemError("track", 'must be {"emg": {"weight": w, "band": b}, "ultrasound": {"weight": w}}')
    for key in TRACKING_OPTIONS:
        if key in options:
            raise ProblemError(f"options.{key}", "is set by track in a calibration request; give it there")
    out: dict[str, Any] = {}
    for kind in ("emg", "ultrasound"):
        spec = track.get(kind)
        if spec is None:
            continue
        keys = {field.rsplit(".", 1)[1]: option for option, field in TRACK_FIELDS.items()
                if field.startswith(f"track.{kind}.")}
        if not isinstance(spec, dict) or set(spec) - set(keys):
            raise ProblemError(f"track.{kind}", f"may hold {', '.join(keys)}")
        for key, option in keys.items():
            if key in spec:
                out[option] = spec[key]
    return out


def parse_calibration(raw: Any) -> CalibrationRequest:
    """The checked request (ProblemError naming the field, ``trials[i].<field>`` inside a trial)."""
    raw = _check_keys(raw)
    method = raw["method"]
    if method not in DYNAMIC_FORMULATIONS:
        raise ProblemError("method", f"must be a dynamic formulation ({', '.join(DYNAMIC_FORMULATIONS)}); "
                                     f"got {method!r}")
    trials_raw = raw["trials"]
    if not isinstance(trials_raw, list) or not 1 <= len(trials_raw) <= MAX_TRIALS:
        raise ProblemError("trials", f"must be a list of 1 to {MAX_TRIALS} problems")
    trials = [_trial(t, i) for i, t in enumerate(trials_raw)]
    same_subject(trials[0], trials[1:])
    options = raw.get("options") or {}
    if not isinstance(options, dict):
        raise ProblemError("options", "must be an object of the method's options")
    if options.get("tendon") == "rigid":
        raise ProblemError("options.tendon", "must be compliant: a rigid tendon has no tendon parameters to estimate")
    tracking = _tracking(raw.get("track"), options)
    try:
        settings = settings_for(method, {"mesh_intervals": _default_mesh(trials), **options, **tracking})
    except ProblemError as exc:  # an option track set is named as the request gave it
        key = exc.field.removeprefix("options.")
        raise ProblemError(TRACK_FIELDS[key], exc.reason) if key in tracking else exc from None
    warnings = [f"track.{kind}: no trial has an {kind} block; it does not enter the calibration"
                for kind, option in (("emg", "emg_weight"), ("ultrasound", "ultrasound_weight"))
                if getattr(settings, option, 0) and not any(getattr(t, kind) is not None for t in trials)]
    estimates = _estimates(raw["estimate"], raw.get("couple"), trials[0].muscle_names)
    names = tuple(t.name or f"trial {i + 1}" for i, t in enumerate(trials))
    name = raw.get("name") if isinstance(raw.get("name"), str) else ""
    validate, held_out = _validation(raw.get("validate"), trials[0])
    return CalibrationRequest(tuple(trials), names, method, settings, estimates, name, tuple(warnings), validate,
                              held_out)


def _default_mesh(trials: list[GaitData]) -> int:
    """One mesh interval per frame interval of the longest trial: the data's own resolution (MRS's 100 Hz mesh)."""
    return max(2, max(t.n_frames - 1 for t in trials))
