"""Transcriptions against an analytic ODE solution, with their measured grid-convergence order."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from solver.numerics.collocation import SCHEMES, HermiteSimpson, Radau, Trapezoidal, lagrange_derivative_matrix


def exact(t: np.ndarray) -> np.ndarray:
    """x' = -2 x + cos(3 t), x(0) = 1."""
    return (1 - 2 / 13) * np.exp(-2 * t) + (2 * np.cos(3 * t) + 3 * np.sin(3 * t)) / 13


def collocate(name: str, intervals: int) -> tuple[np.ndarray, np.ndarray]:
    """Solve the linear ODE through the transcription's defects (one Newton step is exact)."""
    scheme = SCHEMES[name](np.linspace(0.0, 1.0, intervals + 1))
    points = scheme.points()
    x = ca.SX.sym("x", 1, len(points))
    xdot = -2 * x + ca.DM(np.cos(3 * points)).T
    residual = ca.vertcat(x[0] - 1.0, ca.vec(scheme.defects(x, xdot)))
    jac = ca.Function("j", [x], [ca.jacobian(residual, x), residual])
    matrix, value = (np.asarray(v) for v in jac(np.zeros(len(points))))
    solution = np.linalg.solve(matrix, -value.ravel())
    return points, solution


@pytest.mark.parametrize("name,order", [("trapezoidal", 2), ("hermite-simpson", 4), ("radau", 3)])
def test_transcription_converges_to_analytic_solution_at_its_order(name, order):
    errors = []
    for intervals in (10, 20, 40):
        points, solution = collocate(name, intervals)
        errors.append(np.max(np.abs(solution - exact(points))))
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert errors[-1] < {2: 1e-4, 3: 1e-5, 4: 1e-7}[order]
    assert np.all(rates > order - 0.2), rates


def test_quadrature_weights_integrate_polynomials_of_their_degree():
    mesh = np.sort(np.concatenate([[0.0, 2.0], np.random.default_rng(0).uniform(0, 2, 7)]))
    trap, hs = Trapezoidal(mesh), HermiteSimpson(mesh)
    assert trap.quadrature_weights() @ (3 * trap.points() + 1) == pytest.approx(8.0, rel=1e-12)
    assert hs.quadrature_weights() @ hs.points() ** 3 == pytest.approx(4.0, rel=1e-12)


def test_node_indices_pick_the_mesh_out_of_the_points():
    mesh = np.linspace(0, 1, 5)
    hs = HermiteSimpson(mesh)
    np.testing.assert_array_equal(hs.points()[hs.node_indices()], mesh)
    assert len(hs.points()) == 9


def test_radau_quadrature_is_exact_for_quadratics_after_t0_and_its_start_condition_holds_for_them():
    mesh = np.sort(np.concatenate([[0.0, 2.0], np.random.default_rng(1).uniform(0, 2, 5)]))
    radau = Radau(mesh)
    t = radau.points()
    w = radau.quadrature_weights()
    assert w[0] > 0  # the excitations and reserves at t0 are in the cost
    assert w @ (3 * t + 1) == pytest.approx(8.0, rel=1e-12)
    # exact for quadratics but for the first interval, which uses the trapezoidal rule on its 3 points
    h0 = radau.h[0]
    first_interval_error = (w[:3] @ t[:3] ** 2) - h0 ** 3 / 3
    assert w @ t ** 2 - first_interval_error == pytest.approx(8 / 3, rel=1e-12)
    assert abs(first_interval_error) < h0 ** 3
    x, xdot = (t ** 2)[None, :], (2 * t)[None, :]  # a quadratic is reproduced exactly, slope included
    np.testing.assert_allclose(radau.defects(x, xdot), 0, atol=1e-12)
    np.testing.assert_allclose(radau.start_condition(x, xdot), 0, atol=1e-12)


def test_lagrange_derivative_matrix_differentiates_polynomials_of_its_degree():
    tau = np.array([0.0, 1 / 3, 1.0])
    d = lagrange_derivative_matrix(tau)
    np.testing.assert_allclose(d @ (3 * tau ** 2 - tau + 2), 6 * tau - 1, atol=1e-12)
