"""Transcriptions of x' = f(x, u) on a mesh: where the variables live, the defects and the quadrature.

Both schemes put states and controls at every *point*; they differ only in their points, their
defect constraints and their quadrature weights (as in Moco's CasOC transcriptions).

- ``trapezoidal``: points are the N+1 mesh nodes; x_{k+1} - x_k - h/2 (f_k + f_{k+1}) = 0.
- ``hermite-simpson`` (separated form): points are nodes and interval midpoints (2N+1); per interval
  x_m - (x_k + x_{k+1})/2 - h/8 (f_k - f_{k+1}) = 0 and x_{k+1} - x_k - h/6 (f_k + 4 f_m + f_{k+1}) = 0;
  Simpson quadrature. Fourth-order accurate in the states.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np


def trapezoid_weights(times: np.ndarray) -> np.ndarray:
    """Trapezoidal-rule weights w (s) with sum_k w_k f(t_k) ~ the integral of f over ``times``."""
    times = np.asarray(times, dtype=float)
    if len(times) < 2:
        return np.ones(len(times))
    h = np.diff(times)
    w = np.zeros_like(times)
    w[:-1] += h / 2
    w[1:] += h / 2
    return w


class Transcription:
    """Interface of a collocation scheme over a given mesh (node times)."""

    name: str = ""

    def __init__(self, mesh: np.ndarray) -> None:
        self.mesh = np.asarray(mesh, dtype=float)
        self.h = np.diff(self.mesh)

    @property
    def n_intervals(self) -> int:
        return len(self.h)

    def points(self) -> np.ndarray:
        raise NotImplementedError

    def node_indices(self) -> np.ndarray:
        """Indices of the mesh nodes among the points."""
        raise NotImplementedError

    def defects(self, x: Any, xdot: Any) -> Any:
        """Defect constraints (rows: states; columns: one or two per interval) from points-by-column x, f."""
        raise NotImplementedError

    def quadrature_weights(self) -> np.ndarray:
        """w with sum_j w_j L(t_j) ~ integral of L over the mesh."""
        raise NotImplementedError


def _row(values: np.ndarray) -> ca.DM:
    return ca.DM(np.asarray(values, dtype=float).reshape(1, -1))


def _scale_columns(matrix: Any, weights: np.ndarray) -> Any:
    """matrix with column j multiplied by weights[j] (works for SX and NumPy)."""
    if isinstance(matrix, np.ndarray):
        return matrix * weights[None, :]
    return matrix * ca.repmat(_row(weights), matrix.size1(), 1)


class Trapezoidal(Transcription):
    name = "trapezoidal"

    def points(self) -> np.ndarray:
        return self.mesh

    def node_indices(self) -> np.ndarray:
        return np.arange(len(self.mesh))

    def defects(self, x, xdot):
        n = self.n_intervals
        return x[:, 1:n + 1] - x[:, 0:n] - _scale_columns(xdot[:, 0:n] + xdot[:, 1:n + 1], self.h / 2)

    def quadrature_weights(self):
        return trapezoid_weights(self.mesh)


class HermiteSimpson(Transcription):
    name = "hermite-simpson"

    def points(self) -> np.ndarray:
        pts = np.empty(2 * self.n_intervals + 1)
        pts[0::2] = self.mesh
        pts[1::2] = 0.5 * (self.mesh[:-1] + self.mesh[1:])
        return pts

    def node_indices(self) -> np.ndarray:
        return np.arange(0, 2 * self.n_intervals + 1, 2)

    def defects(self, x, xdot):
        n = self.n_intervals
        start, mid, end = list(range(0, 2 * n, 2)), list(range(1, 2 * n, 2)), list(range(2, 2 * n + 1, 2))
        interpolation = (x[:, mid] - 0.5 * (x[:, start] + x[:, end])
                         - _scale_columns(xdot[:, start] - xdot[:, end], self.h / 8))
        simpson = (x[:, end] - x[:, start]
                   - _scale_columns(xdot[:, start] + 4 * xdot[:, mid] + xdot[:, end], self.h / 6))
        if isinstance(x, np.ndarray):
            return np.concatenate([interpolation, simpson], axis=0)
        return ca.vertcat(interpolation, simpson)

    def quadrature_weights(self):
        w = np.zeros(2 * self.n_intervals + 1)
        w[0:-1:2] += self.h / 6
        w[1::2] += 4 * self.h / 6
        w[2::2] += self.h / 6
        return w


TRANSCRIPTIONS: dict[str, type[Transcription]] = {cls.name: cls for cls in (Trapezoidal, HermiteSimpson)}


def make_transcription(name: str, mesh: np.ndarray) -> Transcription:
    return TRANSCRIPTIONS[name](mesh)
