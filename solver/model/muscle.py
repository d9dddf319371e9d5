"""DeGroote-Fregly 2016 Hill-type muscle model and the seed's activation dynamics.

Pure functions of CasADi or NumPy values (they use only arithmetic and functions both
libraries share through ``_ops``), so the same code builds the NLP and checks results.
Lengths are normalized: fiber by the optimal fiber length, tendon by the slack length;
fiber velocity by ``max_contraction_velocity * optimal_fiber_length``.

Constants are those of De Groote et al. (2016), Ann Biomed Eng 44(10), Supplementary
material, as used by the KU Leuven Muscle Redundancy Solver, with two shifts so that no slack
element pushes (as OpenSim's DeGrooteFregly2016Muscle does):

- tendon: fT(lT~) = c1 exp(kT (lT~ - c2)) - c1 exp(kT (1 - c2)), so fT(1) = 0 for every kT
  (the seed's curve, minus c3 = 0.25, gives fT(1) = -0.0118 and falls towards -0.25);
- passive fiber: fpas(lM~) = (exp(kpe (lM~ - 1) / e0) - o) / (exp(kpe) - o) with
  o = exp(kpe (lmin - 1) / e0), lmin = 0.2, so fpas(0.2) = 0, fpas(1 + e0) = 1 and fpas >= 0 over
  every admissible fiber length (the seed's curve is negative below lM~ = 1, down to -0.019).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

# Tendon force-length: fT = c1 exp(kT (lT - c2)) - shift(kT), shift = c1 exp(kT (1 - c2)) so fT(1) = 0
TENDON_C1 = 0.2
TENDON_C2 = 0.995
DEFAULT_TENDON_STIFFNESS = 35.0

# Active force-length: three Gaussians b1 exp(-0.5 (l - b2)^2 / (b3 + b4 l)^2)
ACTIVE_FL_COEFFICIENTS = (
    (0.814483478343008, 1.05503342897057, 0.162384573599574, 0.0633034484654646),
    (0.433004984392647, 0.716775413397760, -0.0299471169706956, 0.200356847296188),
    (0.1, 1.0, 0.353553390593274, 0.0),
)

# Passive force-length: (exp(kpe (l - 1) / e0) - o) / (exp(kpe) - o), o = exp(kpe (lmin - 1) / e0)
PASSIVE_KPE = 4.0
PASSIVE_E0 = 0.6
#: The shortest admissible normalized fiber length; the passive curve is zero there.
MIN_NORM_FIBER_LENGTH = 0.2
PASSIVE_OFFSET = float(np.exp(PASSIVE_KPE * (MIN_NORM_FIBER_LENGTH - 1.0) / PASSIVE_E0))

# Force-velocity: fv = d1 log(d2 v + d3 + sqrt((d2 v + d3)^2 + 1)) + d4 = d1 asinh(d2 v + d3) + d4 (asinh: fewer
# operations in its derivatives, and no cancellation where d2 v + d3 is very negative)
FV_D1 = -0.318
FV_D2 = -8.149
FV_D3 = -0.374
FV_D4 = 0.886

# Activation dynamics (seed): tau_a, tau_d (s) and tanh smoothing b.
ACTIVATION_TIME_CONSTANT = 0.01
DEACTIVATION_TIME_CONSTANT = 0.04
ACTIVATION_SMOOTHING = 0.1


def _is_casadi(*values: Any) -> bool:
    return any(isinstance(v, (ca.SX, ca.MX, ca.DM)) for v in values)


def _exp(x: Any) -> Any:
    return ca.exp(x) if _is_casadi(x) else np.exp(x)


def _log(x: Any) -> Any:
    return ca.log(x) if _is_casadi(x) else np.log(x)


def _sqrt(x: Any) -> Any:
    return ca.sqrt(x) if _is_casadi(x) else np.sqrt(x)


def _asinh(x: Any) -> Any:
    return ca.asinh(x) if _is_casadi(x) else np.arcsinh(x)


def _sinh(x: Any) -> Any:
    return ca.sinh(x) if _is_casadi(x) else np.sinh(x)


def _tanh(x: Any) -> Any:
    return ca.tanh(x) if _is_casadi(x) else np.tanh(x)


# --- tendon -----------------------------------------------------------------------------------

def tendon_shift(stiffness: Any = DEFAULT_TENDON_STIFFNESS) -> Any:
    """The constant subtracted from the tendon curve so that fT(1) = 0 (0.2118 with kT = 35)."""
    return TENDON_C1 * _exp(stiffness * (1.0 - TENDON_C2))


def tendon_force_length(norm_tendon_length: Any, stiffness: Any = DEFAULT_TENDON_STIFFNESS) -> Any:
    """Normalized tendon force fT(lT~): 0 at slack length, 1 at about 1.04 lT~ with kT = 35."""
    return TENDON_C1 * _exp(stiffness * (norm_tendon_length - TENDON_C2)) - tendon_shift(stiffness)


def tendon_force_length_derivative(norm_tendon_length: Any, stiffness: Any = DEFAULT_TENDON_STIFFNESS) -> Any:
    """d fT / d lT~."""
    return TENDON_C1 * stiffness * _exp(stiffness * (norm_tendon_length - TENDON_C2))


def tendon_length_from_force(norm_tendon_force: Any, stiffness: Any = DEFAULT_TENDON_STIFFNESS) -> Any:
    """Inverse of the tendon curve: lT~ from fT (defined for fT > -shift)."""
    return _log((norm_tendon_force + tendon_shift(stiffness)) / TENDON_C1) / stiffness + TENDON_C2


def tendon_stiffness_from_force(norm_tendon_force: Any, stiffness: Any = DEFAULT_TENDON_STIFFNESS) -> Any:
    """d fT / d lT~ written as a function of fT: kT (fT + shift)."""
    return stiffness * (norm_tendon_force + tendon_shift(stiffness))


# --- fiber ------------------------------------------------------------------------------------

def active_force_length(norm_fiber_length: Any) -> Any:
    """Active force-length multiplier (about 1 at lM~ = 1)."""
    total = 0.0
    for b1, b2, b3, b4 in ACTIVE_FL_COEFFICIENTS:
        width = b3 + b4 * norm_fiber_length
        total = total + b1 * _exp(-0.5 * (norm_fiber_length - b2) ** 2 / width ** 2)
    return total


def passive_force_length(norm_fiber_length: Any) -> Any:
    """Passive fiber force multiplier (0 at lM~ = 0.2, 0.018 at lM~ = 1, 1 at lM~ = 1 + e0)."""
    return ((_exp(PASSIVE_KPE * (norm_fiber_length - 1.0) / PASSIVE_E0) - PASSIVE_OFFSET)
            / (np.exp(PASSIVE_KPE) - PASSIVE_OFFSET))


def force_velocity(norm_fiber_velocity: Any) -> Any:
    """Force-velocity multiplier; v~ = -1 is maximal shortening, fv(0) ~= 1."""
    return FV_D1 * _asinh(FV_D2 * norm_fiber_velocity + FV_D3) + FV_D4


def force_velocity_inverse(fv: Any) -> Any:
    """Normalized fiber velocity from the force-velocity multiplier (exact inverse)."""
    return (_sinh((fv - FV_D4) / FV_D1) - FV_D3) / FV_D2


# --- pennation (constant thickness) -----------------------------------------------------------

def cos_pennation(norm_fiber_length: Any, sin_alpha0: Any) -> Any:
    """cos(alpha) from lM sin(alpha) = lMopt sin(alpha0)."""
    return _sqrt(1.0 - (sin_alpha0 / norm_fiber_length) ** 2)


def fiber_length_along_tendon(norm_fiber_length: Any, sin_alpha0: Any) -> Any:
    """lM cos(alpha) / lMopt."""
    return _sqrt(norm_fiber_length ** 2 - sin_alpha0 ** 2)


def fiber_length_from_projection(norm_projected_length: Any, sin_alpha0: Any) -> Any:
    """lM~ from its projection lM cos(alpha) / lMopt."""
    return _sqrt(norm_projected_length ** 2 + sin_alpha0 ** 2)


# --- activation dynamics ----------------------------------------------------------------------

def activation_derivative(excitation: Any, activation: Any,
                          tau_a: float = ACTIVATION_TIME_CONSTANT,
                          tau_d: float = DEACTIVATION_TIME_CONSTANT,
                          b: float = ACTIVATION_SMOOTHING) -> Any:
    """da/dt of the seed (De Groote 2016, eq. 1-2)."""
    f = 0.5 * _tanh(b * (excitation - activation))
    rate = (f + 0.5) / (tau_a * (0.5 + 1.5 * activation)) + (0.5 + 1.5 * activation) * (0.5 - f) / tau_d
    return rate * (excitation - activation)


# --- muscle-tendon equilibrium ------------------------------------------------------------------

def fiber_force_along_tendon(activation: Any, norm_fiber_length: Any, norm_fiber_velocity: Any,
                             sin_alpha0: Any) -> Any:
    """(a fact fv + fpas) cos(alpha): the normalized fiber force projected on the tendon."""
    cos_alpha = cos_pennation(norm_fiber_length, sin_alpha0)
    return (activation * active_force_length(norm_fiber_length) * force_velocity(norm_fiber_velocity)
            + passive_force_length(norm_fiber_length)) * cos_alpha


def rigid_tendon_state(muscle_tendon_length: Any, muscle_tendon_velocity: Any, optimal_fiber_length: Any,
                       tendon_slack_length: Any, sin_alpha0: Any, max_contraction_velocity: Any
                       ) -> tuple[Any, Any, Any]:
    """Fiber length, normalized fiber velocity and cos(alpha) when the tendon is rigid at slack length."""
    projected = (muscle_tendon_length - tendon_slack_length) / optimal_fiber_length
    norm_length = fiber_length_from_projection(projected, sin_alpha0)
    cos_alpha = projected / norm_length
    norm_velocity = muscle_tendon_velocity * cos_alpha / (max_contraction_velocity * optimal_fiber_length)
    return norm_length, norm_velocity, cos_alpha


def activation_from_force(norm_tendon_force: Any, norm_fiber_length: Any, norm_fiber_velocity: Any,
                          sin_alpha0: Any) -> Any:
    """Invert the equilibrium for a: a = (fT / cos(alpha) - fpas) / (fact fv)."""
    cos_alpha = cos_pennation(norm_fiber_length, sin_alpha0)
    return ((norm_tendon_force / cos_alpha - passive_force_length(norm_fiber_length))
            / (active_force_length(norm_fiber_length) * force_velocity(norm_fiber_velocity)))


def excitation_from_activation(activation: Any, activation_rate: Any,
                               tau_a: float = ACTIVATION_TIME_CONSTANT,
                               tau_d: float = DEACTIVATION_TIME_CONSTANT,
                               b: float = ACTIVATION_SMOOTHING, iterations: int = 30) -> Any:
    """Invert the activation dynamics for e given a and da/dt (NumPy, Newton's method)."""
    a = np.asarray(activation, dtype=float)
    target = np.asarray(activation_rate, dtype=float)
    e = a + target * tau_a * (0.5 + 1.5 * a)  # the b -> 0 limit with f ~ 0 is a good start
    for _ in range(iterations):
        f = 0.5 * np.tanh(b * (e - a))
        c = 0.5 + 1.5 * a
        rate = (f + 0.5) / (tau_a * c) + c * (0.5 - f) / tau_d
        df_de = 0.5 * b * (1 - np.tanh(b * (e - a)) ** 2)
        drate_de = df_de / (tau_a * c) - c * df_de / tau_d
        residual = rate * (e - a) - target
        slope = drate_de * (e - a) + rate
        e = e - residual / slope
    return e
