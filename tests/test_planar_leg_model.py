"""Physics of the planar leg: generalized vs natural coordinates, and the OpenSim torques of the leg-raise file."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from solver.methods.planar_leg.data import node_data
from solver.methods.planar_leg.model import GeneralizedModel, LegGeometry, Segment, joint_to_generalized, leg_geometry
from solver.methods.planar_leg.natural import NaturalModel
from solver.model.problem import GaitData

from shared_data import load_shared, needs_shared_data

LEG_RAISE = "gait10dof18musc_legraise_r.json"


def synthetic_geometry() -> LegGeometry:
    """A leg with off-axis centres of mass so every term of the natural mass matrix matters."""
    return LegGeometry(
        thigh=Segment("thigh", 9.0, np.array([0.02, -0.19]), 0.18),
        shank=Segment("shank", 3.6, np.array([-0.01, -0.18]), 0.05),
        foot=Segment("foot", 1.5, np.array([0.06, -0.02]), 0.008),
        knee_in_thigh=np.array([-0.005, -0.46]),
        ankle_in_shank=np.array([0.0, -0.425]),
        mtp_in_foot=np.array([0.13, -0.05]),
        gravity=np.array([0.0, -9.80665]),
    )


@pytest.fixture(scope="module", params=[pytest.param(LEG_RAISE, id="leg-raise", marks=needs_shared_data)])
def leg_raise(request):
    """The shared leg-raise file; its marks (``shared_data``, skip where absent) go to every test using it."""
    return load_shared(request.param)


@pytest.fixture(params=[pytest.param("synthetic"), pytest.param("leg-raise", marks=needs_shared_data)])
def geometry(request):
    """The synthetic leg, and the leg-raise file's rigid leg (``shared_data``)."""
    if request.param == "synthetic":
        return synthetic_geometry()
    return leg_geometry(load_shared(LEG_RAISE)["planar_leg"])


def per_joint(dofs, values) -> dict[str, float]:
    return {dof: round(float(v), 4) for dof, v in zip(dofs, values)}


def test_natural_mass_matrix_reproduces_generalized_kinetic_energy(geometry):
    gen, nat = GeneralizedModel(geometry), NaturalModel(geometry)
    rng = np.random.default_rng(1)
    q, qd = rng.normal(size=(20, 5)), rng.normal(scale=3.0, size=(20, 5))
    _, v, _ = gen.natural_coordinates(q, qd, np.zeros_like(q))
    for k in range(20):
        expected = float(gen.kinetic_energy(q[k], qd[k]))
        assert nat.kinetic_energy(v[k]) == pytest.approx(expected, rel=1e-12)
    assert np.allclose(nat.mass_matrix, nat.mass_matrix.T)
    assert np.all(np.linalg.eigvalsh(nat.mass_matrix) > 0)


def test_natural_kinematics_derived_from_generalized_satisfy_the_constraints(geometry):
    gen, nat = GeneralizedModel(geometry), NaturalModel(geometry)
    rng = np.random.default_rng(2)
    q, qd, qdd = rng.normal(size=(3, 10, 5))
    p, v, a = gen.natural_coordinates(q, qd, qdd)
    for k in range(10):
        assert np.max(np.abs(nat.constraints(p[k], q[k, :2]))) < 1e-14
        c = nat.constraint_jacobian(p[k])
        assert np.allclose(c @ v[k], np.r_[0, 0, 0, qd[k, :2]], atol=1e-12)
        # the joint-angle Jacobian maps point velocities to joint velocities
        joint_rates = np.r_[qd[k, 2], qd[k, 3] - qd[k, 2], qd[k, 4] - qd[k, 3]]
        assert np.allclose(nat.torque_jacobian(p[k]) @ v[k], joint_rates, atol=1e-12)


def test_inverse_dynamics_agree_between_coordinate_systems(geometry):
    gen, nat = GeneralizedModel(geometry), NaturalModel(geometry)
    rng = np.random.default_rng(3)
    q, qd, qdd = rng.normal(size=(3, 25, 5))
    reaction, torques = gen.inverse_dynamics(q, qd, qdd)
    p, _, a = gen.natural_coordinates(q, qd, qdd)
    lambdas, torques_nat = nat.inverse_dynamics(p, a)
    assert np.max(np.abs(torques_nat - torques)) <= 1e-8 * np.max(np.abs(torques))
    # the hip-trajectory multipliers are minus the hip reaction force
    assert np.max(np.abs(-lambdas[:, 3:] - reaction)) <= 1e-8 * np.max(np.abs(reaction))


def test_leg_at_rest_hangs_from_the_hip_with_the_gravity_torques():
    geometry = synthetic_geometry()
    rng = np.random.default_rng(4)
    q = rng.normal(size=(5, 5))
    reaction, torques = GeneralizedModel(geometry).inverse_dynamics(q, np.zeros((5, 5)), np.zeros((5, 5)))
    weight = sum(s.mass for s in geometry.segments) * 9.80665
    assert np.allclose(reaction, [0.0, weight], atol=1e-9)
    # ankle: the torque holds the foot's weight at the horizontal offset of its centre of mass
    foot = geometry.foot
    c, s = np.cos(q[:, 4]), np.sin(q[:, 4])
    offset_x = c * foot.com[0] - s * foot.com[1]
    assert np.allclose(torques[:, 2], foot.mass * 9.80665 * offset_x, rtol=1e-12)


def test_rigid_leg_inverse_dynamics_matches_opensim_up_to_the_moving_knee(leg_raise):
    """Rigid leg (knee fixed at its mean position in the thigh) vs the file's OpenSim torques, per joint."""
    data = GaitData.from_dict(leg_raise)
    nodes, geometry = node_data(data, data.n_frames)
    _, torques = GeneralizedModel(geometry).inverse_dynamics(nodes.q, nodes.qd, nodes.qdd)
    error = np.abs(torques - nodes.opensim_torques)
    peak = np.abs(nodes.opensim_torques).max(axis=0)
    print("rigid leg vs OpenSim, max |error| per joint (N*m):", per_joint(nodes.dofs, error.max(axis=0)),
          "rms:", per_joint(nodes.dofs, np.sqrt(np.mean(error ** 2, axis=0))),
          "peak torque:", per_joint(nodes.dofs, peak))
    assert error.max(axis=0) == pytest.approx([0.4632, 0.4570, 0.0028], abs=5e-4)


def test_leg_with_the_moving_knee_reproduces_opensim_torques(leg_raise):
    """With the knee centre k(knee angle) fitted to the file, the Lagrangian model matches OpenSim."""
    data = GaitData.from_dict(leg_raise)
    nodes, geometry = node_data(data, data.n_frames)
    knee_angle = np.asarray(leg_raise["joint_angles"])[:, 1]
    knee_in_thigh = np.asarray(leg_raise["planar_leg"]["knee_center_in_thigh_frame"])
    half = slice(0, data.n_frames // 2 + 1)  # the knee goes 0 -> -70 deg -> 0: fit one way
    coeffs = [np.polyfit(knee_angle[half], knee_in_thigh[half, i], 12) for i in range(2)]

    def horner(c, x):
        out = 0
        for a in c:
            out = out * x + a
        return out

    model = GeneralizedModel(geometry,
                             knee=lambda angle: ca.vertcat(horner(coeffs[0], angle), horner(coeffs[1], angle)))
    _, torques = model.inverse_dynamics(nodes.q, nodes.qd, nodes.qdd)
    error = np.abs(torques - nodes.opensim_torques)
    print("moving-knee leg vs OpenSim, max / 95th percentile |error| per joint (N*m):",
          per_joint(nodes.dofs, error.max(axis=0)), per_joint(nodes.dofs, np.percentile(error, 95, axis=0)))
    assert np.all(error.max(axis=0) < [0.05, 0.02, 0.001])


def test_generalized_coordinates_rebuild_the_file_joint_centres(leg_raise):
    """Forward kinematics of the rigid leg vs the file's joint centres: off only by the knee's sliding (<= 1 cm)."""
    block = leg_raise["planar_leg"]
    geometry = leg_geometry(block)
    hip = np.asarray(block["joint_positions"]["hip_center"])
    zero = np.zeros_like(hip)
    q, qd, qdd = joint_to_generalized(np.asarray(leg_raise["joint_angles"]), np.asarray(leg_raise["joint_velocities"]),
                                      np.asarray(leg_raise["joint_accelerations"]), hip, zero, zero)
    points, _, _ = GeneralizedModel(geometry).natural_coordinates(q, qd, qdd)
    for i, name in enumerate(("hip_center", "knee_center", "ankle_center", "mtp")):
        offset = np.abs(points[:, 2 * i:2 * i + 2] - np.asarray(block["joint_positions"][name])).max()
        assert offset < (1e-6 if i == 0 else 0.01)
