"""Slack muscle-tendon units: where lMT is shorter than a taut unit can be, the tendon goes slack.

A unit is taut down to its shortest taut length ``lTs + lMopt * proj(l_short)``: the tendon at its slack
length, the fiber at ``l_short`` (:data:`FIBER_MARGIN` above the fiber-length bound, so that the tendon can
still stretch enough to carry what the fiber pulls there) and ``proj`` its projection on the line of
action (constant-thickness pennation). A shorter unit has a slack tendon: the fiber stays near its
shortest length and the unit carries almost no force (what a fiber that short can pull, under 1% of Fmax).
Every method solves with the effective length

    lMT_eff = shortest + w softplus((lMT - shortest) / w),    w = WIDTH * lMopt,

which is smooth, equals lMT (within 1e-4 lMopt) once lMT is 6 w above the shortest taut length, and stays
at that length below it; its rate is dlMT/dt times the softplus' slope. The functions take NumPy or
CasADi values (a calibration makes the parameters variables).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from .muscle import MIN_NORM_FIBER_LENGTH

#: The shortest fiber of a taut unit, relative to the fiber-length bound.
FIBER_MARGIN = 0.1
#: Smoothing width of the effective length, in optimal fiber lengths.
WIDTH = 0.01
#: The most pennated fiber admitted (deg): the fiber-length bound keeps alpha below it.
MAX_PENNATION_DEG = 72.0


def min_norm_fiber_length(sin_alpha0: Any) -> Any:
    """The fiber-length bound (lMopt): 0.2, or where the pennation reaches :data:`MAX_PENNATION_DEG`."""
    return np.maximum(MIN_NORM_FIBER_LENGTH, np.asarray(sin_alpha0) / np.sin(np.deg2rad(MAX_PENNATION_DEG)))


def shortest_taut_length(optimal_fiber_length: Any, tendon_slack_length: Any, sin_alpha0: Any) -> Any:
    """lTs + lMopt * proj((1 + FIBER_MARGIN) * lmin): the shortest lMT at which the tendon is not slack (m)."""
    fiber = (1.0 + FIBER_MARGIN) * min_norm_fiber_length(sin_alpha0)
    return tendon_slack_length + optimal_fiber_length * np.sqrt(fiber ** 2 - np.asarray(sin_alpha0) ** 2)


def _softplus(z: Any) -> Any:
    """log(1 + exp(z)), without overflow."""
    if isinstance(z, (ca.SX, ca.MX, ca.DM)):
        return ca.fmax(z, 0) + ca.log1p(ca.exp(-ca.fabs(z)))
    return np.logaddexp(0.0, z)


def _sigmoid(z: Any) -> Any:
    if isinstance(z, (ca.SX, ca.MX, ca.DM)):
        return 0.5 * (1 + ca.tanh(0.5 * z))
    return 0.5 * (1 + np.tanh(0.5 * z))


def effective_lengths(lmt: Any, vmt: Any, shortest: Any, optimal_fiber_length: Any) -> tuple[Any, Any]:
    """The lengths (m) and rates (m/s) every method solves with: lMT, held at ``shortest`` where slack."""
    width = WIDTH * optimal_fiber_length
    z = (lmt - shortest) / width
    return shortest + width * _softplus(z), _sigmoid(z) * vmt


def slack_spans(time: np.ndarray, lmt: np.ndarray, shortest: np.ndarray) -> list[list[tuple[float, float]]]:
    """Per muscle, the time spans [start, end] (s) where lMT [K, M] is below its shortest taut length."""
    out = []
    for m in range(lmt.shape[1]):
        slack = lmt[:, m] < shortest[m]
        edges = np.flatnonzero(np.diff(np.concatenate(([0], slack.astype(int), [0]))))
        out.append([(float(time[a]), float(time[b - 1])) for a, b in zip(edges[::2], edges[1::2])])
    return out
