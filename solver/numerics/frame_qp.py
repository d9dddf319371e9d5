"""Exact solution of the per-frame static-optimization QPs, all frames at once, by Newton's method on the dual.

Each frame k is the strictly convex QP

    min  sum_m a_m^2 + rho sum_d R_d^2   s.t.  A a + s * R = b,   lo <= a <= 1,

with D torque rows (D = 3 to 6), M muscles and unbounded reserves R. Its dual has only D variables:
for multipliers lambda the minimizing point is a(lambda) = clip(A^T lambda / 2, lo, 1) and
R(lambda) = s * lambda / (2 rho), and the concave dual q(lambda) has the residual b - A a - s R as its
gradient and -(A_F A_F^T / 2 + diag(s^2 / (2 rho))) as its (generalized) Hessian, F the muscles off
their bounds. Newton steps on q with an exact line search find the active set in a few
iterations and then solve the KKT conditions to rounding error. Vectorized over frames, this takes
milliseconds where IPOPT on the stacked NLP takes about a second at 43 muscles and 401 points; the
dynamic methods use it for their initial guess, and a test checks it against IPOPT's static method.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FrameQpSolution:
    """Per-frame optima ([K, M] activations, [K, D] scaled reserves) and how the iteration ended."""

    activations: np.ndarray
    reserves: np.ndarray
    iterations: int
    converged: bool
    max_residual: float


def _primal(arms: np.ndarray, s: np.ndarray, rho: float, lo: float, lam: np.ndarray) -> tuple[np.ndarray, ...]:
    """The minimizing (a, R) for multipliers lam ([K, D]) and the mask of muscles off their bounds."""
    unclipped = 0.5 * np.einsum("kdm,kd->km", arms, lam)
    a = np.clip(unclipped, lo, 1.0)
    free = (unclipped > lo) & (unclipped < 1.0)
    return a, s * lam / (2.0 * rho), free


def _residual(arms: np.ndarray, s: np.ndarray, rho: float, lo: float, b: np.ndarray,
              lam: np.ndarray) -> tuple[np.ndarray, ...]:
    """The torque residual b - A a - s R at the primal point of lam (q's gradient), and that point."""
    a, r, free = _primal(arms, s, rho, lo, lam)
    return b - np.einsum("kdm,km->kd", arms, a) - s * r, a, r, free


def _slope(arms: np.ndarray, s: np.ndarray, rho: float, lo: float, b: np.ndarray, lam: np.ndarray,
           step: np.ndarray, t: np.ndarray) -> np.ndarray:
    """d/dt q(lam + t step) per frame: step . residual, monotone non-increasing in t (q is concave).

    The residual's arithmetic is :func:`_residual`'s, without the primal point's other parts (the line search's
    hot loop)."""
    at = lam + t[:, None] * step
    a = np.clip(0.5 * np.einsum("kdm,kd->km", arms, at), lo, 1.0)
    residual = b - np.einsum("kdm,km->kd", arms, a) - s * (s * at / (2.0 * rho))
    return np.sum(step * residual, axis=1)


def _exact_step(arms: np.ndarray, s: np.ndarray, rho: float, lo: float, b: np.ndarray, lam: np.ndarray,
                step: np.ndarray) -> np.ndarray:
    """The t >= 0 that maximizes q along each frame's step (root of the piecewise-linear slope).

    Bracketing by doubling, bisection, and a last secant on the bracket, which is exact once the
    bracket holds no kink of the slope. An exact line search keeps Newton's method finite where a
    backtracking one crawls: with saturated muscles the dual curvature drops by orders of magnitude.
    """
    n = len(lam)
    low, high = np.zeros(n), np.ones(n)
    slope_low, slope_high = _slope(arms, s, rho, lo, b, lam, step, low), _slope(arms, s, rho, lo, b, lam, step, high)
    for _ in range(80):
        grow = slope_high > 0
        if not np.any(grow):
            break
        low, slope_low = np.where(grow, high, low), np.where(grow, slope_high, slope_low)
        high = np.where(grow, 2.0 * high, high)
        slope_high = _slope(arms, s, rho, lo, b, lam, step, high)
    for _ in range(60):
        mid = 0.5 * (low + high)
        slope_mid = _slope(arms, s, rho, lo, b, lam, step, mid)
        up = slope_mid > 0
        low, slope_low = np.where(up, mid, low), np.where(up, slope_mid, slope_low)
        high, slope_high = np.where(up, high, mid), np.where(up, slope_high, slope_mid)
        if np.all(high - low <= 1e-3 * high):
            break
    span = slope_low - slope_high
    secant = low + (high - low) * np.divide(slope_low, span, out=np.zeros(n), where=span > 0)
    return np.where(slope_high == 0, high, secant)


def solve_frame_qps(arms: np.ndarray, reserve_coefficients: np.ndarray, rhs: np.ndarray, reserve_weight: float,
                    lower: float = 0.0, tolerance: float = 1e-10, max_iterations: int = 100) -> FrameQpSolution:
    """Solve every frame's QP; ``arms`` is A [K, D, M], ``reserve_coefficients`` s [D], ``rhs`` b [K, D].

    ``tolerance`` bounds the torque-balance residual relative to max(1, |b|) per frame.
    """
    n_frames, n_dofs, _ = arms.shape
    s = np.asarray(reserve_coefficients, dtype=float)
    if reserve_weight <= 0.0:  # free reserves take every torque; the muscles rest at their lower bound
        a = np.full((n_frames, arms.shape[2]), max(lower, 0.0))
        r = (rhs - np.einsum("kdm,km->kd", arms, a)) / s
        finite = bool(np.all(np.isfinite(r)))
        return FrameQpSolution(activations=a, reserves=r, iterations=0, converged=finite,
                               max_residual=0.0 if finite else float("nan"))
    lam = np.zeros((n_frames, n_dofs))
    residual, a, r, free = _residual(arms, s, reserve_weight, lower, rhs, lam)
    limit = tolerance * np.maximum(1.0, np.max(np.abs(rhs), axis=1))
    diagonal = np.diag(s ** 2 / (2.0 * reserve_weight))
    iterations = 0
    while iterations < max_iterations:
        active = np.max(np.abs(residual), axis=1) > limit
        if not np.any(active) or not np.all(np.isfinite(residual)):
            break
        iterations += 1
        free_arms = arms * free[:, None, :]
        hessian = 0.5 * np.einsum("kdm,kem->kde", free_arms, arms) + diagonal
        step = np.linalg.solve(hessian, residual[..., None])[..., 0] * active[:, None]
        t = _exact_step(arms, s, reserve_weight, lower, rhs, lam, step)
        lam = lam + t[:, None] * step
        residual, a, r, free = _residual(arms, s, reserve_weight, lower, rhs, lam)
    relative = np.abs(residual) / limit[:, None] * tolerance
    converged = bool(np.all(np.isfinite(residual)) and np.all(np.max(np.abs(residual), axis=1) <= limit))
    return FrameQpSolution(activations=a, reserves=r, iterations=iterations, converged=converged,
                           max_residual=float(np.max(relative)) if relative.size else 0.0)
