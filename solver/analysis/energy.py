"""The ``metabolics`` block of a result: each chosen energy model evaluated on the solution's muscle states.

The states come from the result's columns (excitation, activation, fiber length and velocity; a static
result's are those of its rigid tendons); the active and passive fiber forces from the muscle curves at
those states, so the block needs only the result, the muscles' parameters and the options. Rates are
per muscle and in total (W, basal rate excluded), their mean over the window (energy / duration) and
the energy over the window (J, trapezoidal rule); per kilogram when a body mass is known.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ..model import muscle as curves
from ..model.problem import GaitData, ProblemError
from ..model.settings import DEFAULT_SPECIFIC_TENSION
from ..result import Result, jsonable
from .fiber_types import MUSCLE_DENSITY, default_slow_twitch, muscle_mass
from .metabolics import MODELS, EnergyInputs


def body_mass(data: GaitData | None, option: float | None) -> tuple[float | None, str | None]:
    """The body mass (kg) and where it came from: the option, else the problem's ``metadata.body_mass``."""
    if option is not None:
        return float(option), "options.body_mass"
    metadata = (data.extra.get("metadata") if data is not None else None) or {}
    value = metadata.get("body_mass") if isinstance(metadata, Mapping) else None
    if isinstance(value, (int, float)) and not isinstance(value, bool) and 1.0 <= value <= 1000.0:
        return float(value), "metadata.body_mass"
    return None, None


def check_joint_load_inputs(settings: Any, data: GaitData) -> None:
    """ProblemError naming options.joint_loads when the problem was not imported with ground reactions."""
    if not getattr(settings, "joint_loads", ()):
        return
    metadata = data.extra.get("metadata")
    files = metadata.get("opensim_files") if isinstance(metadata, Mapping) else None
    if not isinstance(files, Mapping) or not files.get("grf") or not files.get("external_loads"):
        raise ProblemError("options.joint_loads", "needs a problem imported from OpenSim files with the ground "
                                                  "reactions: mrs import (or POST /jobs/import) with --grf and "
                                                  "--external-loads")


def check_muscle_names(settings: Any, muscles: list[str]) -> None:
    """ProblemError naming the option when a per-muscle override names a muscle the problem lacks."""
    for key in ("muscle_specific_tension", "slow_twitch_fraction"):
        for name, _ in getattr(settings, key, ()):
            if name not in muscles:
                raise ProblemError(f"options.{key}.{name}", "is not a muscle of the problem")


def muscle_properties(data: GaitData, settings: Any) -> dict[str, np.ndarray]:
    """Per muscle: specific tension (Pa), mass (kg) and slow-twitch fraction, defaults and overrides applied."""
    tension_by_name = dict(getattr(settings, "muscle_specific_tension", ()))
    slow_by_name = dict(getattr(settings, "slow_twitch_fraction", ()))
    default_tension = float(getattr(settings, "specific_tension", DEFAULT_SPECIFIC_TENSION))
    tension = np.array([tension_by_name.get(m.name, default_tension) for m in data.muscles])
    mass = np.array([muscle_mass(m.max_isometric_force, m.optimal_fiber_length, t)
                     for m, t in zip(data.muscles, tension)])
    slow = np.array([slow_by_name.get(m.name, default_slow_twitch(m.name)) for m in data.muscles])
    return {"specific_tension": tension, "mass": mass, "slow_twitch": slow}


def energy_inputs(result: Result, data: GaitData, properties: Mapping[str, np.ndarray],
                  passive: bool = True) -> EnergyInputs:
    """The muscle states of a result as energy-model inputs (the muscles in the result's order)."""
    order = [data.muscle_names.index(name) for name in result.muscles]
    fmax, lopt, vmax = (data.muscle_array(k)[order] for k in
                        ("max_isometric_force", "optimal_fiber_length", "max_contraction_velocity"))
    # clipped to [0, 1]: IPOPT's bound relaxation leaves activations of about -1e-10
    activation = np.clip(np.asarray(result.activations, dtype=float), 0.0, 1.0)
    excitation = activation if result.excitations is None else np.clip(np.asarray(result.excitations, dtype=float),
                                                                       0.0, 1.0)
    norm_length = np.asarray(result.fiber_lengths, dtype=float) / lopt
    velocity = np.asarray(result.fiber_velocities, dtype=float)
    fl = curves.active_force_length(norm_length)
    fv = curves.force_velocity(velocity / (vmax * lopt))
    fpas = curves.passive_force_length(norm_length) if passive else np.zeros_like(norm_length)
    return EnergyInputs(excitation=excitation, activation=activation, norm_fiber_length=norm_length,
                        fiber_velocity=velocity, active_fiber_force=activation * fl * fv * fmax,
                        passive_fiber_force=fpas * fmax, active_force_length=fl, max_isometric_force=fmax,
                        optimal_fiber_length=lopt, max_contraction_velocity=vmax,
                        mass=properties["mass"][order], slow_twitch=properties["slow_twitch"][order])


def _integral(time: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Trapezoidal integral over time along the first axis."""
    if time.size < 2:
        return np.zeros(values.shape[1:])
    steps = np.diff(time)
    return np.sum(0.5 * (values[1:] + values[:-1]) * steps.reshape(-1, *([1] * (values.ndim - 1))), axis=0)


def model_summary(time: np.ndarray, rates: np.ndarray, mass: float | None) -> dict[str, Any]:
    """Rates per muscle and in total over time, their means and the energy over the window."""
    rates = np.where(np.isfinite(rates), rates, np.nan)
    total = np.sum(rates, axis=1)
    duration = float(time[-1] - time[0]) if time.size > 1 else 0.0
    energy, total_energy = _integral(time, rates), float(_integral(time, total[:, None])[0])
    mean = energy / duration if duration > 0 else rates.mean(axis=0)
    total_mean = total_energy / duration if duration > 0 else float(total.mean())
    out: dict[str, Any] = {"rate": rates, "total_rate": total, "mean_rate": mean, "total_mean_rate": total_mean,
                           "energy": energy, "total_energy": total_energy}
    if mass is not None:
        out.update({"total_rate_per_kg": total / mass, "mean_rate_per_kg": total_mean / mass,
                    "energy_per_kg": total_energy / mass})
    return out


def metabolics_block(result: Result, data: GaitData, settings: Any) -> dict[str, Any] | None:
    """The ``metabolics`` block of a result (None when no model is chosen or the result has no muscle states)."""
    models = tuple(getattr(settings, "metabolics", ()))
    if not models or result.activations is None or result.fiber_lengths is None or result.fiber_velocities is None:
        return None
    properties = muscle_properties(data, settings)
    inputs = energy_inputs(result, data, properties, passive=bool(getattr(settings, "passive_fiber_forces", True)))
    mass, source = body_mass(data, getattr(settings, "body_mass", None))
    block: dict[str, Any] = {
        "models": list(models), "unit": "W", "time": result.time, "body_mass": mass, "body_mass_source": source,
        "muscle_mass": inputs.mass, "slow_twitch_fraction": inputs.slow_twitch,
        "specific_tension": properties["specific_tension"][[data.muscle_names.index(n) for n in result.muscles]],
        "density": MUSCLE_DENSITY, "basal_rate_included": False}
    for name in models:
        block[name] = model_summary(result.time, np.asarray(MODELS[name](inputs), dtype=float), mass)
    return jsonable(block)


#: The per-point entries of a model's summary (rows at the block's ``time``).
PER_POINT = ("rate", "total_rate", "total_rate_per_kg")


def block_at(block: Mapping[str, Any], grid: np.ndarray, at: np.ndarray) -> dict[str, Any]:
    """The block with its per-point rates interpolated linearly from ``grid`` to ``at`` (means and energies,
    integrated on the solution's own points, are kept)."""
    out = dict(block, time=at.tolist())
    for model in block.get("models") or []:
        summary = dict(block.get(model) or {})
        for key in PER_POINT:
            if summary.get(key) is None:
                continue
            values = np.array(summary[key], dtype=float)
            if values.shape[0] != grid.size:
                continue
            flat = values.reshape(grid.size, -1)
            moved = np.column_stack([np.interp(at, grid, flat[:, j]) for j in range(flat.shape[1])])
            summary[key] = moved.reshape((at.size, *values.shape[1:])).tolist()
        out[model] = summary
    return jsonable(out)
