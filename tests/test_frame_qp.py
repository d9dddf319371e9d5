"""The per-frame dual-Newton QP solver against the QP's optimality conditions, an analytic case and IPOPT."""

from __future__ import annotations

import numpy as np
import pytest

from solver import methods
from solver.examples.two_dof import make_problem
from solver.methods.static import static_optimization
from solver.model.settings import settings_for
from solver.numerics.frame_qp import solve_frame_qps
from solver.numerics.splines import uniform_mesh


def _random_frames(seed: int, n_frames: int = 50, n_dofs: int = 3, n_muscles: int = 12, demand: float = 1.0):
    """Frames whose torque demand leaves some muscles free, some at a bound (a scale of 3 saturates many)."""
    rng = np.random.default_rng(seed)
    arms = rng.normal(size=(n_frames, n_dofs, n_muscles)) * (rng.random((n_frames, n_dofs, n_muscles)) < 0.6)
    rhs = demand * rng.normal(size=(n_frames, n_dofs)) * 2.0
    return arms, np.array([0.05, 0.02, 0.1][:n_dofs]), rhs


@pytest.mark.parametrize("seed,demand,lower", [(0, 1.0, 0.0), (1, 3.0, 0.0), (2, 10.0, 0.01), (3, 0.3, 0.05)])
def test_solution_satisfies_the_qp_optimality_conditions(seed, demand, lower):
    """a = clip(A^T lambda / 2, lo, 1) with lambda = 2 rho R / s, and the torque balance: the QP's KKT conditions."""
    arms, s, rhs = _random_frames(seed, demand=demand)
    rho = 100.0
    sol = solve_frame_qps(arms, s, rhs, rho, lower)
    assert sol.converged and sol.iterations < 40
    lam = 2 * rho * sol.reserves / s
    np.testing.assert_allclose(sol.activations, np.clip(0.5 * np.einsum("kdm,kd->km", arms, lam), lower, 1.0),
                               atol=1e-9)
    residual = rhs - np.einsum("kdm,km->kd", arms, sol.activations) - s * sol.reserves
    assert np.max(np.abs(residual)) < 1e-9 * max(1.0, np.max(np.abs(rhs)))
    at_bounds = np.mean((sol.activations <= lower + 1e-12) | (sol.activations >= 1 - 1e-12))
    assert 0.0 < at_bounds < 1.0  # the active sets are non-trivial


def test_saturated_muscles_leave_the_rest_to_the_reserves_exactly():
    """A demand far beyond every muscle's strength: all activations at 1, R = (b - A 1) / s in closed form."""
    arms = np.abs(np.random.default_rng(4).normal(size=(20, 2, 5)))
    s = np.array([0.01, 0.02])
    rhs = np.full((20, 2), 1e3)
    sol = solve_frame_qps(arms, s, rhs, 1e3)
    assert sol.converged
    np.testing.assert_allclose(sol.activations, 1.0)
    np.testing.assert_allclose(sol.reserves, (rhs - arms.sum(axis=2)) / s, rtol=1e-12)


def test_unpenalized_reserves_take_every_torque():
    arms, s, rhs = _random_frames(6)
    sol = solve_frame_qps(arms, s, rhs, 0.0, lower=0.01)
    assert sol.converged
    np.testing.assert_allclose(sol.activations, 0.01)
    residual = rhs - np.einsum("kdm,km->kd", arms, sol.activations) - s * sol.reserves
    assert np.max(np.abs(residual)) < 1e-12


def test_nan_input_is_reported_not_converged():
    arms, s, rhs = _random_frames(5)
    rhs[3, 1] = np.nan
    assert not solve_frame_qps(arms, s, rhs, 100.0).converged


@pytest.mark.parametrize("passive", [True, False])
def test_frame_backend_agrees_with_ipopt_static_optimization(passive):
    """The dynamic methods' guess (dual Newton) and the static method (IPOPT on the stacked NLP) are one solution."""
    data, settings = methods.validate(make_problem(n_frames=41, muscles=6), "tendon-force-implicit",
                                     {"passive_fiber_forces": passive})
    times = uniform_mesh(data, 60)
    stacked = settings_for("static", {"passive_fiber_forces": passive, "tolerance": 1e-10})
    ipopt = static_optimization(data, times, stacked, min_activation=settings.min_activation)
    frames = static_optimization(data, times, settings, min_activation=settings.min_activation)
    assert ipopt.status.value == frames.status.value == "converged"
    assert frames.objective == pytest.approx(ipopt.objective, rel=1e-8)
    np.testing.assert_allclose(frames.activations, ipopt.activations, atol=1e-6)
    np.testing.assert_allclose(frames.tendon_forces, ipopt.tendon_forces, atol=1e-6 * np.max(ipopt.tendon_forces))
    np.testing.assert_allclose(frames.reserves, ipopt.reserves, atol=1e-6)
