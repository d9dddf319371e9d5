"""The planar thigh-shank-foot leg as a rigid multibody model in generalized coordinates.

Generalized coordinates ``q = (x_H, y_H, phi1, phi2, phi3)``: the hip position in the ground
frame (x anterior, y up) and the three segment angles in ground (rotation about +z), so
``phi1 = hip_flexion``, ``phi2 = phi1 + knee_angle``, ``phi3 = phi2 + ankle_angle`` (pelvis
angle 0). The equations of motion come from the Lagrangian, derived symbolically with CasADi:

    M(q) q'' + h(q, q') = Q,    Q = (F_x, F_y, tau_hip - tau_knee, tau_knee - tau_ankle, tau_ankle)

``h`` holds the velocity-product and gravity terms, ``(F_x, F_y)`` is the force of the pelvis on
the thigh at the hip and ``tau`` the joint torques (OpenSim sign convention: positive torque
drives the joint coordinate positive). ``Q = JOINT_TO_SEGMENT @ tau`` for the angle rows.

The rigid model keeps the knee at a fixed point of the thigh frame (the OpenSim knee centre
moves with knee angle; see :func:`leg_geometry`). A knee that moves, ``k(knee_angle)``, can be
passed for validation against OpenSim: the Lagrangian then includes its ``F . dk/dq`` work.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping

import casadi as ca
import numpy as np

#: Rows phi1, phi2, phi3 of Q from the joint torques (hip, knee, ankle): Q_phi = B_g^T tau.
JOINT_TO_SEGMENT = np.array([[1.0, -1.0, 0.0], [0.0, 1.0, -1.0], [0.0, 0.0, 1.0]])
SEGMENT_NAMES = ("thigh", "shank", "foot")
POINT_NAMES = ("hip", "knee", "ankle", "mtp")


@dataclass(frozen=True)
class Segment:
    """One rigid segment: mass (kg), centre of mass in its frame (m), zz inertia about the COM (kg m^2)."""

    name: str
    mass: float
    com: np.ndarray
    inertia: float


@dataclass(frozen=True)
class LegGeometry:
    """Rigid planar leg: segments and the distal joint of each in its segment frame (m)."""

    thigh: Segment
    shank: Segment
    foot: Segment
    knee_in_thigh: np.ndarray
    ankle_in_shank: np.ndarray
    mtp_in_foot: np.ndarray
    gravity: np.ndarray

    @property
    def segments(self) -> tuple[Segment, Segment, Segment]:
        return (self.thigh, self.shank, self.foot)

    @property
    def distal_points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Knee in thigh, ankle in shank, MTP in foot: the far end of each segment in its frame."""
        return (self.knee_in_thigh, self.ankle_in_shank, self.mtp_in_foot)

    @property
    def lengths(self) -> np.ndarray:
        """Hip-knee, knee-ankle and ankle-MTP distances (m), constant in the rigid model."""
        return np.array([float(np.linalg.norm(p)) for p in self.distal_points])

    @property
    def weight(self) -> float:
        """Weight of the leg (N), the force scale of the optimization."""
        return float(sum(s.mass for s in self.segments) * np.linalg.norm(self.gravity))


def leg_geometry(block: Mapping[str, Any]) -> LegGeometry:
    """The rigid leg from a checked ``planar_leg`` block.

    The knee is fixed in the thigh frame at the mean over the frames of
    ``knee_center_in_thigh_frame`` (the OpenSim knee centre slides by about 14 mm with knee angle).
    """
    segs = {s["name"]: s for s in block["segments"]}
    segments = [Segment(name, float(segs[name]["mass"]), np.asarray(segs[name]["com_in_segment_frame"], float),
                        float(segs[name]["inertia_zz_about_com"])) for name in SEGMENT_NAMES]
    knee = np.mean(np.asarray(block["knee_center_in_thigh_frame"], float), axis=0)
    return LegGeometry(*segments, knee_in_thigh=knee,
                       ankle_in_shank=np.asarray(block["ankle_center_in_shank_frame"], float),
                       mtp_in_foot=np.asarray(block["mtp_in_foot_frame"], float),
                       gravity=np.asarray(block["gravity"], float))


def rotation(angle: Any) -> Any:
    """2x2 rotation matrix (CasADi)."""
    c, s = ca.cos(angle), ca.sin(angle)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


class GeneralizedModel:
    """CasADi functions of the leg in generalized coordinates q = (x_H, y_H, phi1, phi2, phi3).

    ``knee`` optionally gives the knee centre in the thigh frame as a function of the knee angle
    (an SX expression builder); by default the rigid geometry's fixed knee point is used.
    """

    n_q = 5

    def __init__(self, geometry: LegGeometry, knee: Callable[[Any], Any] | None = None) -> None:
        self.geometry = geometry
        q, qd, qdd = ca.SX.sym("q", 5), ca.SX.sym("qd", 5), ca.SX.sym("qdd", 5)
        g = geometry
        hip = q[0:2]
        rot = [rotation(q[2]), rotation(q[3]), rotation(q[4])]
        knee_local = ca.DM(g.knee_in_thigh) if knee is None else knee(q[3] - q[2])
        knee_pt = hip + rot[0] @ knee_local
        ankle_pt = knee_pt + rot[1] @ ca.DM(g.ankle_in_shank)
        mtp_pt = ankle_pt + rot[2] @ ca.DM(g.mtp_in_foot)
        origins = [hip, knee_pt, ankle_pt]
        coms = [origins[i] + rot[i] @ ca.DM(s.com) for i, s in enumerate(g.segments)]
        points = ca.vertcat(hip, knee_pt, ankle_pt, mtp_pt)

        kinetic, potential = 0.0, 0.0
        for i, s in enumerate(g.segments):
            v = ca.jtimes(coms[i], q, qd)
            kinetic += 0.5 * s.mass * ca.dot(v, v) + 0.5 * s.inertia * qd[2 + i] ** 2
            potential -= s.mass * ca.dot(ca.DM(g.gravity), coms[i])
        momentum = ca.gradient(kinetic, qd)
        mass = ca.jacobian(momentum, qd)
        bias = ca.jacobian(momentum, q) @ qd - ca.gradient(kinetic, q) + ca.gradient(potential, q)

        jac = ca.jacobian(points, q)
        point_vel = jac @ qd
        point_acc = jac @ qdd + ca.jacobian(point_vel, q) @ qd
        self.mass_matrix = ca.Function("M_gen", [q], [mass])
        self.kinetic_energy = ca.Function("T_gen", [q, qd], [kinetic])
        self.potential_energy = ca.Function("V_gen", [q], [potential])
        self.generalized_forces = ca.Function("Q_gen", [q, qd, qdd], [mass @ qdd + bias])
        self.points = ca.Function("points", [q, qd, qdd], [points, point_vel, point_acc])

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hip reaction force on the thigh [K, 2] (N) and joint torques [K, 3] (N*m) at K states."""
        generalized = np.asarray(self.generalized_forces.map(q.shape[0])(q.T, qd.T, qdd.T)).T
        torques = np.linalg.solve(JOINT_TO_SEGMENT, generalized[:, 2:].T).T
        return generalized[:, :2], torques

    def natural_coordinates(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and accelerations [K, 8] of hip, knee, ankle and MTP (x, y each)."""
        p, v, a = self.points.map(q.shape[0])(q.T, qd.T, qdd.T)
        return np.asarray(p).T, np.asarray(v).T, np.asarray(a).T


def joint_to_generalized(joint_angles: np.ndarray, joint_velocities: np.ndarray, joint_accelerations: np.ndarray,
                         hip: np.ndarray, hip_velocity: np.ndarray, hip_acceleration: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q, q', q'' [K, 5] from joint angles (hip, knee, ankle) [K, 3] and the hip trajectory [K, 2]."""
    cumulative = np.cumsum(np.asarray(joint_angles, float), axis=1)
    cumulative_d = np.cumsum(np.asarray(joint_velocities, float), axis=1)
    cumulative_dd = np.cumsum(np.asarray(joint_accelerations, float), axis=1)
    return (np.hstack([hip, cumulative]), np.hstack([hip_velocity, cumulative_d]),
            np.hstack([hip_acceleration, cumulative_dd]))
