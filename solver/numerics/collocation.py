"""Transcriptions of x' = f(x, u) on a mesh: where the variables live, the defects and the quadrature.

Both schemes put states and controls at every *point*; they differ only in their points, their
defect constraints and their quadrature weights (as in Moco's CasOC transcriptions).

- ``trapezoidal``: points are the N+1 mesh nodes; x_{k+1} - x_k - h/2 (f_k + f_{k+1}) = 0.
- ``hermite-simpson`` (separated form): points are nodes and interval midpoints (2N+1); per interval
  x_m - (x_k + x_{k+1})/2 - h/8 (f_k - f_{k+1}) = 0 and x_{k+1} - x_k - h/6 (f_k + 4 f_m + f_{k+1}) = 0;
  Simpson quadrature. Fourth-order accurate in the states.
- ``radau`` (Radau IIA, 2 stages): points are nodes and t_k + h/3 (2N+1); per interval the quadratic
  through x_k, x_(k+1/3), x_(k+1) has slope f at t_k + h/3 and at t_(k+1); Radau quadrature.
  Third-order accurate and stiffly accurate. The dynamics at a node enter only the interval that
  ends there, so neighbouring intervals share only the node's states, not its controls: the KKT
  system's separators are half as wide as Hermite-Simpson's, and IPOPT's factorizations cheaper.

:meth:`Transcription.start_condition` gives rows for where t0 is no collocation point (Radau): the
first polynomial's slope equals f(t0) there; the caller applies them to the states whose rate at t0
depends on an otherwise free control (the activations), so the excitations at t0 are determined.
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
    #: Collocation points per mesh interval (the mesh's last node adds one more).
    points_per_interval: int = 1

    @classmethod
    def n_points(cls, intervals: int) -> int:
        """How many points ``intervals`` mesh intervals have."""
        return cls.points_per_interval * intervals + 1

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

    def start_condition(self, x: Any, xdot: Any) -> Any | None:
        """Extra equality rows at t0 (None where t0 is already a collocation point)."""
        return None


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
    points_per_interval = 2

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


def defect_rows(transcription: Transcription, x: Any, xdot: Any, start_states: list[int]) -> Any:
    """vec(defects) and, where the scheme has one, vec(start condition) on the states ``start_states``
    (SX or MX), in the order of the NLP's constraint vector."""
    rows = [ca.vec(transcription.defects(x, xdot))]
    start = transcription.start_condition(x[start_states, :], xdot[start_states, :]) if start_states else None
    if start is not None:
        rows.append(ca.vec(start))
    return ca.vertcat(*rows)


def lagrange_derivative_matrix(tau: np.ndarray) -> np.ndarray:
    """D[i, j] = d l_j / d tau at tau_i, for the Lagrange basis l_j on the nodes ``tau``."""
    out = np.zeros((len(tau), len(tau)))
    for j in range(len(tau)):
        others = np.delete(tau, j)
        basis = np.poly(others) / np.prod(tau[j] - others)
        out[:, j] = np.polyval(np.polyder(basis), tau)
    return out


class Radau(Transcription):
    """Two-stage Radau IIA collocation: nodes tau = 0, 1/3, 1 on each interval, collocation at 1/3 and 1."""

    name = "radau"
    points_per_interval = 2
    TAU = np.array([0.0, 1.0 / 3.0, 1.0])
    WEIGHTS = np.array([0.0, 0.75, 0.25])  # Radau quadrature on [0, 1], exact for quadratics

    def points(self) -> np.ndarray:
        pts = np.empty(2 * self.n_intervals + 1)
        pts[0::2] = self.mesh
        pts[1::2] = self.mesh[:-1] + self.h * self.TAU[1]
        return pts

    def node_indices(self) -> np.ndarray:
        return np.arange(0, 2 * self.n_intervals + 1, 2)

    def _slope_residual(self, row: int, x: Any, xdot: Any, columns: list[list[int]], at: list[int],
                        h: np.ndarray) -> Any:
        """h * (polynomial slope at TAU[row]) - h * f there, for the intervals whose points are ``columns``."""
        d = lagrange_derivative_matrix(self.TAU)[row]
        slope = d[0] * x[:, columns[0]] + d[1] * x[:, columns[1]] + d[2] * x[:, columns[2]]
        return slope - _scale_columns(xdot[:, at], h)

    def defects(self, x, xdot):
        n = self.n_intervals
        columns = [list(range(0, 2 * n, 2)), list(range(1, 2 * n, 2)), list(range(2, 2 * n + 1, 2))]
        stage1 = self._slope_residual(1, x, xdot, columns, columns[1], self.h)
        stage2 = self._slope_residual(2, x, xdot, columns, columns[2], self.h)
        if isinstance(x, np.ndarray):
            return np.concatenate([stage1, stage2], axis=0)
        return ca.vertcat(stage1, stage2)

    def start_condition(self, x, xdot):
        return self._slope_residual(0, x, xdot, [[0], [1], [2]], [0], self.h[:1])

    def quadrature_weights(self):
        """Radau weights, except on the first interval: t0 carries no Radau weight, which would leave the
        excitations and reserves at t0 out of the cost, so that interval uses the trapezoidal rule on its
        three points (weights h/6, h/2, h/3; exact for linear functions)."""
        w = np.zeros(2 * self.n_intervals + 1)
        w[1::2] += self.WEIGHTS[1] * self.h
        w[2::2] += self.WEIGHTS[2] * self.h
        w[:3] += np.array([1 / 6, 1 / 2 - self.WEIGHTS[1], 1 / 3 - self.WEIGHTS[2]]) * self.h[0]
        return w


#: The transcriptions by name, the default first.
SCHEMES: dict[str, type[Transcription]] = {cls.name: cls for cls in (Radau, HermiteSimpson, Trapezoidal)}
