"""The per-point NLP derivatives handed to IPOPT agree with CasADi's generic AD of the whole NLP."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from solver import methods
from solver.examples.two_dof import make_problem
from solver.methods import dynamic
from solver.methods.static import static_optimization
from solver.model.settings import DYNAMIC_FORMULATIONS


def _generic(problem: dynamic.DynamicProblem):
    """Gradient, Jacobian and upper-triangular Lagrangian Hessian by MX AD of the transcribed graph."""
    z, f, g = problem.x, problem.objective / problem.objective_scale, problem.constraints
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
    hess = ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), z)[0])
    return ca.Function("generic", [z, lam_f, lam_g], [f, ca.gradient(f, z), g, ca.jacobian(g, z), hess])


def _measured(problem: dict) -> dict:
    """The problem with EMG for two muscles (one channel drives both) and an ultrasound fiber length for one."""
    time = problem["time"]
    names = [m["name"] for m in problem["muscles"]]
    wave = [[0.2 + 0.1 * np.sin(6 * t), 0.3 + 0.1 * np.cos(5 * t)] for t in time]
    lengths = [[0.9 * problem["muscles"][1]["optimal_fiber_length"] * (1 + 0.05 * np.sin(4 * t))] for t in time]
    return {**problem, "emg": {"time": time, "channels": ["A", "B"], "values": wave,
                               "muscles": {"A": [names[0], names[2]], "B": names[3]}},
            "ultrasound": {"time": time, "muscles": [names[1]], "fiber_lengths": lengths}}


CASES = ([(m, "compliant", {}) for m in DYNAMIC_FORMULATIONS] + [("fiber-length-implicit", "rigid", {})]
         + [(m, "compliant", {"emg_weight": 3.0, "emg_band": 0.2, "ultrasound_weight": 2.0})
            for m in ("fiber-length-implicit", "tendon-force-explicit")])


@pytest.mark.parametrize("transcription", ["radau", "hermite-simpson", "trapezoidal"])
@pytest.mark.parametrize("method,tendon,tracking", CASES)
def test_per_point_derivatives_equal_generic_ad(transcription, method, tendon, tracking):
    """Also with tracked EMG and ultrasound: the EMG scale factors are global variables shared by every point."""
    raw = make_problem(n_frames=21, duration=0.4, muscles=4)
    data, settings = methods.validate(_measured(raw) if tracking else raw, method,
                                      {"mesh_intervals": 6, "transcription": transcription, "tendon": tendon,
                                       "fiber_velocity_weight": 1e-2, **tracking})
    problem = dynamic.build_problem(data, settings)
    assert problem.tracking.n_scales == (3 if tracking else 0)
    rng = np.random.default_rng(3)
    n, m = problem.x.numel(), problem.constraints.numel()
    static = static_optimization(data, problem.inputs.time, settings, min_activation=settings.min_activation)
    # near the initial guess, perturbed: inside every formulation's domain (the explicit ones invert fv)
    guess = np.concatenate([dynamic.initial_guess(problem, static).ravel(order="F"),
                            np.full(problem.tracking.n_scales, 0.8)])
    x = guess * (1 + 0.02 * rng.standard_normal(n)) + 1e-3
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
    if tracking:  # the globals' columns and rows are not empty
        assert np.count_nonzero(jac[:, -3:]) > 0 and np.count_nonzero(hess[:-3, -3:]) > 0
