"""The per-point NLP derivatives handed to IPOPT agree with CasADi's generic AD of the whole NLP."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from solver import methods
from solver.methods import dynamic
from solver.model.settings import DYNAMIC_FORMULATIONS
from solver.methods.static import static_optimization
from solver.examples.two_dof import make_problem


def _generic(problem: dynamic.DynamicProblem):
    """Gradient, Jacobian and upper-triangular Lagrangian Hessian by MX AD of the transcribed graph."""
    z, f, g = problem.z, problem.objective / problem.objective_scale, problem.constraints
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
    hess = ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), z)[0])
    return ca.Function("generic", [z, lam_f, lam_g], [f, ca.gradient(f, z), g, ca.jacobian(g, z), hess])


@pytest.mark.parametrize("transcription", ["radau", "hermite-simpson", "trapezoidal"])
@pytest.mark.parametrize("method,tendon", [(m, "compliant") for m in DYNAMIC_FORMULATIONS]
                         + [("fiber-length-implicit", "rigid")])
def test_per_point_derivatives_equal_generic_ad(transcription, method, tendon):
    data, settings = methods.validate(make_problem(n_frames=21, duration=0.4, muscles=4), method,
                                     {"mesh_intervals": 6, "transcription": transcription, "tendon": tendon,
                                      "fiber_velocity_weight": 1e-2})
    problem = dynamic.build_problem(data, settings)
    rng = np.random.default_rng(3)
    n, m = problem.z.numel(), problem.constraints.numel()
    static = static_optimization(data, problem.inputs.time, settings, min_activation=settings.min_activation)
    # near the initial guess, perturbed: inside every formulation's domain (the explicit ones invert fv)
    x = dynamic.initial_guess(problem, static).ravel(order="F") * (1 + 0.02 * rng.standard_normal(n)) + 1e-3
    lam_f, lam_g = 0.7, rng.standard_normal(m)
    f, grad, g, jac, hess = (np.asarray(ca.densify(v)) for v in _generic(problem)(x, lam_f, lam_g))
    d = problem.derivatives
    f2, grad2 = (np.asarray(ca.densify(v)) for v in d.grad_f(x, []))
    g2, jac2 = (np.asarray(ca.densify(v)) for v in d.jac_g(x, []))
    hess2 = np.asarray(ca.densify(d.hess_lag(x, [], lam_f, lam_g)))
    assert np.all(np.isfinite(hess)) and np.all(np.isfinite(jac))
    for ours, theirs in ((f2, f), (grad2, grad), (g2, g), (jac2, jac), (hess2, hess)):
        assert ours.shape == theirs.shape
        np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-9 * max(1.0, np.max(np.abs(theirs))))
    assert np.max(np.abs(hess)) > 0 and np.count_nonzero(jac) > n  # not a trivial comparison
