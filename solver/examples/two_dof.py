"""Synthesized gait data for demos and tests: a two-joint leg with a handful of muscles.

The problem is made by the project's own code, so it can be shipped and regenerated freely.
Geometry is consistent (moment arms are exactly -dlMT/dq of the length model) and the joint
torques are those that a chosen smooth activation pattern produces through the rigid-tendon
model, so the torques are reachable by the muscles and reserves stay near zero.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..model import muscle as mm
from ..model.problem import SCHEMA

# name, Fmax (N), lMopt (m), alpha0 (rad), moment arm at q=0 per dof (m), its slope per rad
_MUSCLES = (
    ("hip_flexor", 2000.0, 0.10, 0.14, (0.035, 0.0), (-0.010, 0.0)),
    ("hip_extensor", 2500.0, 0.15, 0.0, (-0.050, 0.0), (0.008, 0.0)),
    ("biarticular_front", 1200.0, 0.08, 0.09, (0.030, 0.045), (0.0, -0.012)),
    ("biarticular_back", 2200.0, 0.11, 0.0, (-0.055, -0.030), (0.006, 0.010)),
    ("knee_extensor", 4000.0, 0.09, 0.05, (0.0, 0.040), (0.0, -0.008)),
    ("knee_flexor", 900.0, 0.17, 0.40, (0.0, -0.025), (0.0, 0.004)),
)
_DOFS = ("hip_flexion", "knee_angle")


def _kinematics(time: np.ndarray, duration: float) -> np.ndarray:
    """Hip swings +-0.4 rad around 0.1; knee flexes to about -1.0 rad (negative is flexion)."""
    phase = 2 * np.pi * time / duration
    hip = 0.1 + 0.4 * np.sin(phase)
    knee = -0.5 - 0.45 * np.cos(phase + 0.6)
    return np.stack([hip, knee], axis=1)


def make_problem(n_frames: int = 61, duration: float = 1.0, muscles: int = 6, seed: int = 0) -> dict[str, Any]:
    """A gait-data object (the same schema as the real inputs) with ``muscles`` of the six defined."""
    if not 1 <= muscles <= len(_MUSCLES):
        raise ValueError(f"muscles must be 1..{len(_MUSCLES)}")
    rng = np.random.default_rng(seed)
    time = np.linspace(0.0, duration, n_frames)
    q = _kinematics(time, duration)
    qdot = np.gradient(q, time, axis=0, edge_order=2)
    chosen = _MUSCLES[:muscles]

    lengths, moment_arms, params = [], [], []
    for name, fmax, lopt, alpha0, r0, r1 in chosen:
        r0a, r1a = np.array(r0), np.array(r1)
        r = r0a[None, :] + r1a[None, :] * q  # [N, D]
        shape_term = np.sum(r0a * q + 0.5 * r1a * q ** 2, axis=1)
        # choose slack length so that the fiber sits at 0.95 lMopt (projected) at the mean posture
        base_projected = 0.95 * lopt * np.cos(alpha0)
        tendon_slack = 2.0 * lopt
        lmt0 = tendon_slack + base_projected + np.mean(shape_term)
        lmt = lmt0 - shape_term
        lengths.append(lmt)
        moment_arms.append(r)
        params.append({
            "name": name,
            "max_isometric_force": fmax,
            "optimal_fiber_length": lopt,
            "tendon_slack_length": tendon_slack,
            "pennation_angle_at_optimal": alpha0,
            "max_contraction_velocity": 10.0,
        })
    lmt = np.stack(lengths, axis=1)  # [N, M]
    r = np.stack(moment_arms, axis=2)  # [N, D, M]
    vmt = -np.einsum("tdm,td->tm", r, qdot)

    # torques from a smooth "true" activation pattern through the rigid-tendon model
    phases = rng.uniform(0, 2 * np.pi, size=muscles)
    activation = 0.05 + 0.25 * (0.5 + 0.5 * np.sin(2 * np.pi * time[:, None] / duration + phases[None, :]))
    force = np.empty_like(lmt)
    for m, p in enumerate(params):
        sin_a0 = np.sin(p["pennation_angle_at_optimal"])
        lm, vm, cos_a = mm.rigid_tendon_state(lmt[:, m], vmt[:, m], p["optimal_fiber_length"],
                                              p["tendon_slack_length"], sin_a0, p["max_contraction_velocity"])
        force[:, m] = p["max_isometric_force"] * mm.fiber_force_along_tendon(activation[:, m], lm, vm, sin_a0)
    torques = np.einsum("tdm,tm->td", r, force)

    return {
        "schema": SCHEMA,
        "name": f"synthetic-2dof-{muscles}musc",
        "description": "Synthesized two-joint leg (hip, knee) with smooth kinematics; torques from a known "
                       "activation pattern through the rigid-tendon DeGroote-Fregly model.",
        "source": {"generator": "solver.synthetic.make_problem", "n_frames": n_frames, "duration": duration,
                   "muscles": muscles, "seed": seed},
        "time": time.tolist(),
        "dofs": list(_DOFS),
        "joint_angles": q.tolist(),
        "joint_torques": torques.tolist(),
        "muscles": params,
        "muscle_tendon_lengths": lmt.tolist(),
        "moment_arms": r.tolist(),
    }
