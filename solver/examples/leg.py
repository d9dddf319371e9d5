"""A realistic synthetic leg for examples: hip, knee and ankle over one gait-like cycle, nine muscles.

Made by the project's own code, so it ships with the repository and regenerates exactly. The
kinematics follow the shape of normal walking (hip flexed at heel strike and extended at push-off,
a small stance and a large swing knee flexion, plantarflexion at push-off); the muscles carry the
names, parameters and moment-arm signs of OpenSim's gait10dof18musc (right leg, ``knee_angle``
negative in flexion, ``ankle_angle`` positive in dorsiflexion). Moment arms are quadratic in the
angles and the muscle-tendon lengths are their exact integrals (r = -dlMT/dq). The joint torques are
those that a gait-like activation pattern (bursts at the usual phases) produces through the
rigid-tendon DeGroote-Fregly model, so the muscles can reach them and the reserves stay near zero.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..model import muscle as mm
from ..model.problem import SCHEMA

DOFS = ("hip_flexion_r", "knee_angle_r", "ankle_angle_r")


@dataclass(frozen=True)
class LegMuscle:
    """Parameters (N, m, rad), moment arm r(q) = r0 + r1 q + r2 q^2 per dof (m), and activation bursts."""

    name: str
    max_isometric_force: float
    optimal_fiber_length: float
    tendon_slack_length: float
    pennation_angle_at_optimal: float
    r0: tuple[float, float, float]
    r1: tuple[float, float, float] = (0.0, 0.0, 0.0)
    r2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: (phase of the peak in the cycle 0..1, width as a fraction of the cycle, peak activation above baseline)
    bursts: tuple[tuple[float, float, float], ...] = ()


MUSCLES = (
    LegMuscle("hamstrings_r", 2594.0, 0.109, 0.326, 0.0, (-0.060, -0.030, 0.0), (0.010, -0.008, 0.0),
              bursts=((0.93, 0.06, 0.25), (0.05, 0.05, 0.15))),
    LegMuscle("bifemsh_r", 557.0, 0.173, 0.089, 0.400, (0.0, -0.025, 0.0), (0.0, -0.005, 0.0),
              bursts=((0.75, 0.07, 0.20),)),
    LegMuscle("glut_max_r", 1944.0, 0.147, 0.127, 0.0, (-0.050, 0.0, 0.0), (-0.010, 0.0, 0.0),
              bursts=((0.05, 0.06, 0.30), (0.97, 0.04, 0.10))),
    LegMuscle("iliopsoas_r", 2697.0, 0.100, 0.160, 0.140, (0.035, 0.0, 0.0), (-0.008, 0.0, 0.0),
              bursts=((0.60, 0.08, 0.30),)),
    LegMuscle("rect_fem_r", 1169.0, 0.114, 0.310, 0.087, (0.035, 0.045, 0.0), (-0.005, 0.010, 0.0),
              bursts=((0.08, 0.06, 0.15), (0.57, 0.05, 0.15))),
    LegMuscle("vasti_r", 5000.0, 0.107, 0.116, 0.052, (0.0, 0.045, 0.0), (0.0, 0.010, 0.0),
              bursts=((0.10, 0.07, 0.30),)),
    LegMuscle("gastroc_r", 2500.0, 0.060, 0.410, 0.297, (0.0, -0.020, -0.050), (0.0, -0.004, 0.008),
              bursts=((0.42, 0.08, 0.45),)),
    LegMuscle("soleus_r", 5137.0, 0.050, 0.250, 0.436, (0.0, 0.0, -0.050), (0.0, 0.0, 0.008),
              bursts=((0.40, 0.09, 0.40),)),
    LegMuscle("tib_ant_r", 3000.0, 0.098, 0.223, 0.087, (0.0, 0.0, 0.035), (0.0, 0.0, -0.006),
              bursts=((0.03, 0.05, 0.25), (0.75, 0.10, 0.12))),
)
#: Activation every muscle keeps between its bursts.
BASELINE_ACTIVATION = 0.03


def _bump(phase: np.ndarray, centre: float, width: float) -> np.ndarray:
    """A periodic Gaussian of the cycle phase (0..1), 1 at ``centre``."""
    distance = (phase - centre + 0.5) % 1.0 - 0.5
    return np.exp(-0.5 * (distance / width) ** 2)


def kinematics(phase: np.ndarray) -> np.ndarray:
    """Hip, knee and ankle angles (rad) [N, 3] over the cycle phase, shaped like normal walking."""
    hip = 0.15 + 0.32 * np.cos(2 * np.pi * phase) + 0.04 * np.sin(2 * np.pi * phase)
    knee = -0.08 - 0.25 * _bump(phase, 0.15, 0.06) - 1.0 * _bump(phase, 0.72, 0.10)
    ankle = (-0.10 * _bump(phase, 0.07, 0.04) + 0.20 * _bump(phase, 0.42, 0.10)
             - 0.35 * _bump(phase, 0.63, 0.07) + 0.05 * _bump(phase, 0.85, 0.10))
    return np.stack([hip, knee, ankle], axis=1)


def _geometry(m: LegMuscle, q: np.ndarray, q_mean: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Moment arms [N, 3] and lMT [N] with the fiber at its optimal length (projected) at the mean posture."""
    r0, r1, r2 = (np.array(c) for c in (m.r0, m.r1, m.r2))
    arms = r0 + r1 * q + r2 * q ** 2

    def integral(x: np.ndarray) -> np.ndarray:
        return np.sum(r0 * x + r1 * x ** 2 / 2 + r2 * x ** 3 / 3, axis=-1)

    at_mean = m.tendon_slack_length + m.optimal_fiber_length * np.cos(m.pennation_angle_at_optimal)
    return arms, at_mean + integral(q_mean) - integral(q)


def activations(phase: np.ndarray) -> np.ndarray:
    """The chosen activation pattern [N, M]: a baseline plus each muscle's bursts."""
    return np.stack([BASELINE_ACTIVATION + sum(peak * _bump(phase, c, w) for c, w, peak in m.bursts)
                     for m in MUSCLES], axis=1)


def make_problem(n_frames: int = 101, duration: float = 1.1) -> dict[str, Any]:
    """The synthetic leg as gait data (schema ``muscle-redundancy/gait-data@1``) over one cycle."""
    time = np.linspace(0.0, duration, n_frames)
    phase = time / duration
    q = kinematics(phase)
    qdot = np.gradient(q, time, axis=0, edge_order=2)
    fine = kinematics(np.linspace(0.0, 1.0, 1001, endpoint=False))
    geometry = [_geometry(m, q, fine.mean(axis=0)) for m in MUSCLES]
    arms = np.stack([g[0] for g in geometry], axis=2)  # [N, D, M]
    lmt = np.stack([g[1] for g in geometry], axis=1)  # [N, M]
    vmt = -np.einsum("tdm,td->tm", arms, qdot)
    a = activations(phase)
    force = np.empty_like(lmt)
    for j, m in enumerate(MUSCLES):
        sin_a0 = np.sin(m.pennation_angle_at_optimal)
        lm, vm, _ = mm.rigid_tendon_state(lmt[:, j], vmt[:, j], m.optimal_fiber_length, m.tendon_slack_length,
                                          sin_a0, 10.0)
        force[:, j] = m.max_isometric_force * mm.fiber_force_along_tendon(a[:, j], lm, vm, sin_a0)
    torques = np.einsum("tdm,tm->td", arms, force)
    return {
        "schema": SCHEMA,
        "name": "synthetic-leg-3dof-9musc",
        "description": "Synthetic right leg (hip, knee, ankle) over one gait-like cycle with nine muscles named "
                       "and parametrized as in gait10dof18musc; torques from a gait-like activation pattern "
                       "through the rigid-tendon DeGroote-Fregly model.",
        "source": {"generator": "solver.synthetic_leg.make_problem", "n_frames": n_frames, "duration": duration},
        "time": time.tolist(),
        "dofs": list(DOFS),
        "joint_angles": q.tolist(),
        "joint_velocities": qdot.tolist(),
        "joint_torques": torques.tolist(),
        "muscles": [{"name": m.name, "max_isometric_force": m.max_isometric_force,
                     "optimal_fiber_length": m.optimal_fiber_length, "tendon_slack_length": m.tendon_slack_length,
                     "pennation_angle_at_optimal": m.pennation_angle_at_optimal, "max_contraction_velocity": 10.0}
                    for m in MUSCLES],
        "muscle_tendon_lengths": lmt.tolist(),
        "moment_arms": arms.tolist(),
        "metadata": {"true_activations": a.tolist()},
    }
