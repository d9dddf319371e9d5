"""Measured EMG and ultrasound fiber lengths in a solve: the tracked muscles, the measurements at the
solver's points, the tracking terms of the cost and the EMG band, and the fits a result reports.

Cost terms (added to the integrand of the excitations, so that a weight of 1 weighs as much as the
tracked muscles' effort):

- EMG: ``emg_weight * sum_m (e_m - s_m EMG_m(t - delay))^2`` over the muscles an EMG channel drives, with
  one scale factor s_m per muscle (``emg_scale_min`` to ``emg_scale_max``); ``emg_band`` instead, or as
  well, bounds ``|e_m - s_m EMG_m| <= band`` at every point (a band of 0 is EMG-driven).
- Ultrasound: ``ultrasound_weight * sum_u ((lM_u - lM_meas,u) / lMopt_u)^2``, lMopt the model's own value.

Points outside a measurement's window are not tracked.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..model.measurements import correlation
from ..model.problem import GaitData


@dataclass(frozen=True)
class Tracking:
    """The tracked muscles (indices into the problem's muscles) and their measurements at K points."""

    emg_muscles: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    emg: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # [K, E], 0 where not tracked
    emg_mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # [K, E], 1 where tracked
    us_muscles: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    us: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # [K, U] measured lM / lMopt
    us_mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    emg_weight: float = 0.0
    emg_band: float | None = None
    us_weight: float = 0.0

    @property
    def scales_enter(self) -> bool:
        """Whether EMG enters the solve (its scale factors are then variables)."""
        return len(self.emg_muscles) > 0 and (self.emg_weight > 0 or self.emg_band is not None)

    @property
    def n_scales(self) -> int:
        return len(self.emg_muscles) if self.scales_enter else 0

    @property
    def n_data(self) -> int:
        """Rows this adds to a point's data column: EMG and its mask, ultrasound and its mask."""
        return 2 * len(self.emg_muscles) + 2 * len(self.us_muscles)

    def columns(self) -> np.ndarray:
        """[rows, K] data columns: [EMG (E); mask (E); measured lM~ (U); mask (U)] per point."""
        parts = [part for part in (self.emg, self.emg_mask, self.us, self.us_mask) if part.shape[1]]
        return np.hstack(parts).T


def _masked(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mask = np.isfinite(values)
    return np.where(mask, values, 0.0), mask.astype(float)


def tracking_at(data: GaitData, settings: Any, times: np.ndarray) -> Tracking:
    """The measurements of ``data`` at ``times`` for these settings (none when the problem has none)."""
    names = data.muscle_names
    out: dict[str, Any] = {"emg_weight": settings.emg_weight, "emg_band": settings.emg_band,
                           "us_weight": settings.ultrasound_weight}
    if data.emg is not None:
        values = data.emg.at(names, times, settings.emg_normalize, settings.emg_delay)
        tracked = np.flatnonzero(np.any(np.isfinite(values), axis=0))
        out["emg_muscles"] = tracked
        out["emg"], out["emg_mask"] = _masked(values[:, tracked])
    if data.ultrasound is not None:
        lopt = data.muscle_array("optimal_fiber_length")
        values = data.ultrasound.at(names, times) / lopt
        tracked = np.flatnonzero(np.any(np.isfinite(values), axis=0))
        out["us_muscles"] = tracked
        out["us"], out["us_mask"] = _masked(values[:, tracked])
    return Tracking(**out)


def initial_scales(tracking: Tracking, activations: np.ndarray, low: float, high: float) -> np.ndarray:
    """Each tracked muscle's least-squares scale of its EMG to ``activations`` [K, M], within the bounds."""
    a = activations[:, tracking.emg_muscles] * tracking.emg_mask
    emg = tracking.emg * tracking.emg_mask
    scales = np.sum(a * emg, axis=0) / np.maximum(np.sum(emg * emg, axis=0), 1e-12)
    return np.clip(scales, low, high)


def emg_fit(data: GaitData, settings: Any, times: np.ndarray, excitations: np.ndarray | None,
            scales: dict[str, float] | None) -> dict[str, Any] | None:
    """Per EMG-driven muscle: its scale (given, or the least-squares one), and r and RMS of e against s EMG."""
    if data.emg is None or excitations is None:
        return None
    measured = data.emg.at(data.muscle_names, times, settings.emg_normalize, settings.emg_delay)
    out: dict[str, Any] = {}
    for m, name in enumerate(data.muscle_names):
        if not np.any(np.isfinite(measured[:, m])):
            continue
        e, emg = excitations[:, m], measured[:, m]
        mask = np.isfinite(e) & np.isfinite(emg)
        scale = (scales or {}).get(name)
        if scale is None:
            scale = float(np.clip(np.sum(e[mask] * emg[mask]) / max(np.sum(emg[mask] ** 2), 1e-12),
                                  settings.emg_scale_min, settings.emg_scale_max))
        rms = float(np.sqrt(np.mean((e[mask] - scale * emg[mask]) ** 2))) if mask.any() else float("nan")
        out[name] = {"scale": scale, "r": correlation(e, emg), "rms": rms}
    return out


def ultrasound_fit(data: GaitData, times: np.ndarray, fiber_lengths: np.ndarray | None) -> dict[str, Any] | None:
    """Per measured muscle: RMS (mm) and r of the model's fiber length [K, M] (m) against the measurement."""
    if data.ultrasound is None or fiber_lengths is None:
        return None
    measured = data.ultrasound.at(data.muscle_names, times)
    out: dict[str, Any] = {}
    for m, name in enumerate(data.muscle_names):
        if not np.any(np.isfinite(measured[:, m])):
            continue
        mask = np.isfinite(measured[:, m]) & np.isfinite(fiber_lengths[:, m])
        difference = fiber_lengths[mask, m] - measured[mask, m]
        out[name] = {"rms_mm": float(1000 * np.sqrt(np.mean(difference ** 2))),
                     "mean_difference_mm": float(1000 * np.mean(difference)),
                     "r": correlation(fiber_lengths[:, m], measured[:, m])}
    return out


def fits(data: GaitData, settings: Any, times: np.ndarray, excitations: np.ndarray | None,
         fiber_lengths: np.ndarray | None, scales: dict[str, float] | None) -> dict[str, Any]:
    """The result keys of the measurements: ``emg_scales``, ``emg_fit`` and ``ultrasound_fit`` (where present)."""
    out: dict[str, Any] = {}
    emg = emg_fit(data, settings, times, excitations, scales)
    if emg is not None:
        out["emg_scales"] = {name: fit["scale"] for name, fit in emg.items()}
        out["emg_scales_estimated"] = scales is not None
        out["emg_fit"] = {name: {"r": fit["r"], "rms": fit["rms"]} for name, fit in emg.items()}
    us = ultrasound_fit(data, times, fiber_lengths)
    if us is not None:
        out["ultrasound_fit"] = us
    return out


def ineffective_tracking(data: GaitData, settings: Any) -> list[str]:
    """Warnings for tracking options set to values that cannot change this solve (the problem has no such
    measurements, or static's rigid-tendon fibers cannot follow ultrasound): a user should not believe the
    measurements were used when they were not."""
    out = []
    emg_weight, band = getattr(settings, "emg_weight", 0.0), getattr(settings, "emg_band", None)
    us_weight = getattr(settings, "ultrasound_weight", 0.0)
    if data.emg is None:
        given = [("emg_weight", emg_weight)] if emg_weight else []
        given += [("emg_band", band)] if band is not None else []
        out += [f"options.{name}: {value:g} has no effect: the problem has no emg block" for name, value in given]
    if us_weight:
        if data.ultrasound is None:
            out.append(f"options.ultrasound_weight: {us_weight:g} has no effect: the problem has no ultrasound block")
        elif getattr(settings, "family", None) == "static" or getattr(settings, "tendon", "compliant") == "rigid":
            out.append(f"options.ultrasound_weight: {us_weight:g} has no effect with rigid tendons (static "
                       "optimization or tendon: rigid): the fiber lengths follow from the kinematics alone")
    return out
