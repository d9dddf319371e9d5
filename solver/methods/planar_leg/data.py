"""The planar-leg problem: checking the ``planar_leg`` block and sampling the data at the nodes.

Nodes are spread uniformly over the motion (first to last frame). Where every node falls on a
frame (within 1e-9 s) the frame values are used as they are; otherwise each array is
interpolated with a not-a-knot cubic spline. Joint velocities and accelerations come from the
file's ``joint_velocities``/``joint_accelerations`` when present, else from the derivatives of
the spline through ``joint_angles``. Muscle-tendon velocities are ``v_MT = -sum_d r_d q'_d``
(r = -dL/dq). Not :func:`solver.inputs.sample_inputs`, which splines even at the frames, takes
v_MT = dlMT/dt and samples neither the joint angles nor the hip path this model is driven by.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
from scipy.interpolate import CubicSpline

from ...model.problem import GaitData, ProblemError
from ...numerics.collocation import trapezoid_weights
from .model import SEGMENT_NAMES, LegGeometry, joint_to_generalized, leg_geometry

#: Joint coordinates of the planar leg, by the prefix of their OpenSim names, in model order.
DOF_PREFIXES = ("hip_flexion", "knee_angle", "ankle_angle")
BLOCK = "planar_leg"
#: |gravity| (m/s^2) of a plausible experiment: above the Moon's 1.62, below 3 g (Earth: 9.81).
GRAVITY_RANGE = (1.5, 30.0)


def _fail(reason: str) -> None:
    raise ProblemError(BLOCK, reason)


def _finite_array(value: Any, shape: Sequence[int | None], where: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        _fail(f"{where} must be a numeric array of shape {tuple(s or 'N' for s in shape)}")
    if array.ndim != len(shape) or any(s is not None and n != s for n, s in zip(array.shape, shape)):
        _fail(f"{where} must have shape {tuple(s if s is not None else 'N' for s in shape)}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        _fail(f"{where} must hold finite numbers")
    return array


def dof_order(data: GaitData) -> list[int]:
    """Indices of the hip, knee and ankle dofs in ``data.dofs``; ProblemError if they are not exactly those."""
    order = []
    for prefix in DOF_PREFIXES:
        hits = [i for i, name in enumerate(data.dofs) if name.startswith(prefix)]
        if len(hits) != 1:
            raise ProblemError("dofs", f"the planar leg needs exactly one dof named {prefix}*; got {list(data.dofs)}")
        order.append(hits[0])
    if len(data.dofs) != 3:
        raise ProblemError("dofs", f"the planar leg has 3 dofs (hip, knee, ankle); got {len(data.dofs)}")
    return order


def _check_gravity(gravity: np.ndarray) -> None:
    """Refuse a gravity of implausible size (zero leaves the NLP's scaling, body weight, at 0: NaN bounds)."""
    low, high = GRAVITY_RANGE
    size = float(np.linalg.norm(gravity))
    if not low <= size <= high:
        raise ProblemError(f"{BLOCK}.gravity", f"|g| = {size:.4g} m/s^2 is not plausible (limits {low:g} to "
                                               f"{high:g} m/s^2; Earth's is [0, -9.80665] with y up); left at zero, "
                                               "or given in g or cm/s^2?")


def check(data: GaitData) -> None:
    """ProblemError('planar_leg', reason) unless the data hold a usable planar-leg block and kinematics."""
    block = data.extra.get(BLOCK)
    if block is None:
        _fail("is required by the parameter-optimization method (sagittal-plane segment data of the leg; "
              "see the leg-raise file gait10dof18musc_legraise_r.json)")
    if not isinstance(block, dict):
        _fail("must be an object")
    n = data.n_frames
    for key in ("segments", "gravity", "knee_center_in_thigh_frame", "ankle_center_in_shank_frame",
                "mtp_in_foot_frame", "joint_positions"):
        if key not in block:
            _fail(f"{key} is required")
    segments = block["segments"]
    if not isinstance(segments, list) or not all(isinstance(s, dict) for s in segments):
        _fail("segments must be a list of objects")
    names = [s.get("name") for s in segments]
    for name in SEGMENT_NAMES:
        if names.count(name) != 1:
            _fail(f"segments must hold exactly one segment named {name!r}; got {names}")
    for i, s in enumerate(segments):
        for key in ("mass", "inertia_zz_about_com"):
            value = s.get(key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
                _fail(f"segments[{i}].{key} must be a positive number")
        _finite_array(s.get("com_in_segment_frame"), (2,), f"segments[{i}].com_in_segment_frame")
    _check_gravity(_finite_array(block["gravity"], (2,), "gravity"))
    for key in ("ankle_center_in_shank_frame", "mtp_in_foot_frame"):
        if np.linalg.norm(_finite_array(block[key], (2,), key)) < 1e-3:
            _fail(f"{key} must be at least 1 mm from the segment origin")
    knee = _finite_array(block["knee_center_in_thigh_frame"], (n, 2), "knee_center_in_thigh_frame")
    if np.linalg.norm(knee.mean(axis=0)) < 1e-3:
        _fail("knee_center_in_thigh_frame must be at least 1 mm from the hip")
    positions = block["joint_positions"]
    if not isinstance(positions, dict) or "hip_center" not in positions:
        _fail("joint_positions.hip_center is required (the hip trajectory)")
    _finite_array(positions["hip_center"], (n, 2), "joint_positions.hip_center")
    dof_order(data)
    for key in ("joint_angles", "joint_velocities", "joint_accelerations"):
        if key in data.extra:
            try:
                array = np.asarray(data.extra[key], dtype=float)
            except (TypeError, ValueError):
                raise ProblemError(key, "must be a numeric [frames][dofs] array") from None
            if array.shape != (n, data.n_dofs) or not np.all(np.isfinite(array)):
                raise ProblemError(key, f"must be a finite [frames][dofs] array of shape ({n}, {data.n_dofs})")
        elif key == "joint_angles":
            raise ProblemError(key, "is required by the parameter-optimization method (the leg kinematics)")


@dataclass(frozen=True)
class NodeData:
    """Everything the optimization needs at K nodes; dofs in hip, knee, ankle order."""

    time: np.ndarray  # [K] s
    q: np.ndarray  # [K, 5] generalized coordinates
    qd: np.ndarray
    qdd: np.ndarray
    moment_arms: np.ndarray  # [K, 3, M] m
    muscle_tendon_lengths: np.ndarray  # [K, M] m
    muscle_tendon_velocities: np.ndarray  # [K, M] m/s
    hip: np.ndarray  # [K, 2] prescribed hip position (m)
    opensim_torques: np.ndarray  # [K, 3] the file's joint torques at the nodes (N*m)
    dofs: tuple[str, ...]

    @property
    def n_nodes(self) -> int:
        return int(self.time.shape[0])

    @property
    def quadrature_weights(self) -> np.ndarray:
        """Trapezoidal weights (s) of a time integral over the nodes."""
        return trapezoid_weights(self.time)


def _sampler(time: np.ndarray, nodes: np.ndarray) -> Callable[..., np.ndarray]:
    """sample(values [frames, ...], derivative=0) -> values at the nodes."""
    frames = np.searchsorted(time, nodes - 1e-9).clip(0, time.size - 1)
    on_frames = np.all(np.abs(time[frames] - nodes) < 1e-9)

    def sample(values: np.ndarray, derivative: int = 0) -> np.ndarray:
        values = np.asarray(values, dtype=float)
        if on_frames and derivative == 0:
            return values[frames]
        return CubicSpline(time, values, axis=0)(nodes, derivative)

    return sample


def node_data(data: GaitData, n_nodes: int) -> tuple[NodeData, LegGeometry]:
    """The data at ``n_nodes`` uniform nodes, and the rigid leg geometry."""
    check(data)
    block = data.extra[BLOCK]
    order = dof_order(data)
    nodes = np.linspace(data.time[0], data.time[-1], n_nodes)
    sample = _sampler(data.time, nodes)
    angles = np.asarray(data.extra["joint_angles"], float)[:, order]
    q_joint = sample(angles)
    qd_joint = (sample(np.asarray(data.extra["joint_velocities"], float)[:, order])
                if "joint_velocities" in data.extra else sample(angles, 1))
    qdd_joint = (sample(np.asarray(data.extra["joint_accelerations"], float)[:, order])
                 if "joint_accelerations" in data.extra else sample(angles, 2))
    hip_frames = np.asarray(block["joint_positions"]["hip_center"], float)
    hip = sample(hip_frames)
    q, qd, qdd = joint_to_generalized(q_joint, qd_joint, qdd_joint, hip, sample(hip_frames, 1), sample(hip_frames, 2))
    moment_arms = sample(data.moment_arms[:, order, :])
    velocities = -np.einsum("kdm,kd->km", moment_arms, qd_joint)
    return NodeData(time=nodes, q=q, qd=qd, qdd=qdd, moment_arms=moment_arms,
                    muscle_tendon_lengths=sample(data.muscle_tendon_lengths), muscle_tendon_velocities=velocities,
                    hip=hip, opensim_torques=sample(data.joint_torques[:, order]),
                    dofs=tuple(data.dofs[i] for i in order)), leg_geometry(block)
