"""IPOPT given a QP's constant derivatives (solver/numerics/quadratic.py) finds what it finds with nlpsol's own
differentiation, and refuses an NLP that is not a QP."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from solver.numerics.quadratic import quadratic_derivatives

IPOPT = {"ipopt": {"print_level": 0, "tol": 1e-10}, "print_time": False}


def _random_qp(seed: int) -> tuple[ca.SX, ca.SX, ca.SX, np.ndarray, np.ndarray]:
    """min sum_i w_i x_i^2 + (x_0 - 2 x_1)^2 + c'x s.t. A x = b, 0 <= x <= 1: coupled, with a linear term."""
    rng = np.random.default_rng(seed)
    n, m = 12, 4
    x = ca.SX.sym("x", n)
    weights, linear = rng.uniform(0.5, 2.0, n), rng.normal(size=n)
    f = ca.dot(ca.DM(weights), x ** 2) + (x[0] - 2 * x[1]) ** 2 + ca.dot(ca.DM(linear), x)
    matrix = rng.normal(size=(m, n)) * (rng.random((m, n)) < 0.5)
    b = matrix @ rng.uniform(0.2, 0.8, n)  # a feasible point inside the bounds
    return x, f, ca.mtimes(ca.DM(matrix), x) - ca.DM(b), np.zeros(n), np.ones(n)


def _solve(x: ca.SX, f: ca.SX, g: ca.SX, lbx: np.ndarray, ubx: np.ndarray, extra: dict) -> tuple[np.ndarray, float]:
    solver = ca.nlpsol("qp", "ipopt", {"x": x, "f": f, "g": g}, {**IPOPT, **extra})
    solution = solver(x0=np.full(x.numel(), 0.5), lbx=lbx, ubx=ubx, lbg=0, ubg=0)
    assert solver.stats()["success"]
    return np.asarray(solution["x"]).ravel(), float(solution["f"])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_constant_derivatives_give_the_solution_of_nlpsols_own(seed: int) -> None:
    x, f, g, lbx, ubx = _random_qp(seed)
    reference, f_reference = _solve(x, f, g, lbx, ubx, {})
    found, f_found = _solve(x, f, g, lbx, ubx, quadratic_derivatives(x, f, g))
    np.testing.assert_allclose(found, reference, atol=1e-8)
    assert f_found == pytest.approx(f_reference, rel=1e-10)
    # the caller's constants are used as given: the same as those differentiated here
    given = quadratic_derivatives(x, f, g, ca.evalf(ca.jacobian(g, x)), ca.evalf(ca.hessian(f, x)[0]))
    np.testing.assert_allclose(_solve(x, f, g, lbx, ubx, given)[0], reference, atol=1e-8)


def test_the_hessian_passed_on_is_the_upper_triangle_times_the_objective_factor() -> None:
    x, f, g, _, _ = _random_qp(0)
    hess_lag = quadratic_derivatives(x, f, g)["hess_lag"]
    hessian = np.asarray(ca.evalf(ca.hessian(f, x)[0]))
    value = np.asarray(hess_lag(np.zeros(x.numel()), [], 0.5, np.zeros(g.numel())))
    np.testing.assert_allclose(value, np.triu(0.5 * hessian))


def test_an_nlp_that_is_not_a_qp_is_refused() -> None:
    x = ca.SX.sym("x", 2)
    with pytest.raises(ValueError, match="g is not linear"):
        quadratic_derivatives(x, ca.sumsqr(x), ca.sin(x[0]) + x[1])
    with pytest.raises(ValueError, match="f is not quadratic"):
        quadratic_derivatives(x, x[0] ** 4, x[0] + x[1])
    with pytest.raises(ValueError, match="shape"):
        quadratic_derivatives(x, ca.sumsqr(x), x[0] + x[1], ca.DM.ones(2, 2), ca.DM.eye(2))


def test_sparse_and_diagonal_dms_hold_the_values_and_pattern_of_casadis_own_conversion() -> None:
    from scipy import sparse

    from solver.numerics.casadi_arrays import diagonal_dm, sparse_dm

    matrix = sparse.random(30, 50, density=0.1, format="coo", random_state=np.random.default_rng(3))
    reference = ca.DM(matrix.tocsc())
    for form in (matrix, matrix.tocsr(), matrix.tocsc()):
        built = sparse_dm(form)
        assert built.sparsity() == reference.sparsity()
        np.testing.assert_array_equal(np.asarray(built), matrix.toarray())
    values = np.linspace(0.5, 2.0, 7)
    diagonal = diagonal_dm(values)
    assert diagonal.sparsity() == ca.Sparsity.diag(7)
    np.testing.assert_array_equal(np.asarray(diagonal), np.diag(values))


@pytest.mark.parametrize("options", [{"emg_weight": 5.0}, {"emg_band": 0.3}, {"emg_weight": 5.0, "emg_band": 0.3}])
def test_the_emg_tracking_qps_derivatives_are_those_casadi_differentiates(options: dict,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """Static with EMG in the solve: the hand-assembled Jacobian, Hessian and gradient (tracking_qp_matrices) against
    CasADi's AD of the same f and g, with EMG on every other muscle and for 70% of the trial (a mask of 0 after).
    With a band alone the scales are in no term of f: their gradient entries are structural zeros of H x, and the
    solve went wrong (112-314 iterations or an error) until quadratic_derivatives densified the gradient."""
    from solver import api
    from solver.examples.subject import TRIALS, trial_problem
    from solver.methods import static

    problem = trial_problem(TRIALS[0], n_frames=31)
    emg = problem["emg"]
    kept = emg["channels"][::2]
    columns = [emg["channels"].index(name) for name in kept]
    values = [[row[i] for i in columns] for row in emg["values"]]
    end = int(0.7 * len(values))  # EMG for 70% of the trial: the frames after it are masked out
    problem["emg"] = {**emg, "time": emg["time"][:end], "channels": kept, "values": values[:end],
                      "muscles": {name: name for name in kept}}
    captured: dict = {}
    real = static.quadratic_derivatives

    def spy(x, f, g, jacobian=None, hessian=None, gradient=None):  # noqa: ANN001, ANN202
        captured.update(x=x, f=f, g=g, jacobian=jacobian, hessian=hessian, gradient=gradient)
        return real(x, f, g, jacobian, hessian, gradient)

    monkeypatch.setattr(static, "quadratic_derivatives", spy)
    result = api.solve(problem, "static", options)
    assert result.converged
    x, f, g = captured["x"], captured["f"], captured["g"]
    assert x.numel() > sum(1 for _ in result.muscles) * len(result.time)  # the scales are variables
    np.testing.assert_allclose(np.asarray(captured["jacobian"]), np.asarray(ca.evalf(ca.jacobian(g, x))),
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(captured["hessian"]), np.asarray(ca.evalf(ca.hessian(f, x)[0])),
                               rtol=1e-12, atol=1e-9)
    gradients = ca.Function("gradients", [x], [captured["gradient"], ca.gradient(f, x)])
    point = np.random.default_rng(0).uniform(0.0, 1.0, x.numel())
    given, differentiated = (np.asarray(v).ravel() for v in gradients(point))
    np.testing.assert_allclose(given, differentiated, rtol=1e-10, atol=1e-9)
