"""Muscle energy models: Bhargava et al. (2004), Umberger (2010) and Uchida et al. (2016), in smoothed form.

Each model maps the muscle states (:class:`EnergyInputs`) to the metabolic rate of every muscle (W),
without the basal rate. The forms follow OpenSim 4.6 term by term: ``bhargava2004`` is Moco's
``Bhargava2004SmoothedMuscleMetabolics`` with its defaults and ``use_smoothing`` on (tanh, smoothing 10);
``umberger2010`` and ``uchida2016`` are ``Umberger2010MuscleMetabolicsProbe`` with its three switches
off (Umberger 2010 as published) and on (its defaults: Bhargava's recruitment, negative mechanical work
with 4x the lengthening heat, total power kept non-negative, as Uchida et al. 2016 modified it). Every
``if`` of those is a tanh step here (Falisse et al. 2019's smoothing), so that the same functions can
enter a cost; ``smoothing=None`` gives the exact conditionals. Inputs may be NumPy or CasADi values.
Fiber velocity is positive when lengthening.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

#: Bhargava et al. (2004): activation and maintenance heat constants (W/kg), slow and fast twitch.
BHARGAVA_ACTIVATION = (40.0, 133.0)
BHARGAVA_MAINTENANCE = (74.0, 111.0)
#: Bhargava's maintenance heat dependence on normalized fiber length (OpenSim's piecewise-linear curve).
BHARGAVA_LENGTH_CURVE = ((0.0, 0.5, 1.0, 1.5, 10.0), (0.5, 0.5, 1.0, 0.0, 0.0))
#: Shortening heat coefficient of Anderson (1999) used when the force-dependent one is off (OpenSim's default).
BHARGAVA_SHORTENING = 0.25
#: Moco's smoothing constants of the velocity (s/m), power (1/W) and heat-rate (kg/W) conditions.
BHARGAVA_SMOOTHING = 10.0
#: Umberger et al. (2003, 2010): aerobic scaling factor S, maximal slow-twitch shortening heat (W/kg).
UMBERGER_AEROBIC_FACTOR = 1.5
UMBERGER_MAX_SLOW_SHORTENING = 100.0
#: Smoothing of the Umberger-family conditions (their arguments are in 1/s, W/kg and unitless).
UMBERGER_SMOOTHING = 1000.0
#: The minimum total heat rate per muscle (W/kg), Umberger et al. (2003) p. 104.
MIN_HEAT_RATE = 1.0


@dataclass(frozen=True)
class EnergyInputs:
    """Muscle states [points, muscles] and parameters [muscles], SI units (forces along the fiber)."""

    excitation: Any
    activation: Any
    norm_fiber_length: Any
    fiber_velocity: Any  # m/s, positive lengthening
    active_fiber_force: Any  # N, a fl fv Fmax
    passive_fiber_force: Any  # N, Fmax fpas
    active_force_length: Any  # fl(lM~)
    max_isometric_force: Any
    optimal_fiber_length: Any
    max_contraction_velocity: Any  # lMopt/s
    mass: Any  # kg
    slow_twitch: Any  # fraction 0..1


def _casadi(x: Any) -> bool:
    """Whether x is a CasADi value (casadi is imported only then: OpenSim's check runs where it cannot load)."""
    return type(x).__module__.startswith("casadi")


def _ca() -> Any:
    import casadi

    return casadi


def _fn(name: str) -> Callable[[Any], Any]:
    return lambda x: getattr(_ca(), name)(x) if _casadi(x) else getattr(np, name)(x)


def _max(x: Any, bound: float) -> Any:
    return _ca().fmax(x, bound) if _casadi(x) else np.maximum(x, bound)


def _min(x: Any, bound: float) -> Any:
    return _ca().fmin(x, bound) if _casadi(x) else np.minimum(x, bound)


_tanh, _sin, _cos, _tan = _fn("tanh"), _fn("sin"), _fn("cos"), _fn("tan")


def step(x: Any, smoothing: float | None) -> Any:
    """1 where x > 0, else 0; smoothed as 0.5 + 0.5 tanh(b x) (the tanh conditional of Moco)."""
    if smoothing is None:
        return _ca().if_else(x > 0, 1.0, 0.0) if _casadi(x) else (np.asarray(x) > 0).astype(float)
    return 0.5 + 0.5 * _tanh(smoothing * x)


def choose(condition: Any, left: Any, right: Any, smoothing: float | None) -> Any:
    """``left`` where condition <= 0, ``right`` where it is positive (Moco's ``m_conditional``)."""
    return left + (right - left) * step(condition, smoothing)


def piecewise_linear(x: Any, points: tuple[tuple[float, ...], tuple[float, ...]]) -> Any:
    """A piecewise-linear curve, extrapolated linearly past its ends as OpenSim's PiecewiseLinearFunction."""
    xs, ys = points
    value = ys[0] + (ys[1] - ys[0]) / (xs[1] - xs[0]) * (x - xs[0])
    for k in range(1, len(xs) - 1):
        left = (ys[k] - ys[k - 1]) / (xs[k] - xs[k - 1])
        right = (ys[k + 1] - ys[k]) / (xs[k + 1] - xs[k])
        hinge = x - xs[k]
        value = value + (right - left) * _max(hinge, 0.0)
    return value


def twitch_excitations(excitation: Any, slow_twitch: Any) -> tuple[Any, Any]:
    """Bhargava's recruitment: slow-twitch r sin(pi e / 2) and fast-twitch (1 - r)(1 - cos(pi e / 2))."""
    return (slow_twitch * _sin(0.5 * math.pi * excitation),
            (1.0 - slow_twitch) * (1.0 - _cos(0.5 * math.pi * excitation)))


def bhargava2004(x: EnergyInputs, smoothing: float | None = BHARGAVA_SMOOTHING) -> Any:
    """Metabolic rate (W) per muscle, Bhargava et al. (2004), as Moco's smoothed implementation."""
    slow, fast = twitch_excitations(x.excitation, x.slow_twitch)
    activation_heat = x.mass * (BHARGAVA_ACTIVATION[0] * slow + BHARGAVA_ACTIVATION[1] * fast)
    length_dependence = piecewise_linear(x.norm_fiber_length, BHARGAVA_LENGTH_CURVE)
    maintenance_heat = x.mass * length_dependence * (BHARGAVA_MAINTENANCE[0] * slow + BHARGAVA_MAINTENANCE[1] * fast)
    velocity = x.fiber_velocity + 1e-16
    total_force = x.active_fiber_force + x.passive_fiber_force
    alpha = choose(velocity, BHARGAVA_SHORTENING * total_force, 0.0, smoothing)
    shortening_heat = -alpha * velocity
    work = -x.active_fiber_force * x.fiber_velocity
    before = activation_heat + maintenance_heat + shortening_heat + work
    shortening_heat = shortening_heat - choose(-before, 0.0, before, smoothing)
    heat = activation_heat + maintenance_heat + shortening_heat
    heat = choose(-heat + MIN_HEAT_RATE * x.mass, heat, MIN_HEAT_RATE * x.mass, smoothing)
    return heat + work


def umberger(x: EnergyInputs, recruitment: bool, negative_work: bool, forbid_negative_power: bool,
             smoothing: float | None = UMBERGER_SMOOTHING) -> Any:
    """Metabolic rate (W) per muscle of OpenSim's ``Umberger2010MuscleMetabolicsProbe`` with its switches
    ``use_Bhargava_recruitment_model``, ``include_negative_mechanical_work``, ``forbid_negative_total_power``."""
    ratio = x.slow_twitch
    if recruitment:  # u_s / (u_s + u_f) = r / (r + (1 - r) tan(pi e / 4)): 1 at e = 0, with no 0 / 0
        ratio = x.slow_twitch / (x.slow_twitch + (1.0 - x.slow_twitch) * _tan(0.25 * math.pi * x.excitation))
    scale = x.excitation + 0.5 * (x.activation - x.excitation) * step(x.activation - x.excitation, smoothing)
    scale = _max(scale, 0.0)
    descending = step(x.norm_fiber_length - 1.0, smoothing)
    length_factor = 1.0 + (x.active_force_length - 1.0) * descending  # F_iso past lMopt, else 1
    unscaled = 128.0 * (1.0 - ratio) + 25.0
    am_heat = UMBERGER_AEROBIC_FACTOR * scale ** 0.6 * unscaled * (1.0 + (0.6 * x.active_force_length - 0.6)
                                                                   * descending)
    velocity = x.fiber_velocity / x.optimal_fiber_length  # lMopt/s, as Umberger (2003) p. 101
    alpha_fast = 153.0 / x.max_contraction_velocity
    alpha_slow = 100.0 / (x.max_contraction_velocity / 2.5)
    slow_rate = -alpha_slow * velocity
    slow_rate = _min(slow_rate, UMBERGER_MAX_SLOW_SHORTENING)
    shortening = UMBERGER_AEROBIC_FACTOR * scale ** 2 * (slow_rate * ratio - alpha_fast * velocity * (1.0 - ratio))
    lengthening = UMBERGER_AEROBIC_FACTOR * scale * (4.0 if negative_work else 0.3) * alpha_slow * velocity
    s_heat = choose(velocity, shortening, lengthening, smoothing) * length_factor
    force = _max(x.active_fiber_force, 0.0)
    work = -force * x.fiber_velocity / x.mass
    if not negative_work:
        work = choose(x.fiber_velocity, work, 0.0, smoothing)
    if forbid_negative_power:
        before = am_heat + s_heat + work
        s_heat = s_heat - choose(-before, 0.0, before, smoothing)
    heat = am_heat + s_heat
    heat = choose(MIN_HEAT_RATE - heat, heat, MIN_HEAT_RATE, smoothing)
    return (heat + work) * x.mass


def umberger2010(x: EnergyInputs, smoothing: float | None = UMBERGER_SMOOTHING) -> Any:
    """Umberger (2010): no negative work, 0.3x lengthening heat, fixed fiber-type fractions."""
    return umberger(x, recruitment=False, negative_work=False, forbid_negative_power=False, smoothing=smoothing)


def uchida2016(x: EnergyInputs, smoothing: float | None = UMBERGER_SMOOTHING) -> Any:
    """Uchida et al. (2016): Umberger (2010) with orderly recruitment, negative work and non-negative power."""
    return umberger(x, recruitment=True, negative_work=True, forbid_negative_power=True, smoothing=smoothing)


#: Each model by its option name.
MODELS: dict[str, Callable[..., Any]] = {"bhargava2004": bhargava2004, "umberger2010": umberger2010,
                                         "uchida2016": uchida2016}
