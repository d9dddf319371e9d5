"""Measurements that inform a solve: the problem's ``emg`` and ``ultrasound`` blocks, checked and resampled.

- ``emg``: processed EMG envelopes at their own sampling: ``time`` [K] s, ``channels`` [C], ``values``
  [K][C], ``muscles`` {channel: muscle or [muscles]} (a channel may drive several muscles, as MRS's
  ``EMG_MuscleCopies``; a muscle is driven by at most one channel), optional ``source``.
- ``ultrasound``: measured fiber lengths: ``time`` [K] s, ``muscles`` [U], ``fiber_lengths`` [K][U] m
  (along the fiber, like the model's lM), optional ``unit`` (``m``) and ``source``.

:meth:`EmgBlock.at` and :meth:`UltrasoundBlock.at` give a [points, muscles] matrix in the problem's muscle
order, NaN where a muscle has no measurement or a point lies outside the measured window.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from .checks import finite_array
from .errors import ProblemError
from .limits import MAX_FRAMES

EMG_KEYS = ("time", "channels", "values", "muscles", "source")
ULTRASOUND_KEYS = ("time", "muscles", "fiber_lengths", "unit", "source")


def _time(block: Mapping[str, Any], path: str) -> np.ndarray:
    raw = block["time"]
    if not isinstance(raw, list) or not 2 <= len(raw) <= MAX_FRAMES:
        raise ProblemError(f"{path}.time", f"must be a list of 2 to {MAX_FRAMES} times (s)")
    time = finite_array(raw, f"{path}.time", (len(raw),))
    if np.any(np.diff(time) <= 0):
        raise ProblemError(f"{path}.time[{int(np.argmax(np.diff(time) <= 0)) + 1}]", "must be strictly increasing")
    return time


def _keys(block: Any, path: str, required: Sequence[str], known: Sequence[str]) -> Mapping[str, Any]:
    if not isinstance(block, dict):
        raise ProblemError(path, f"must be an object with {', '.join(required)}")
    for key in required:
        if key not in block:
            raise ProblemError(f"{path}.{key}", "is required")
    unknown = sorted(set(block) - set(known))
    if unknown:
        raise ProblemError(f"{path}.{unknown[0]}", f"is not a key of the {path} block ({', '.join(known)})")
    return block


def _names(value: Any, path: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value:
        raise ProblemError(path, "must be a non-empty list of names")
    for i, name in enumerate(value):
        if not isinstance(name, str) or not name:
            raise ProblemError(f"{path}[{i}]", "must be a non-empty string")
    if len(set(value)) != len(value):
        raise ProblemError(path, "names must be unique")
    return tuple(value)


def _muscle(name: Any, path: str, muscles: Sequence[str]) -> str:
    if name not in muscles:
        close = difflib.get_close_matches(str(name), sorted(muscles), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ProblemError(path, f"{name!r} is not a muscle of the problem{hint}")
    return str(name)


def _interpolate(time: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Each column linearly interpolated at ``at``; NaN outside the measured window."""
    out = np.column_stack([np.interp(at, time, values[:, j]) for j in range(values.shape[1])])
    out[(at < time[0] - 1e-12) | (at > time[-1] + 1e-12)] = np.nan
    return out


@dataclass(frozen=True, eq=False)
class EmgBlock:
    """EMG envelopes [K, C] at their own times and the muscles each channel drives."""

    time: np.ndarray
    channels: tuple[str, ...]
    values: np.ndarray
    muscles: Mapping[str, tuple[str, ...]]

    def channel_of(self) -> dict[str, str]:
        """muscle -> the channel that drives it."""
        return {muscle: channel for channel, names in self.muscles.items() for muscle in names}

    def at(self, muscles: Sequence[str], times: np.ndarray, normalize: bool = False, delay: float = 0.0
           ) -> np.ndarray:
        """[P, M]: each muscle's EMG at ``times - delay`` (the electromechanical delay), negative values as 0,
        divided by the channel's peak when ``normalize``; NaN for muscles without a channel."""
        values = np.clip(self.values, 0.0, None)
        if normalize:
            values = values / np.maximum(values.max(axis=0), 1e-12)
        sampled = _interpolate(self.time, values, np.asarray(times, dtype=float) - delay)
        column = {c: j for j, c in enumerate(self.channels)}
        drives = self.channel_of()
        out = np.full((len(times), len(muscles)), np.nan)
        for m, name in enumerate(muscles):
            if name in drives:
                out[:, m] = sampled[:, column[drives[name]]]
        return out


@dataclass(frozen=True, eq=False)
class UltrasoundBlock:
    """Measured fiber lengths [K, U] (m) of some muscles at their own times."""

    time: np.ndarray
    muscles: tuple[str, ...]
    fiber_lengths: np.ndarray

    def at(self, muscles: Sequence[str], times: np.ndarray) -> np.ndarray:
        """[P, M]: each muscle's measured fiber length (m) at ``times``; NaN where it has none."""
        sampled = _interpolate(self.time, self.fiber_lengths, np.asarray(times, dtype=float))
        out = np.full((len(times), len(muscles)), np.nan)
        index = {name: m for m, name in enumerate(muscles)}
        for u, name in enumerate(self.muscles):
            if name in index:
                out[:, index[name]] = sampled[:, u]
        return out


def parse_emg(raw: Any, muscles: Sequence[str]) -> EmgBlock:
    """The checked ``emg`` block (ProblemError naming ``emg.<field>``)."""
    block = _keys(raw, "emg", ("time", "channels", "values", "muscles"), EMG_KEYS)
    channels = _names(block["channels"], "emg.channels")
    time = _time(block, "emg")
    values = finite_array(block["values"], "emg.values", (len(time), len(channels)))
    mapping = block["muscles"]
    if not isinstance(mapping, dict):
        raise ProblemError("emg.muscles", "must map each channel to a muscle name (or a list of them)")
    extra = sorted(set(mapping) - set(channels))
    if extra:
        raise ProblemError(f"emg.muscles.{extra[0]}", "is not one of emg.channels")
    driven: dict[str, tuple[str, ...]] = {}
    seen: dict[str, str] = {}
    for channel in channels:
        if channel not in mapping:
            raise ProblemError(f"emg.muscles.{channel}", "is required: every channel names the muscle(s) it drives")
        names = mapping[channel] if isinstance(mapping[channel], list) else [mapping[channel]]
        if not names:
            raise ProblemError(f"emg.muscles.{channel}", "must name at least one muscle")
        checked = tuple(_muscle(name, f"emg.muscles.{channel}", muscles) for name in names)
        for name in checked:
            if name in seen:
                raise ProblemError(f"emg.muscles.{channel}", f"{name!r} is already driven by channel {seen[name]!r}")
            seen[name] = channel
        driven[channel] = checked
    return EmgBlock(time=time, channels=channels, values=values, muscles=driven)


def parse_ultrasound(raw: Any, muscles: Sequence[str]) -> UltrasoundBlock:
    """The checked ``ultrasound`` block (ProblemError naming ``ultrasound.<field>``); lengths in m."""
    block = _keys(raw, "ultrasound", ("time", "muscles", "fiber_lengths"), ULTRASOUND_KEYS)
    names = tuple(_muscle(n, f"ultrasound.muscles[{i}]", muscles)
                  for i, n in enumerate(_names(block["muscles"], "ultrasound.muscles")))
    time = _time(block, "ultrasound")
    lengths = finite_array(block["fiber_lengths"], "ultrasound.fiber_lengths", (len(time), len(names)))
    unit = block.get("unit", "m")
    if unit != "m":
        raise ProblemError("ultrasound.unit", f"must be 'm' (fiber lengths in metres), got {unit!r}")
    if np.any(lengths <= 0) or np.any(lengths > 1.0):
        t, u = np.argwhere((lengths <= 0) | (lengths > 1.0))[0]
        raise ProblemError(f"ultrasound.fiber_lengths[{t}][{u}]", f"{lengths[t, u]:g} m is not a fiber length "
                                                                    "(0 to 1 m); lengths in mm?")
    return UltrasoundBlock(time=time, muscles=names, fiber_lengths=lengths)


def correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson's r of two series over the points where both are finite (NaN when undefined)."""
    mask = np.isfinite(a) & np.isfinite(b)
    if mask.sum() < 3 or np.std(a[mask]) == 0 or np.std(b[mask]) == 0:
        return math.nan
    return float(np.corrcoef(a[mask], b[mask])[0, 1])
