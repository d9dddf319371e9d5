"""Input signals sampled at solver times: cubic splines of the gait data, with dlMT/dt from the spline.

The muscle-tendon lengths are the effective ones of :mod:`solver.model.slack`: a unit shorter than it can
be taut is held at its shortest taut length (its tendon slack).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from ..model.muscle_set import MuscleSet
from ..model.problem import GaitData
from ..model.slack import effective_lengths


@dataclass(frozen=True)
class SampledInputs:
    """Data at K solver times; arrays are time-major like the problem ([K, M], [K, D, M], [K, D])."""

    time: np.ndarray
    muscle_tendon_lengths: np.ndarray
    muscle_tendon_velocities: np.ndarray
    moment_arms: np.ndarray
    joint_torques: np.ndarray


def sample_inputs(data: GaitData, times: np.ndarray) -> SampledInputs:
    """Spline the data (not-a-knot cubic) and evaluate it at ``times`` (inside the data window)."""
    times = np.asarray(times, dtype=float)
    t = data.time
    if times.min() < t[0] - 1e-12 or times.max() > t[-1] + 1e-12:
        raise ValueError("solver times must lie inside the data's time window")
    lmt_spline = CubicSpline(t, data.muscle_tendon_lengths, axis=0)
    muscles = MuscleSet.from_data(data)
    lengths, velocities = effective_lengths(lmt_spline(times), lmt_spline(times, 1), muscles.shortest_taut_length.T,
                                            muscles.optimal_fiber_length.T)
    moment_arms = _at(t, data.moment_arms, times)
    # A muscle-dof pair that is zero in every frame stays exactly zero (keeps the Jacobian sparse).
    moment_arms = np.where(data.crossing_pattern()[None, :, :], moment_arms, 0.0)
    return SampledInputs(
        time=times,
        muscle_tendon_lengths=lengths,
        muscle_tendon_velocities=velocities,
        moment_arms=moment_arms,
        joint_torques=_at(t, data.joint_torques, times),
    )


def sample_torques(data: GaitData, times: np.ndarray) -> np.ndarray:
    """The ID torques [K, D] at ``times`` on the same spline as :func:`sample_inputs` (without the muscles' inputs)."""
    return _at(data.time, data.joint_torques, np.asarray(times, dtype=float))


def _at(t: np.ndarray, values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """The not-a-knot cubic spline of ``values`` (time-major) at ``times``: the values themselves when ``times``
    are the knots (what the spline gives there, to rounding), which spares building the spline."""
    if times.shape == t.shape and np.array_equal(times, t):
        return np.array(values, dtype=float)
    return CubicSpline(t, values, axis=0)(times)


def uniform_mesh(data: GaitData, intervals: int) -> np.ndarray:
    """``intervals + 1`` evenly spaced mesh points over the data's time window."""
    return np.linspace(data.time[0], data.time[-1], intervals + 1)


def torque_scale(data: GaitData) -> np.ndarray:
    """Per-dof scale of the torque-balance constraints: the peak |torque| (at least 1 N*m)."""
    return np.maximum(np.max(np.abs(data.joint_torques), axis=0), 1.0)
