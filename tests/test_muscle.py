"""DeGroote-Fregly curves: landmark values, exact inverses, and CasADi derivatives against finite differences."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from solver.model import muscle as mm


def test_curve_landmarks_match_de_groote_2016():
    assert mm.active_force_length(1.0) == pytest.approx(1.0, abs=2e-3)
    assert mm.passive_force_length(mm.MIN_NORM_FIBER_LENGTH) == pytest.approx(0.0, abs=1e-15)
    assert mm.passive_force_length(1.0) == pytest.approx(0.0182288, abs=1e-6)  # OpenSim's shifted curve
    assert mm.passive_force_length(1.0 + mm.PASSIVE_E0) == pytest.approx(1.0, rel=1e-12)
    assert mm.force_velocity(0.0) == pytest.approx(1.0023, abs=1e-4)  # the log form is 1.0023 at rest
    assert mm.force_velocity(-1.0) == pytest.approx(0.0, abs=2e-2)  # no force at max shortening
    assert mm.force_velocity(1.0) == pytest.approx(1.794, abs=2e-2)  # eccentric plateau of the log form
    # kT = 35: the tendon carries Fmax at about 4% strain
    strain_at_fmax = mm.tendon_length_from_force(1.0) - 1.0
    assert 0.035 < strain_at_fmax < 0.05


@pytest.mark.parametrize("stiffness", [15.0, 20.0, 35.0, 50.0])
def test_no_slack_element_pushes(stiffness):
    """The shifted curves: fT(1) = 0 for any kT, fT < 0 only below slack length, fpas >= 0 for lM~ >= 0.2."""
    assert mm.tendon_force_length(1.0, stiffness) == pytest.approx(0.0, abs=1e-15)
    assert mm.tendon_length_from_force(0.0, stiffness) == pytest.approx(1.0, abs=1e-14)
    assert np.all(mm.tendon_force_length(np.linspace(1.0, 1.1, 50), stiffness) >= 0)
    assert np.all(mm.passive_force_length(np.linspace(mm.MIN_NORM_FIBER_LENGTH, 2.0, 200)) >= -1e-15)
    # the shift leaves the stiffness curve and its inverse exact
    length = np.linspace(0.99, 1.08, 40)
    fd = (mm.tendon_force_length(length + 1e-7, stiffness) - mm.tendon_force_length(length - 1e-7, stiffness)) / 2e-7
    np.testing.assert_allclose(mm.tendon_stiffness_from_force(mm.tendon_force_length(length, stiffness), stiffness),
                               fd, rtol=1e-6)


@pytest.mark.parametrize("stiffness", [20.0, 35.0, 50.0])
def test_tendon_curve_inverse_round_trips(stiffness):
    force = np.linspace(-0.2, 3.0, 50)
    length = mm.tendon_length_from_force(force, stiffness)
    np.testing.assert_allclose(mm.tendon_force_length(length, stiffness), force, atol=1e-12)
    np.testing.assert_allclose(mm.tendon_stiffness_from_force(force, stiffness),
                               mm.tendon_force_length_derivative(length, stiffness), rtol=1e-12)


def test_force_velocity_inverse_round_trips():
    velocity = np.linspace(-1.0, 1.0, 81)
    np.testing.assert_allclose(mm.force_velocity_inverse(mm.force_velocity(velocity)), velocity, atol=1e-12)


def test_pennation_geometry_keeps_thickness_constant():
    sin_a0 = np.sin(0.4363)
    length = np.linspace(0.5, 1.6, 30)
    cos_alpha = mm.cos_pennation(length, sin_a0)
    np.testing.assert_allclose(length * np.sqrt(1 - cos_alpha ** 2), sin_a0, rtol=1e-12)
    projected = mm.fiber_length_along_tendon(length, sin_a0)
    np.testing.assert_allclose(mm.fiber_length_from_projection(projected, sin_a0), length, rtol=1e-12)


_CURVES = {
    "active_force_length": (mm.active_force_length, np.linspace(0.4, 1.8, 15)),
    "passive_force_length": (mm.passive_force_length, np.linspace(0.4, 1.8, 15)),
    "force_velocity": (mm.force_velocity, np.linspace(-1.0, 1.0, 15)),
    "tendon_force_length": (mm.tendon_force_length, np.linspace(0.98, 1.06, 15)),
    "force_velocity_inverse": (mm.force_velocity_inverse, np.linspace(0.1, 1.7, 15)),
}


@pytest.mark.parametrize("name", sorted(_CURVES))
def test_casadi_first_and_second_derivatives_match_finite_differences(name):
    curve, points = _CURVES[name]
    x = ca.SX.sym("x")
    expr = curve(x)
    first = ca.Function("d1", [x], [ca.jacobian(expr, x)])
    second = ca.Function("d2", [x], [ca.hessian(expr, x)[0]])
    step = 1e-5
    for p in points:
        fd1 = (curve(p + step) - curve(p - step)) / (2 * step)
        fd2 = (curve(p + step) - 2 * curve(p) + curve(p - step)) / step ** 2
        assert float(first(p)) == pytest.approx(fd1, rel=1e-6, abs=1e-7)
        assert float(second(p)) == pytest.approx(fd2, rel=1e-3, abs=1e-3)
        # the same expression evaluated by CasADi and NumPy
        assert float(ca.Function("f", [x], [expr])(p)) == pytest.approx(curve(p), rel=1e-13)


def test_activation_dynamics_follow_the_seed_formula():
    tau_a, tau_d, b = 0.01, 0.04, 0.1
    e, a = 0.8, 0.3
    f = 0.5 * np.tanh(b * (e - a))
    expected = ((f + 0.5) / (tau_a * (0.5 + 1.5 * a)) + (0.5 + 1.5 * a) * (0.5 - f) / tau_d) * (e - a)
    assert mm.activation_derivative(e, a, tau_a, tau_d, b) == pytest.approx(expected, rel=1e-14)
    assert mm.activation_derivative(0.4, 0.4) == 0.0
    assert mm.activation_derivative(1.0, 0.0) > 0 > mm.activation_derivative(0.0, 1.0)


def test_excitation_from_activation_inverts_the_dynamics():
    rng = np.random.default_rng(1)
    e = rng.uniform(0, 1, 200)
    a = rng.uniform(0.01, 1, 200)
    rate = mm.activation_derivative(e, a)
    np.testing.assert_allclose(mm.excitation_from_activation(a, rate), e, atol=1e-10)


def test_activation_from_force_inverts_the_equilibrium():
    a, lm, v, sin_a0 = 0.37, 1.07, -0.2, np.sin(0.3)
    force = mm.fiber_force_along_tendon(a, lm, v, sin_a0)
    assert mm.activation_from_force(force, lm, v, sin_a0) == pytest.approx(a, rel=1e-12)
