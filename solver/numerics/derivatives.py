"""Exact NLP derivatives assembled from per-point SX derivatives, for IPOPT (CasADi's ``grad_f``,
``jac_g`` and ``hess_lag`` options).

The transcribed NLP has a structure CasADi's MX AD of the whole graph does not use: every nonlinear
term lives at one collocation point (the point function), and the defects are *linear* in the
states and the state rates, ``defects = A z + B rates(z)`` with constant A and B from the
transcription. So the constraint Jacobian is ``[A + B diag(J_rates,k); diag(J_path,k); diag(J_ineq,k)]``
and the Lagrangian Hessian is block-diagonal, one block per point, with the point's rate multipliers
``B^T lambda_defects``. Each block is one mapped SX function evaluation. On 43 muscles this evaluates
the Jacobian in a quarter and the Hessian in under half the time of the generic MX derivatives.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy import sparse

from .collocation import Transcription


@dataclass(frozen=True)
class NlpDerivatives:
    """The three derivative functions, in the signatures ``nlpsol`` expects."""

    grad_f: ca.Function
    jac_g: ca.Function
    hess_lag: ca.Function

    def options(self) -> dict[str, ca.Function]:
        return {"grad_f": self.grad_f, "jac_g": self.jac_g, "hess_lag": self.hess_lag}


def _to_dm(matrix: sparse.spmatrix) -> ca.DM:
    """A SciPy sparse matrix as a CasADi DM with the same pattern."""
    csc = sparse.csc_matrix(matrix)
    csc.sort_indices()
    return ca.DM(ca.Sparsity(csc.shape[0], csc.shape[1], csc.indptr.tolist(), csc.indices.tolist()), csc.data)


def _linear_parts(transcription: Transcription, n_rows: int, n_points: int, n_states: int,
                  n_start_states: int) -> tuple[ca.DM, ca.DM]:
    """A, B with vec(defects) ; vec(start condition) = A vec(z) + B vec(rates) (constant matrices).

    Every state row has the same defects, so A and B are Kronecker products of one state's
    coefficients (from a one-row symbolic transcription) with selectors of the state rows.
    """
    x = ca.SX.sym("x", 1, n_points)
    rate = ca.SX.sym("r", 1, n_points)
    pick_states = sparse.eye(n_states, n_rows)
    parts_a, parts_b = [], []
    for rows, n_selected in ((transcription.defects(x, rate), n_states),
                             (transcription.start_condition(x, rate), n_start_states)):
        if rows is None:
            continue
        one_a = ca.evalf(ca.jacobian(ca.vec(rows), x)).tocsc()
        one_b = ca.evalf(ca.jacobian(ca.vec(rows), rate)).tocsc()
        selector = pick_states.tocsr()[:n_selected]
        parts_a.append(sparse.kron(one_a, selector))
        parts_b.append(sparse.kron(one_b, sparse.eye(n_selected, n_states)))
    return _to_dm(sparse.vstack(parts_a)), _to_dm(sparse.vstack(parts_b))


def _block_diagonal(stacked: ca.MX, block: ca.Sparsity, n_points: int) -> ca.MX:
    """The block-diagonal matrix whose blocks are a map's horizontally stacked outputs (same nonzeros)."""
    return ca.sparsity_cast(stacked, ca.diagcat(*([block] * n_points)))


def nlp_derivatives(point: ca.Function, point_data: np.ndarray, transcription: Transcription, n_rows: int,
                    n_start_states: int, weights: np.ndarray, objective_scale: float) -> NlpDerivatives:
    """The derivative functions of min sum_k w_k integrand_k / scale s.t. [defects; path; inequalities].

    ``point`` is the point function (outputs 0-3: rates, path, inequalities, integrand) and
    ``point_data`` its [rows, K] data columns; the constraint order is that of ``build_problem``.
    """
    n_points = point_data.shape[1]
    w = ca.SX.sym("w", n_rows)
    p = ca.SX.sym("p", point.size1_in(1))
    rates, path, inequalities, integrand = point(w, p)[:4]
    n_states, n_path, n_ineq = rates.numel(), path.numel(), inequalities.numel()
    blocks = [ca.jacobian(rates, w), ca.jacobian(path, w), ca.jacobian(inequalities, w)]
    cost = ca.Function("point_cost", [w, p], [integrand, ca.gradient(integrand, w)])
    first = ca.Function("point_first", [w, p], [rates, path, inequalities, *blocks])
    mu = [ca.SX.sym("mu_rates", n_states), ca.SX.sym("mu_path", n_path), ca.SX.sym("mu_ineq", n_ineq),
          ca.SX.sym("mu_f")]
    lagrangian = mu[3] * integrand + ca.dot(mu[0], rates) + ca.dot(mu[1], path) + ca.dot(mu[2], inequalities)
    hessian_block = ca.triu(ca.hessian(lagrangian, w)[0])
    second = ca.Function("point_second", [w, p, *mu], [hessian_block])

    a, b = _linear_parts(transcription, n_rows, n_points, n_states, n_start_states)
    x = ca.MX.sym("x", n_rows * n_points)
    empty = ca.MX.sym("p", 0)
    z = ca.reshape(x, n_rows, n_points)
    data = ca.DM(point_data)
    quad = ca.DM(np.asarray(weights, dtype=float).reshape(1, -1) / objective_scale)

    integrand_row, grad = cost.map(n_points)(z, data)
    r, g_path, g_ineq, j_rates, j_path, j_ineq = first.map(n_points)(z, data)
    f = ca.mtimes(integrand_row, quad.T)
    grad_f = ca.Function("grad_f", [x, empty], [f, ca.vec(grad * ca.repmat(quad, n_rows, 1))],
                         ["x", "p"], ["f", "grad_f_x"])

    j_defects = a + ca.mtimes(b, _block_diagonal(j_rates, blocks[0].sparsity(), n_points))
    g = ca.vertcat(ca.mtimes(a, x) + ca.mtimes(b, ca.vec(r)), ca.vec(g_path), ca.vec(g_ineq))
    jac = ca.vertcat(j_defects, _block_diagonal(j_path, blocks[1].sparsity(), n_points),
                     _block_diagonal(j_ineq, blocks[2].sparsity(), n_points))
    jac_g = ca.Function("jac_g", [x, empty], [g, jac], ["x", "p"], ["g", "jac_g_x"])

    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
    n_defects = a.size1()
    mu_rates = ca.reshape(ca.mtimes(b.T, lam_g[:n_defects]), n_states, n_points)
    mu_path = ca.reshape(lam_g[n_defects:n_defects + n_path * n_points], n_path, n_points)
    mu_ineq = ca.reshape(lam_g[n_defects + n_path * n_points:], n_ineq, n_points)
    blocks_h = second.map(n_points)(z, data, mu_rates, mu_path, mu_ineq, lam_f * quad)
    hess = _block_diagonal(blocks_h, hessian_block.sparsity(), n_points)
    hess_lag = ca.Function("hess_lag", [x, empty, lam_f, lam_g], [hess],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    return NlpDerivatives(grad_f, jac_g, hess_lag)
