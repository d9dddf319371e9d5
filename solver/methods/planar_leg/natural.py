"""The planar leg in natural coordinates: the x, y of hip, knee, ankle and MTP (8 dependent coordinates).

Each segment is the rigid body spanned by its two basic points i -> j (thigh H -> K, shank
K -> A, foot A -> MTP). A point with coordinates p in the segment frame is
``r = r_i + c1 (r_j - r_i) + c2 P (r_j - r_i)`` with ``P`` the +90 degree rotation and
``c = (p . d, d x p) / L^2`` (d the far point in the segment frame, L = |d|), so ``r = N(c) q``
is linear in the coordinates and the mass matrix is constant:

    M_seg = m N(c_com)^T N(c_com) + (I_com / L^2) [[I, -I], [-I, I]],    f_seg = m N(c_com)^T g.

Equations of motion ``M q'' = f + B^T tau - C^T lambda`` with ``B = d(joint angles)/dq`` (3 x 8;
``B^T`` turns each joint torque into a pair of forces perpendicular to the segments) and ``C``
the 5 x 8 Jacobian of the constraints

    phi_s = (|r_j - r_i|^2 - L_s^2) / (2 L_s)    (s = thigh, shank, foot; scaled so lambda_s is in N)
    phi_4,5 = r_H - r_H(t)                          (hip trajectory; lambda_4,5 in N)

The force ``-lambda_s (r_j - r_i) / L_s`` acts on the distal point j (the opposite on i), and the
hip reaction force on the thigh is ``(-lambda_4, -lambda_5)``.
"""

from __future__ import annotations

import numpy as np

from .model import LegGeometry

PERP = np.array([[0.0, -1.0], [1.0, 0.0]])
#: Constraint multipliers, in order, as the result's note describes them.
MULTIPLIER_NOTE = (
    "lambda (N), 5 components per node: lambda_1..3 are the multipliers of the constant-distance "
    "constraints (|r_j - r_i|^2 - L^2)/(2L) of the thigh (hip-knee), shank (knee-ankle) and foot "
    "(ankle-MTP): the force -lambda_s (r_j - r_i)/L acts on the distal point and its opposite on the "
    "proximal one; lambda_4, lambda_5 are the multipliers of the hip-trajectory constraints "
    "x_H - x_H(t), y_H - y_H(t): the hip reaction force on the thigh is (-lambda_4, -lambda_5)."
)


def local_coordinates(point: np.ndarray, far_point: np.ndarray) -> np.ndarray:
    """(c1, c2) of a segment-frame point in the basis (d, P d) of the segment vector d."""
    d = np.asarray(far_point, float)
    length2 = float(d @ d)
    return np.array([point @ d, d[0] * point[1] - d[1] * point[0]]) / length2


def shape_matrix(c: np.ndarray) -> np.ndarray:
    """N(c) [2, 4] with r = N(c) (r_i, r_j)."""
    eye = np.eye(2)
    return np.hstack([(1.0 - c[0]) * eye - c[1] * PERP, c[0] * eye + c[1] * PERP])


class NaturalModel:
    """Constant mass matrix and gravity vector, constraint and torque Jacobians of the leg."""

    n_q = 8
    n_constraints = 5

    def __init__(self, geometry: LegGeometry) -> None:
        self.geometry = geometry
        self.lengths = geometry.lengths
        mass = np.zeros((8, 8))
        force = np.zeros(8)
        for s, (segment, far) in enumerate(zip(geometry.segments, geometry.distal_points)):
            n = shape_matrix(local_coordinates(segment.com, far))
            block = segment.mass * n.T @ n + segment.inertia / self.lengths[s] ** 2 * np.kron(
                np.array([[1.0, -1.0], [-1.0, 1.0]]), np.eye(2))
            idx = slice(2 * s, 2 * s + 4)
            mass[idx, idx] += block
            force[idx] += segment.mass * n.T @ geometry.gravity
        self.mass_matrix = mass
        self.gravity_forces = force

    def constraint_jacobian(self, q: np.ndarray) -> np.ndarray:
        """C [5, 8] at one configuration q [8]."""
        c = np.zeros((5, 8))
        for s in range(3):
            d = q[2 * s + 2:2 * s + 4] - q[2 * s:2 * s + 2]
            c[s, 2 * s:2 * s + 2] = -d / self.lengths[s]
            c[s, 2 * s + 2:2 * s + 4] = d / self.lengths[s]
        c[3, 0] = c[4, 1] = 1.0
        return c

    def constraints(self, q: np.ndarray, hip: np.ndarray) -> np.ndarray:
        """phi(q, t) [5]: zero for consistent coordinates."""
        out = np.zeros(5)
        for s in range(3):
            d = q[2 * s + 2:2 * s + 4] - q[2 * s:2 * s + 2]
            out[s] = (d @ d - self.lengths[s] ** 2) / (2 * self.lengths[s])
        out[3:] = q[:2] - hip
        return out

    def torque_jacobian(self, q: np.ndarray) -> np.ndarray:
        """B [3, 8]: derivative of (hip, knee, ankle) joint angles with respect to q (pelvis fixed)."""
        segment_angle = np.zeros((3, 8))
        for s in range(3):
            d = q[2 * s + 2:2 * s + 4] - q[2 * s:2 * s + 2]
            grad = np.array([-d[1], d[0]]) / (d @ d)  # d atan2(d_y, d_x) / d d
            segment_angle[s, 2 * s:2 * s + 2] = -grad
            segment_angle[s, 2 * s + 2:2 * s + 4] = grad
        return np.vstack([segment_angle[0], segment_angle[1] - segment_angle[0], segment_angle[2] - segment_angle[1]])

    def kinetic_energy(self, qd: np.ndarray) -> float:
        return float(0.5 * qd @ self.mass_matrix @ qd)

    def inverse_dynamics(self, q: np.ndarray, qdd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Multipliers lambda [K, 5] (N) and joint torques [K, 3] (N*m) from M q'' - f = B^T tau - C^T lambda."""
        lambdas, torques = np.zeros((q.shape[0], 5)), np.zeros((q.shape[0], 3))
        for k in range(q.shape[0]):
            lhs = np.hstack([self.torque_jacobian(q[k]).T, -self.constraint_jacobian(q[k]).T])
            x = np.linalg.solve(lhs, self.mass_matrix @ qdd[k] - self.gravity_forces)
            torques[k], lambdas[k] = x[:3], x[3:]
        return lambdas, torques
