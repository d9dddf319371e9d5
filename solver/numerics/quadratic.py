"""IPOPT's derivatives of a quadratic program given as constants, so that ``nlpsol`` differentiates nothing when it
is built. Use it for an NLP with linear constraints and a quadratic objective, such as static optimization's
stacked frames, where nlpsol's own differentiation costs more than the small solve."""

from __future__ import annotations

import casadi as ca


def quadratic_derivatives(x: ca.SX, f: ca.SX, g: ca.SX, jacobian: ca.DM | None = None, hessian: ca.DM | None = None,
                          gradient: ca.SX | None = None) -> dict[str, ca.Function | bool]:
    """The nlpsol options (``grad_f``, ``jac_g``, ``hess_lag``) for min f(x) s.t. g(x), where g is linear and f
    quadratic in ``x``. ``jacobian`` (of g), ``hessian`` (of f) and ``gradient`` (of f, an expression in ``x``)
    are the caller's where it has them; the others are differentiated here once (the derivatives must come out
    constant: ``ValueError`` if not)."""
    jacobian = _constant(ca.jacobian(g, x), "g is not linear") if jacobian is None else jacobian
    if hessian is None:  # its gradient comes with it
        hessian, own_gradient = ca.hessian(f, x)
        hessian, gradient = _constant(hessian, "f is not quadratic"), own_gradient if gradient is None else gradient
    gradient = ca.gradient(f, x) if gradient is None else gradient
    if jacobian.shape != (g.numel(), x.numel()) or hessian.shape != (x.numel(), x.numel()):
        raise ValueError(f"derivatives of shape {jacobian.shape} and {hessian.shape} for {g.numel()} constraints "
                         f"and {x.numel()} variables")
    p, lam_f, lam_g = ca.SX.sym("p", 0), ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g.numel())
    # dense: IPOPT misbehaves on a gradient with structural zeros (a variable only the constraints hold, as the EMG
    # scales with a band alone)
    grad_f = ca.Function("grad_f", [x, p], [f, ca.densify(gradient)], ["x", "p"], ["f", "grad_f_x"])
    jac_g = ca.Function("jac_g", [x, p], [g, jacobian], ["x", "p"], ["g", "jac_g_x"])
    hess_lag = ca.Function("hess_lag", [x, p, lam_f, lam_g], [lam_f * ca.triu(hessian)],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    # no nlp_grad: the multipliers of the bounds and f and g come from IPOPT, as for the dynamic methods
    return {"grad_f": grad_f, "jac_g": jac_g, "hess_lag": hess_lag, "no_nlp_grad": True, "calc_lam_p": False,
            "calc_lam_x": False, "calc_f": False, "calc_g": False}


def _constant(expression: ca.SX, why: str) -> ca.DM:
    if not expression.is_constant():
        raise ValueError(why)
    return ca.evalf(expression)
