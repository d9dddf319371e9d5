"""A synthetic subject for calibration: the synthetic leg, some of whose muscles are not what the model says.

The "true" subject has the leg's muscles with the optimal fiber length, tendon slack length and tendon
stiffness of a few muscles scaled by known factors (:data:`TRUE_SCALES`). Each trial is a gait-like cycle
of its own speed and amplitude: its excitations (bursts at the usual phases) drive the true compliant
muscles through activation and contraction dynamics (the tendon-force state, integrated to 1e-10), and
the trial records what a lab would: the joint torques the muscles produce, the excitations as EMG (1 kHz)
and, for the perturbed muscles, the fiber lengths as ultrasound. The problems carry the *model's*
parameters; a calibration should recover the factors.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

from ..model import muscle as mm
from ..model.formulations import TendonForceExplicit, TiledMuscles, fiber_length_at_force
from ..model.limits import SCHEMA
from .leg import BASELINE_ACTIVATION, DOFS, MUSCLES, _bump, _geometry, kinematics

#: The subject's parameters relative to the model's: muscle -> parameter -> factor.
TRUE_SCALES: dict[str, dict[str, float]] = {
    "gastroc_r": {"optimal_fiber_length": 1.12, "tendon_slack_length": 0.96, "tendon_stiffness": 0.75},
    "soleus_r": {"optimal_fiber_length": 0.90, "tendon_slack_length": 1.03, "tendon_stiffness": 1.15},
}
EMG_RATE = 1000.0


@dataclass(frozen=True)
class TrialShape:
    """One trial's cycle: duration (s), joint-angle amplitude and burst strength relative to the leg's walk."""

    name: str
    duration: float
    amplitude: float
    effort: float


TRIALS = (TrialShape("walk", 1.1, 1.0, 1.0), TrialShape("fast walk", 0.9, 1.2, 1.5))


def _excitations(phase: np.ndarray, effort: float) -> np.ndarray:
    """[N, M] gait-like excitations: each muscle's bursts on a baseline."""
    return np.stack([BASELINE_ACTIVATION + effort * sum(peak * _bump(phase, c, w) for c, w, peak in m.bursts)
                     for m in MUSCLES], axis=1)


def _true_muscles() -> TiledMuscles:
    """The subject's muscles as [M, 1] columns (the model's scaled by TRUE_SCALES)."""
    def column(parameter: str, values: list[float]) -> np.ndarray:
        return np.array([[v * TRUE_SCALES.get(m.name, {}).get(parameter, 1.0)] for m, v in zip(MUSCLES, values)])

    return TiledMuscles(
        optimal_fiber_length=column("optimal_fiber_length", [m.optimal_fiber_length for m in MUSCLES]),
        tendon_slack_length=column("tendon_slack_length", [m.tendon_slack_length for m in MUSCLES]),
        sin_alpha0=np.array([[np.sin(m.pennation_angle_at_optimal)] for m in MUSCLES]),
        max_contraction_velocity=np.full((len(MUSCLES), 1), 10.0),
        tendon_stiffness=column("tendon_stiffness", [mm.DEFAULT_TENDON_STIFFNESS] * len(MUSCLES)),
        passive_scale=np.ones((len(MUSCLES), 1)))


def simulate(shape: TrialShape, n_frames: int = 101) -> dict[str, np.ndarray]:
    """One trial of the true subject: frames, angles, moment arms, lMT, torques, fiber lengths and excitations."""
    fine_phase = np.linspace(0.0, 1.0, 2001)
    mean_posture = kinematics(np.linspace(0.0, 1.0, 1001, endpoint=False)).mean(axis=0)
    q_fine = mean_posture + shape.amplitude * (kinematics(fine_phase) - mean_posture)
    t_fine = fine_phase * shape.duration
    geometry = [_geometry(m, q_fine, mean_posture) for m in MUSCLES]
    lmt_fine = np.stack([g[1] for g in geometry], axis=1)
    lmt = CubicSpline(t_fine, lmt_fine, axis=0)
    excitation = CubicSpline(t_fine, _excitations(fine_phase, shape.effort), axis=0)
    true, formulation = _true_muscles(), TendonForceExplicit()
    m = len(MUSCLES)

    def rates(t: float, y: np.ndarray) -> np.ndarray:
        a, force = y[:m, None], y[m:, None]
        adot = mm.activation_derivative(excitation(t)[:, None], a)
        contraction = formulation.contraction(a, force, None, lmt(t)[:, None], lmt(t, 1)[:, None], true)
        return np.concatenate([adot[:, 0], contraction.sdot[:, 0]])

    a0 = excitation(0.0)[:, None]
    lo, hi = np.full((m, 1), 0.3), np.full((m, 1), 1.8)
    f0 = _isometric_force(a0, lmt(0.0), true, lo, hi)
    time = np.linspace(0.0, shape.duration, n_frames)
    sol = solve_ivp(rates, (0.0, shape.duration), np.concatenate([a0[:, 0], f0]), method="LSODA", t_eval=time,
                    rtol=1e-10, atol=1e-12)
    force = sol.y[m:].T  # [N, M] normalized tendon force
    q = mean_posture + shape.amplitude * (kinematics(time / shape.duration) - mean_posture)
    arms = np.stack([_geometry(mu, q, mean_posture)[0] for mu in MUSCLES], axis=2)
    fmax = np.array([mu.max_isometric_force for mu in MUSCLES])
    fiber = fiber_length_at_force(force.T, lmt(time).T, true).T * true.optimal_fiber_length.T
    emg_time = np.arange(0.0, shape.duration + 1e-12, 1.0 / EMG_RATE)
    return {"time": time, "angles": q, "moment_arms": arms, "lengths": lmt(time),
            "torques": np.einsum("tdm,tm->td", arms, force * fmax), "fiber_lengths": fiber, "forces": force * fmax,
            "activations": sol.y[:m].T,
            "emg_time": emg_time, "emg": excitation(emg_time)}


def _isometric_force(a0: np.ndarray, lmt0: np.ndarray, true: TiledMuscles, lo: np.ndarray, hi: np.ndarray
                     ) -> np.ndarray:
    """The tendon force at which fiber and tendon balance at rest (the trial's start)."""
    from ..model.formulations import FiberLengthExplicit, tendon_force_at_length

    length = FiberLengthExplicit().isometric_state(a0, lmt0[:, None], true, lo, hi)
    return tendon_force_at_length(length, lmt0[:, None], true)[:, 0]


def trial_problem(shape: TrialShape, n_frames: int = 101) -> dict[str, Any]:
    """One trial as gait data with the model's parameters, its EMG (every muscle) and ultrasound (the perturbed)."""
    data = simulate(shape, n_frames)
    names = [m.name for m in MUSCLES]
    measured = [names.index(n) for n in TRUE_SCALES]
    return {
        "schema": SCHEMA, "name": f"synthetic-subject {shape.name}",
        "description": "Synthetic subject: the synthetic leg whose gastroc_r and soleus_r differ from the model "
                       "(optimal fiber length, tendon slack length, tendon stiffness); torques, EMG and fiber "
                       "lengths simulated with the true compliant muscles.",
        "source": {"generator": "solver.examples.subject.trial_problem", "trial": shape.name},
        "time": data["time"].tolist(), "dofs": list(DOFS), "joint_angles": data["angles"].tolist(),
        "joint_torques": data["torques"].tolist(),
        "muscles": [{"name": m.name, "max_isometric_force": m.max_isometric_force,
                     "optimal_fiber_length": m.optimal_fiber_length, "tendon_slack_length": m.tendon_slack_length,
                     "pennation_angle_at_optimal": m.pennation_angle_at_optimal, "max_contraction_velocity": 10.0}
                    for m in MUSCLES],
        "muscle_tendon_lengths": data["lengths"].tolist(), "moment_arms": data["moment_arms"].tolist(),
        "emg": {"time": data["emg_time"].tolist(), "channels": names, "values": data["emg"].tolist(),
                "muscles": {n: n for n in names}, "source": "simulated excitations"},
        "ultrasound": {"time": data["time"].tolist(), "muscles": [names[i] for i in measured],
                       "fiber_lengths": data["fiber_lengths"][:, measured].tolist(), "unit": "m",
                       "source": "simulated fiber lengths"},
        "metadata": {"true_scales": TRUE_SCALES},
    }


def make_request(n_frames: int = 101) -> dict[str, Any]:
    """A calibration request of the synthetic subject: both trials, the perturbed muscles' three parameters."""
    muscles = list(TRUE_SCALES)
    return {
        "name": "synthetic subject", "trials": [trial_problem(shape, n_frames) for shape in TRIALS],
        "method": "tendon-force-implicit",
        "estimate": {"optimal_fiber_length": {"muscles": muscles, "bounds": [0.7, 1.4]},
                     "tendon_slack_length": {"muscles": muscles, "bounds": [0.8, 1.2]},
                     "tendon_stiffness": {"muscles": muscles, "bounds": [0.3, 2.0]}},
        # the EMG here is the excitation itself (normalized): EMG-driven muscles, their scale factors fixed at 1
        "track": {"emg": {"band": 0.0}, "ultrasound": {"weight": 100.0}},
        "options": {"emg_scale_min": 1.0, "emg_scale_max": 1.0},
    }
