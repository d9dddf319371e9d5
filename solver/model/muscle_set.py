"""Muscle parameters of a problem as column vectors, ready for vectorized model expressions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import GaitData
from .slack import min_norm_fiber_length, shortest_taut_length


@dataclass(frozen=True)
class MuscleSet:
    """Per-muscle parameter vectors [M, 1] (column vectors broadcast against [M, K] signals)."""

    names: tuple[str, ...]
    max_isometric_force: np.ndarray
    optimal_fiber_length: np.ndarray
    tendon_slack_length: np.ndarray
    sin_alpha0: np.ndarray
    max_contraction_velocity: np.ndarray
    tendon_stiffness: np.ndarray
    #: 1 where passive fiber forces act, 0 where they are ignored (``passive_fiber_forces: false``).
    passive_scale: np.ndarray

    @property
    def size(self) -> int:
        return len(self.names)

    @property
    def min_norm_fiber_length(self) -> np.ndarray:
        """Lower fiber-length bound: 0.2 lMopt, or above the pennation singularity (alpha < 72 deg)."""
        return min_norm_fiber_length(self.sin_alpha0)

    @property
    def shortest_taut_length(self) -> np.ndarray:
        """[M, 1] the shortest lMT (m) at which the tendon is not slack (see :mod:`solver.model.slack`)."""
        return shortest_taut_length(self.optimal_fiber_length, self.tendon_slack_length, self.sin_alpha0)

    @classmethod
    def from_data(cls, data: GaitData, tendon_stiffness: float | None = None,
                  passive_fiber_forces: bool = True) -> "MuscleSet":
        """The problem's muscles; ``tendon_stiffness`` replaces every muscle's kT when given."""

        def col(values: np.ndarray) -> np.ndarray:
            return np.asarray(values, dtype=float).reshape(-1, 1)

        stiffness = data.muscle_array("tendon_stiffness")
        if tendon_stiffness is not None:
            stiffness = np.full_like(stiffness, tendon_stiffness)
        return cls(
            names=tuple(data.muscle_names),
            max_isometric_force=col(data.muscle_array("max_isometric_force")),
            optimal_fiber_length=col(data.muscle_array("optimal_fiber_length")),
            tendon_slack_length=col(data.muscle_array("tendon_slack_length")),
            sin_alpha0=col(np.sin(data.muscle_array("pennation_angle_at_optimal"))),
            max_contraction_velocity=col(data.muscle_array("max_contraction_velocity")),
            tendon_stiffness=col(stiffness),
            passive_scale=np.full((data.n_muscles, 1), 1.0 if passive_fiber_forces else 0.0),
        )
