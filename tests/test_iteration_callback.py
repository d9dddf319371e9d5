"""The iteration callback reports each IPOPT iterate's objective and largest constraint violation."""

from __future__ import annotations

import casadi as ca
import numpy as np

from solver.model.settings import settings_for
from solver.numerics.ipopt import solve_nlp
from solver.numerics.iteration_callback import IterationCallback
from solver.numerics.progress import IterationInfo


def _numpy_violation(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> float:
    return float(max(np.max(lbg - g, initial=0.0), np.max(g - ubg, initial=0.0)))


def test_the_violation_is_numpys_with_infinite_bounds_and_keeps_a_nan() -> None:
    rng = np.random.default_rng(0)
    low = rng.normal(size=1000)
    high = low + rng.random(1000)
    lbg = np.where(rng.random(1000) < 0.3, -np.inf, low)
    ubg = np.where(rng.random(1000) < 0.3, np.inf, high)
    ubg[:10] = lbg[:10] = 0.0  # equalities
    callback = IterationCallback(1000, lbg, ubg, lambda info: False)
    inside = np.clip(rng.normal(size=1000), low, high)
    inside[:10] = 0.0
    for g in (rng.normal(size=1000), inside):
        assert callback._violation(ca.DM(g)) == _numpy_violation(g, lbg, ubg)
    g = rng.normal(size=1000)
    g[500] = np.nan
    assert np.isnan(callback._violation(ca.DM(g)))
    assert IterationCallback(0, np.zeros(0), np.zeros(0), lambda info: False)._violation(ca.DM(0, 1)) == 0.0


def test_each_iterate_is_reported_with_its_objective_and_violation() -> None:
    x = ca.MX.sym("x", 3)
    seen: list[IterationInfo] = []
    settings = settings_for("static", {})
    outcome = solve_nlp(x, ca.sumsqr(x), ca.vertcat(x[0] + x[1], x[2]), np.array([1.0, 2.0, 3.0]),
                        np.full(3, -10.0), np.full(3, 10.0), np.array([1.0, -np.inf]), np.array([1.0, 2.0]),
                        settings, lambda info: seen.append(info) or False, objective_scale=2.0)
    assert outcome.success
    first = seen[0]
    assert first.iteration == 0 and first.objective == 2.0 * 14.0
    assert first.infeasibility == 2.0  # x0 + x1 = 3 against 1 (x2 = 3 against 2 is 1)
    assert [i.iteration for i in seen] == list(range(len(seen))) and seen[-1].infeasibility < 1e-8


def test_a_sparse_progress_callback_sees_every_step_th_iterate_of_a_small_nlp_as_a_plain_one_does() -> None:
    """The same iterates, numbered as IPOPT numbers them, every SPARSE_MAX_STEP-th on a small NLP; and a stop asked
    at the first call stops IPOPT there."""
    from solver import api
    from solver.numerics.progress import SPARSE_MAX_STEP, SPARSE_VARIABLES, SparseProgress

    # a small dynamic NLP (294 variables) that takes more than SPARSE_MAX_STEP iterations (static takes 8 since it
    # uses Mehrotra's predictor-corrector)
    data, settings = api.validate(api.example(n_frames=21, muscles=3), "tendon-force-implicit",
                                  {"mesh_intervals": 10, "initial_guess": "constant"})
    every: list[IterationInfo] = []
    api.solve_checked(data, settings, on_iteration=every.append)
    sparse: list[IterationInfo] = []
    result = api.solve_checked(data, settings, on_iteration=SparseProgress(sparse.append))
    assert result.converged and len(every) > SPARSE_MAX_STEP
    assert sparse == every[::SPARSE_MAX_STEP]
    stopped = api.solve_checked(data, settings, on_iteration=SparseProgress(lambda info: True))
    assert stopped.solver_status == "User_Requested_Stop" and stopped.stats.iterations == 0
    assert SparseProgress.step(SPARSE_VARIABLES) == 1 == SparseProgress.step(10 * SPARSE_VARIABLES)
    assert SparseProgress.step(SPARSE_VARIABLES // 4) == 4 and SparseProgress.step(100) == SPARSE_MAX_STEP
