"""Muscle-tendon contraction dynamics in the four formulations of De Groote et al. (2016), plus rigid tendon.

Each formulation maps activation ``a``, its contraction state ``s`` (normalized fiber length or
normalized tendon force) and, for the implicit ones, an extra control ``v`` to:
``sdot`` (ds/dt), ``residual`` (the Hill equilibrium, an algebraic path constraint; implicit only),
and the normalized tendon force, fiber length and fiber velocity. All operands are [M, K]
matrices (CasADi SX for the NLP, or NumPy for checks); parameters come tiled to the same shape.

- fiber-length-explicit (1): s = lM~;  ds/dt = vmax * fv^-1((fT/cos(alpha) - fpas) / (a fact)).
- tendon-force-explicit (2): s = fT;   ds/dt = dfT/dlT~ * vT / lTs with vM from the same inversion.
- fiber-length-implicit (3): s = lM~, v = vM~ in [-1, 1]; ds/dt = vmax v; fT - (a fact fv(v) + fpas) cos = 0.
- tendon-force-implicit (4): s = fT, v = dfT/dt / 10; ds/dt = 10 v; vM from vT; same equilibrium.

One feasible set for all four (:func:`contraction_state_bounds`): at every point the fiber length
lies in [lmin, 3] lMopt and the tendon force in [-0.05, 5] Fmax. Because fT falls monotonically
with lM at a given lMT, each box maps onto a box of the other state, so the fiber-length
formulations get the time-varying fiber-length bounds that the force box implies and the
tendon-force ones the force bounds that the length box implies: a point feasible in one
formulation is feasible in all. Where the data leave no room (lMT so short that even the
shortest fiber needs a compressed tendon), the bound collapses to that single, shortest state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from . import muscle as mm
from .muscle_set import MuscleSet

#: Normalized tendon-force box of every compliant formulation. The model itself keeps fT >= 0 (the
#: equilibrium gives fT = (a fL fv + fpas) cos(alpha), with fpas >= 0 and fv >= fv(-1) = 0.012 > 0),
#: so the small negative margin is never used by a solution; it keeps the explicit formulations'
#: velocity inversion away from the slack-tendon edge while IPOPT iterates (at 0 they fail from the
#: static guess on the walking data).
TENDON_FORCE_BOUNDS = (-0.05, 5.0)
#: Longest admissible normalized fiber length (the plausibility check refuses data that need more).
MAX_FIBER_LENGTH = 3.0
#: Scale of the tendon-force derivative control of formulation 4: dfT/dt = TENDON_FORCE_RATE_SCALE * v.
TENDON_FORCE_RATE_SCALE = 10.0
TENDON_FORCE_RATE_BOUND = 100.0  # |v| bound, i.e. |dfT/dt| <= 1000 / s


@dataclass(frozen=True)
class TiledMuscles:
    """Muscle parameters tiled to [M, K] (as the caller's array type) for elementwise expressions."""

    optimal_fiber_length: Any
    tendon_slack_length: Any
    sin_alpha0: Any
    max_contraction_velocity: Any
    tendon_stiffness: Any
    passive_scale: Any

    @classmethod
    def tile(cls, muscles: MuscleSet, n_points: int, wrap: Any = np.asarray) -> "TiledMuscles":
        def rep(col: np.ndarray) -> Any:
            return wrap(np.repeat(col, n_points, axis=1))

        return cls(rep(muscles.optimal_fiber_length), rep(muscles.tendon_slack_length), rep(muscles.sin_alpha0),
                   rep(muscles.max_contraction_velocity), rep(muscles.tendon_stiffness), rep(muscles.passive_scale))


def passive_force(norm_fiber_length: Any, p: TiledMuscles) -> Any:
    """The passive fiber force multiplier, zero where passive forces are ignored."""
    return p.passive_scale * mm.passive_force_length(norm_fiber_length)


def fiber_length_at_force(norm_tendon_force: Any, lmt: Any, p: TiledMuscles) -> Any:
    """The normalized fiber length at which the tendon carries ``norm_tendon_force`` (NumPy)."""
    tendon_length = mm.tendon_length_from_force(norm_tendon_force, p.tendon_stiffness)
    projected = np.maximum((lmt - tendon_length * p.tendon_slack_length) / p.optimal_fiber_length, 0.0)
    return mm.fiber_length_from_projection(projected, p.sin_alpha0)


def tendon_force_at_length(norm_fiber_length: Any, lmt: Any, p: TiledMuscles) -> Any:
    """The normalized tendon force when the fiber has length ``norm_fiber_length`` (NumPy)."""
    return _fiber_length_geometry(norm_fiber_length, lmt, p)[1]


def contraction_state_bounds(muscles: MuscleSet, lmt: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per-point bounds ([M, K]) of both contraction states that describe one feasible set.

    ``lmt`` is [M, K]. Returns {"fiber_length": (lo, hi), "tendon_force": (lo, hi)}: the fiber
    length box [lmin, 3] intersected with what the tendon-force box [-0.05, 5] allows at each lMT,
    and the same set expressed in tendon force.
    """
    p = TiledMuscles.tile(muscles, lmt.shape[1])
    lmin = np.broadcast_to(muscles.min_norm_fiber_length, lmt.shape)
    f_low, f_high = TENDON_FORCE_BOUNDS
    longest = np.clip(fiber_length_at_force(np.full(lmt.shape, f_low), lmt, p), lmin, MAX_FIBER_LENGTH)
    shortest = np.clip(fiber_length_at_force(np.full(lmt.shape, f_high), lmt, p), lmin, MAX_FIBER_LENGTH)
    return {"fiber_length": (shortest, longest),
            "tendon_force": (tendon_force_at_length(longest, lmt, p), tendon_force_at_length(shortest, lmt, p))}


@dataclass(frozen=True)
class Contraction:
    """What a formulation computes at every point."""

    sdot: Any | None
    residual: Any | None
    norm_tendon_force: Any
    norm_fiber_length: Any
    norm_fiber_velocity: Any


class Formulation:
    """Interface: bounds on the contraction state and extra control, and the contraction equations."""

    name: str = ""
    has_state: bool = True
    implicit: bool = False
    state_kind: str = ""  # "fiber_length" or "tendon_force"

    @property
    def velocity_path_constraint(self) -> bool:
        """Whether |vM~| <= 1 must be a path constraint (it is a control bound in fiber-length-implicit).

        Bounding the fiber velocity in every compliant formulation keeps the four feasible sets,
        and so their optima, the same.
        """
        return self.has_state and not (self.implicit and self.state_kind == "fiber_length")

    def state_bounds(self, muscles: MuscleSet, lmt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """[M, K] bounds of the contraction state at the points whose lMT is ``lmt`` ([M, K])."""
        return contraction_state_bounds(muscles, lmt)[self.state_kind]

    def control_bounds(self, muscles: MuscleSet) -> tuple[np.ndarray, np.ndarray]:
        if self.state_kind == "fiber_length":
            return np.full(muscles.size, -1.0), np.full(muscles.size, 1.0)
        return np.full(muscles.size, -TENDON_FORCE_RATE_BOUND), np.full(muscles.size, TENDON_FORCE_RATE_BOUND)

    def contraction(self, a: Any, s: Any, v: Any, lmt: Any, vmt: Any, p: TiledMuscles) -> Contraction:
        raise NotImplementedError

    def state_from_force(self, norm_tendon_force: np.ndarray, lmt: np.ndarray, p: TiledMuscles) -> np.ndarray:
        """The contraction state that goes with a tendon force (for initial guesses)."""
        if self.state_kind == "tendon_force":
            return norm_tendon_force
        return fiber_length_at_force(np.maximum(norm_tendon_force, TENDON_FORCE_BOUNDS[0]), lmt, p)

    def isometric_state(self, activation: np.ndarray, lmt: np.ndarray, p: TiledMuscles,
                        lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """The state at which fiber and tendon balance with zero fiber velocity (NumPy bisection).

        Used for the ``constant`` guess: it keeps the explicit formulations' velocity inversion finite.
        """
        if self.state_kind == "tendon_force":  # bisect on the fiber length, whatever the state
            lower, upper = fiber_length_at_force(upper, lmt, p), fiber_length_at_force(lower, lmt, p)
        low = np.broadcast_to(lower, activation.shape).astype(float).copy()
        high = np.broadcast_to(upper, activation.shape).astype(float).copy()
        for _ in range(60):  # tendon force falls and fiber force rises with fiber length
            middle = 0.5 * (low + high)
            cos_alpha, tendon_force = _fiber_length_geometry(middle, lmt, p)
            fiber_force = _equilibrium(activation, middle, 0.0, cos_alpha, 0.0, p)
            excess = tendon_force + fiber_force  # fT - (a fact fv(0) + fpas) cos
            low = np.where(excess > 0, middle, low)
            high = np.where(excess > 0, high, middle)
        fiber_length = 0.5 * (low + high)
        if self.state_kind == "fiber_length":
            return fiber_length
        return _fiber_length_geometry(fiber_length, lmt, p)[1]

    def control_from_state_rate(self, sdot: np.ndarray, p: TiledMuscles) -> np.ndarray:
        """The extra control that produces a given ds/dt (implicit formulations; for guesses)."""
        if self.state_kind == "fiber_length":
            return sdot / p.max_contraction_velocity
        return sdot / TENDON_FORCE_RATE_SCALE


def _fiber_length_geometry(s: Any, lmt: Any, p: TiledMuscles) -> tuple[Any, Any]:
    """cos(alpha) and normalized tendon force from a normalized fiber length."""
    projected = mm.fiber_length_along_tendon(s, p.sin_alpha0)
    cos_alpha = projected / s
    tendon_length = (lmt - projected * p.optimal_fiber_length) / p.tendon_slack_length
    return cos_alpha, mm.tendon_force_length(tendon_length, p.tendon_stiffness)


def _tendon_force_geometry(s: Any, lmt: Any, p: TiledMuscles) -> tuple[Any, Any]:
    """Normalized fiber length and cos(alpha) from a normalized tendon force."""
    tendon_length = mm.tendon_length_from_force(s, p.tendon_stiffness)
    projected = (lmt - tendon_length * p.tendon_slack_length) / p.optimal_fiber_length
    fiber_length = mm.fiber_length_from_projection(projected, p.sin_alpha0)
    return fiber_length, projected / fiber_length


def _velocity_from_force(a: Any, fiber_length: Any, cos_alpha: Any, tendon_force: Any, p: TiledMuscles) -> Any:
    """Invert the equilibrium for the normalized fiber velocity (explicit formulations; divides by a)."""
    fv = (tendon_force / cos_alpha - passive_force(fiber_length, p)) / (a * mm.active_force_length(fiber_length))
    return mm.force_velocity_inverse(fv)


def _equilibrium(a: Any, fiber_length: Any, velocity: Any, cos_alpha: Any, tendon_force: Any,
                 p: TiledMuscles) -> Any:
    return tendon_force - (a * mm.active_force_length(fiber_length) * mm.force_velocity(velocity)
                           + passive_force(fiber_length, p)) * cos_alpha


class FiberLengthExplicit(Formulation):
    name, implicit, state_kind = "fiber-length-explicit", False, "fiber_length"

    def contraction(self, a, s, v, lmt, vmt, p):
        cos_alpha, tendon_force = _fiber_length_geometry(s, lmt, p)
        velocity = _velocity_from_force(a, s, cos_alpha, tendon_force, p)
        return Contraction(p.max_contraction_velocity * velocity, None, tendon_force, s, velocity)


class FiberLengthImplicit(Formulation):
    name, implicit, state_kind = "fiber-length-implicit", True, "fiber_length"

    def contraction(self, a, s, v, lmt, vmt, p):
        cos_alpha, tendon_force = _fiber_length_geometry(s, lmt, p)
        return Contraction(p.max_contraction_velocity * v, _equilibrium(a, s, v, cos_alpha, tendon_force, p),
                           tendon_force, s, v)


def _tendon_rate(tendon_force: Any, vmt: Any, velocity: Any, cos_alpha: Any, p: TiledMuscles) -> Any:
    """dfT/dt from the tendon velocity vT = vMT - vM / cos(alpha)."""
    fiber_velocity = velocity * p.max_contraction_velocity * p.optimal_fiber_length
    tendon_velocity = vmt - fiber_velocity / cos_alpha
    return mm.tendon_stiffness_from_force(tendon_force, p.tendon_stiffness) * tendon_velocity / p.tendon_slack_length


class TendonForceExplicit(Formulation):
    name, implicit, state_kind = "tendon-force-explicit", False, "tendon_force"

    def contraction(self, a, s, v, lmt, vmt, p):
        fiber_length, cos_alpha = _tendon_force_geometry(s, lmt, p)
        velocity = _velocity_from_force(a, fiber_length, cos_alpha, s, p)
        return Contraction(_tendon_rate(s, vmt, velocity, cos_alpha, p), None, s, fiber_length, velocity)


class TendonForceImplicit(Formulation):
    name, implicit, state_kind = "tendon-force-implicit", True, "tendon_force"

    def contraction(self, a, s, v, lmt, vmt, p):
        fiber_length, cos_alpha = _tendon_force_geometry(s, lmt, p)
        rate = TENDON_FORCE_RATE_SCALE * v
        tendon_velocity = rate * p.tendon_slack_length / mm.tendon_stiffness_from_force(s, p.tendon_stiffness)
        fiber_velocity = (vmt - tendon_velocity) * cos_alpha
        velocity = fiber_velocity / (p.max_contraction_velocity * p.optimal_fiber_length)
        return Contraction(rate, _equilibrium(a, fiber_length, velocity, cos_alpha, s, p), s, fiber_length, velocity)


class RigidTendon(Formulation):
    """No contraction state: the tendon stays at slack length, so the fiber follows lMT."""

    name, has_state, implicit, state_kind = "rigid-tendon", False, False, ""

    def __init__(self, implicit: bool) -> None:
        self.implicit = implicit

    def contraction(self, a, s, v, lmt, vmt, p):
        projected = (lmt - p.tendon_slack_length) / p.optimal_fiber_length
        fiber_length = mm.fiber_length_from_projection(projected, p.sin_alpha0)
        cos_alpha = projected / fiber_length
        velocity = vmt * cos_alpha / (p.max_contraction_velocity * p.optimal_fiber_length)
        tendon_force = (a * mm.active_force_length(fiber_length) * mm.force_velocity(velocity)
                        + passive_force(fiber_length, p)) * cos_alpha
        return Contraction(None, None, tendon_force, fiber_length, velocity)


FORMULATION_CLASSES: dict[str, type[Formulation]] = {
    cls.name: cls for cls in (FiberLengthExplicit, TendonForceExplicit, FiberLengthImplicit, TendonForceImplicit)
}


def make_formulation(name: str, tendon: str = "compliant") -> Formulation:
    """The formulation object for a method name; rigid tendons replace the contraction dynamics."""
    cls = FORMULATION_CLASSES[name]
    if tendon == "rigid":
        return RigidTendon(cls.implicit)
    return cls()
