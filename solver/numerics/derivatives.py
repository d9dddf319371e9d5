"""Exact NLP derivatives assembled from per-point SX derivatives, for IPOPT (CasADi's ``grad_f``,
``jac_g`` and ``hess_lag`` options).

The NLP's variables are ``x = [vec(Z_1); ...; vec(Z_T); q]``: one decision matrix per :class:`Segment`
(a transcribed trial; one column per collocation point) and the global variables ``q`` they share (EMG
scale factors, estimated muscle parameters; none for a plain solve).

The transcribed NLP has a structure CasADi's MX AD of the whole graph does not use: every nonlinear
term lives at one collocation point (the point function), and the defects are *linear* in the
states and the state rates, ``defects = A z + B rates(z)`` with constant A and B from the
transcription. So the constraint Jacobian is ``[A + B diag(J_rates,k); diag(J_path,k); diag(J_ineq,k)]``
and the Lagrangian Hessian is block-diagonal, one block per point, with the point's rate multipliers
``B^T lambda_defects``. Each block is one mapped SX function evaluation. The globals add dense columns
(one per global) to the Jacobian and an arrowhead to the Hessian, each assembled from per-point blocks.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from . import compiled_functions
from .collocation import Transcription


@dataclass(frozen=True)
class Segment:
    """One transcribed trial: its point function ``(w, p, q) -> rates, path, inequalities, integrand, ...``,
    its data columns [rows, K], its transcription and its quadrature weights."""

    point: ca.Function
    data: np.ndarray
    transcription: Transcription
    n_rows: int
    start_states: tuple[int, ...]
    weights: np.ndarray

    @property
    def n_points(self) -> int:
        return int(self.data.shape[1])

    @property
    def size(self) -> int:
        """Its decision variables: rows times points."""
        return self.n_rows * self.n_points


@dataclass(frozen=True)
class NlpDerivatives:
    """The three derivative functions, in the signatures ``nlpsol`` expects."""

    grad_f: ca.Function
    jac_g: ca.Function
    hess_lag: ca.Function

    def options(self) -> dict[str, ca.Function | bool]:
        """The nlpsol options: the three functions, and no ``nlp_grad`` (the reverse-mode gradient of the whole
        Lagrangian graph, which nlpsol would otherwise differentiate at build time to recompute multipliers the
        solve does not return: the NLP has no parameters and lam_x, f and g come from IPOPT)."""
        return {"grad_f": self.grad_f, "jac_g": self.jac_g, "hess_lag": self.hess_lag, "no_nlp_grad": True,
                "calc_lam_p": False, "calc_lam_x": False, "calc_f": False, "calc_g": False}


def _selector(rows: list[int], n_columns: int) -> ca.DM:
    """The 0/1 matrix picking ``rows`` of a vector of ``n_columns``."""
    return ca.DM(ca.Sparsity.triplet(len(rows), n_columns, list(range(len(rows))), rows), 1.0)


def _linear_parts(transcription: Transcription, n_rows: int, n_points: int, n_states: int,
                  start_states: tuple[int, ...]) -> tuple[ca.DM, ca.DM]:
    """A, B with vec(defects) ; vec(start condition) = A vec(z) + B vec(rates) (constant matrices).

    Every state row has the same defects, so A and B are Kronecker products of one state's
    coefficients (from a one-row symbolic transcription) with selectors of the state rows.
    """
    x = ca.SX.sym("x", 1, n_points)
    rate = ca.SX.sym("r", 1, n_points)
    parts_a, parts_b = [], []
    start = transcription.start_condition(x, rate) if start_states else None
    for rows, selected in ((transcription.defects(x, rate), list(range(n_states))), (start, list(start_states))):
        if rows is None:
            continue
        parts_a.append(ca.kron(ca.evalf(ca.jacobian(ca.vec(rows), x)), _selector(selected, n_rows)))
        parts_b.append(ca.kron(ca.evalf(ca.jacobian(ca.vec(rows), rate)), _selector(selected, n_states)))
    return ca.vertcat(*parts_a), ca.vertcat(*parts_b)


def _block_diagonal(stacked: ca.MX, block: ca.Sparsity, n_points: int) -> ca.MX:
    """The block-diagonal matrix whose blocks are a map's horizontally stacked outputs (same nonzeros)."""
    return ca.sparsity_cast(stacked, ca.diagcat(*([block] * n_points)))


def _transposed_stack(stacked: ca.MX) -> ca.MX:
    """[n x m] blocks stacked vertically, from a map's horizontally stacked [m x n] transposes."""
    return ca.transpose(stacked)


@dataclass(frozen=True)
class _SegmentParts:
    """One segment's pieces of f, g, their first and second derivatives, as MX on the NLP's x."""

    f: ca.MX
    grad_z: ca.MX
    grad_q: ca.MX | None
    g: ca.MX
    jac_z: ca.MX
    jac_q: ca.MX | None
    hess: tuple[ca.MX, ca.MX | None, ca.MX | None]  # zz (upper triangle), zq, qq (upper triangle)


#: The Hessian block as the reverse-mode Jacobian of the reverse-mode gradient: about 9% fewer SX instructions
#: than ``ca.hessian``'s symmetric forward sweeps (the same values to rounding), for a few ms more to build.
_REVERSE_ONLY = {"allow_forward": False}


@dataclass(frozen=True)
class PointFunctions:
    """A segment's per-point functions, all of ``(w, p, q)``: the values IPOPT evaluates at its trial points
    (``values``: rates, path, inequalities; ``integrand``), the cost and its gradient, the first-order ones (values
    and Jacobian blocks) and the second-order one (Hessian block, also of the multipliers), and the blocks'
    sparsity. Compiled to C when the segment is big enough to gain (:data:`COMPILE_WORK`)."""

    values: ca.Function
    integrand: ca.Function
    cost: ca.Function
    first: ca.Function
    second: ca.Function
    sparsities: tuple[ca.Sparsity, ...]


#: The per-point functions' names, in :class:`PointFunctions`' order (the compiled libraries' symbols).
_NAMES = ("point_values", "point_integrand", "point_cost", "point_first", "point_second")


@lru_cache(maxsize=1)
def _source_digest() -> str:
    """A digest of this module's source: the per-point functions are made by it, so a changed module makes new ones."""
    return hashlib.sha256(Path(__file__).read_bytes()).hexdigest()


def _cache_keys(point: ca.Function, n_globals: int) -> list[str]:
    """The compile cache's keys of a segment's per-point functions: what they are made from (the point function,
    the globals' count and this module), so a cached library is found without building the function itself."""
    made_from = "\0".join([point.serialize(), str(n_globals), _source_digest()])
    return [f"{made_from}\0{name}" for name in _NAMES]


def _from_cache(keys: list[str]) -> PointFunctions | None:
    """A segment's per-point functions from the compile cache (all of them, with their blocks' sparsity), if there."""
    found = compiled_functions.cached(_NAMES, keys)
    if found is None:
        return None
    first, second = found[3], found[4]
    return PointFunctions(*found, (first.sparsity_out(3), first.sparsity_out(4), first.sparsity_out(5),
                                   second.sparsity_out(0)))


def point_functions(segment: Segment, n_globals: int, compile_missing: bool = True) -> PointFunctions:
    """The per-point functions of a segment, built once from one symbolic evaluation of its point function, or
    loaded from the compile cache without building them when compiled before (``compile_missing``: compile them when
    they are not, if the segment is big enough)."""
    keys = _cache_keys(segment.point, n_globals) if compiled_functions.enabled() else None
    hit = _from_cache(keys) if keys else None
    if hit is not None:
        return hit
    w = ca.SX.sym("w", segment.n_rows)
    p = ca.SX.sym("p", segment.point.size1_in(1))
    q = ca.SX.sym("q", n_globals)
    rates, path, inequalities, integrand = segment.point(w, p, q)[:4]
    values = ca.Function("point_values", [w, p, q], [rates, path, inequalities], ["w", "p", "q"],
                         ["rates", "path", "inequalities"])
    integrand_only = ca.Function("point_integrand", [w, p, q], [integrand], ["w", "p", "q"], ["integrand"])
    blocks = [ca.jacobian(rates, w), ca.jacobian(path, w), ca.jacobian(inequalities, w)]
    cost_out = [integrand, ca.gradient(integrand, w)] + ([ca.gradient(integrand, q)] if n_globals else [])
    first_out = [rates, path, inequalities, *blocks]
    if n_globals:
        first_out += [ca.jacobian(rates, q).T, ca.jacobian(path, q).T, ca.jacobian(inequalities, q).T]
    mu = [ca.SX.sym("mu_rates", rates.numel()), ca.SX.sym("mu_path", path.numel()),
          ca.SX.sym("mu_ineq", inequalities.numel()), ca.SX.sym("mu_f")]
    lagrangian = mu[3] * integrand + ca.dot(mu[0], rates) + ca.dot(mu[1], path) + ca.dot(mu[2], inequalities)
    gradient_w = ca.gradient(lagrangian, w)
    hessian_block = ca.triu(ca.jacobian(gradient_w, w, _REVERSE_ONLY))
    second_out = [hessian_block]
    if n_globals:
        second_out += [ca.jacobian(gradient_w, q).T, ca.hessian(lagrangian, q)[0]]
    cost = ca.Function("point_cost", [w, p, q], cost_out)
    first = ca.Function("point_first", [w, p, q], first_out)
    second = ca.Function("point_second", [w, p, q, *mu], second_out)
    functions = _maybe_compiled((values, integrand_only, cost, first, second), (cost, first, second),
                                segment.n_points, keys, compile_missing)
    sparsities = (blocks[0].sparsity(), blocks[1].sparsity(), blocks[2].sparsity(), hessian_block.sparsity())
    return PointFunctions(*functions, sparsities)


#: Segments whose point functions do at least this much work per NLP evaluation (points times SX instructions, the
#: three derivative functions summed) are compiled to C: the first solve of a model pays the compile (seconds; it may
#: be slower than interpreted), every later one loads the cached library and gains. Below it (9 or 18 muscles at 200
#: intervals) the gain is too small to risk a cold compile, so small problems are never slower; above it: 43 muscles
#: from 100 intervals on, 9 muscles from about 400.
COMPILE_WORK = 5e6
#: A solve with a wall-time limit under this many seconds compiles nothing that is not cached yet: a cold compile
#: (seconds) comes before IPOPT's clock starts, and the job's time limit must stay its own.
COLD_COMPILE_MIN_WALL_TIME = 60.0


def may_compile(max_wall_time: float | None) -> bool:
    """Whether a solve with this wall-time limit may compile point functions missing from the cache."""
    return max_wall_time is None or max_wall_time >= COLD_COMPILE_MIN_WALL_TIME


def _maybe_compiled(functions: tuple[ca.Function, ...], measured: tuple[ca.Function, ...], n_points: int,
                    keys: list[str] | None, compile_missing: bool = True) -> tuple[ca.Function, ...]:
    """The functions compiled to C (cached under ``keys``) when the segment is big enough to gain (the work of
    ``measured``), else as they are."""
    if n_points * sum(f.n_instructions() for f in measured) < COMPILE_WORK:
        return functions
    return tuple(compiled_functions.compiled(functions, keys, compile_missing))


def map_points(function: ca.Function, n_points: int, n_globals: int, n_summed: tuple[int, ...] = ()) -> ca.Function:
    """``function`` over the points, the globals (input 2) the same for every point; without globals a plain map
    (the shared empty input needs no repetition, and the wrapper that repeats it costs a few ms to build)."""
    if not n_globals and not n_summed:
        return function.map(n_points, "serial")
    return function.map(f"{function.name()}_map", "serial", n_points, [2], list(n_summed))


def _segment_parts(segment: Segment, functions: PointFunctions, linear: tuple[ca.DM, ca.DM], z: ca.MX, q: ca.MX,
                   lam_f: ca.MX, lam_g: ca.MX, n_globals: int, objective_scale: float) -> _SegmentParts:
    n_points, n_rows = segment.n_points, segment.n_rows
    cost, first, second, sparsities = functions.cost, functions.first, functions.second, functions.sparsities
    a, b = linear
    data = ca.DM(segment.data)
    quad = ca.DM(np.asarray(segment.weights, dtype=float).reshape(1, -1) / objective_scale)

    cost_values = map_points(cost, n_points, n_globals).call([z, data, q])
    f = ca.mtimes(cost_values[0], quad.T)
    grad_z = ca.vec(cost_values[1] * ca.repmat(quad, n_rows, 1))
    grad_q = ca.mtimes(cost_values[2], quad.T) if n_globals else None

    first_values = map_points(first, n_points, n_globals).call([z, data, q])
    r, g_path, g_ineq, j_rates, j_path, j_ineq = first_values[:6]
    n_states, n_path, n_ineq = r.size1(), g_path.size1(), g_ineq.size1()
    g = ca.vertcat(ca.mtimes(a, ca.vec(z)) + ca.mtimes(b, ca.vec(r)), ca.vec(g_path), ca.vec(g_ineq))
    j_defects = a + ca.mtimes(b, _block_diagonal(j_rates, sparsities[0], n_points))
    jac_z = ca.vertcat(j_defects, _block_diagonal(j_path, sparsities[1], n_points),
                       _block_diagonal(j_ineq, sparsities[2], n_points))
    jac_q = None
    if n_globals:
        jr_q, jp_q, ji_q = (_transposed_stack(v) for v in first_values[6:9])
        jac_q = ca.vertcat(ca.mtimes(b, jr_q), jp_q, ji_q)

    n_defects = a.size1()
    mu_rates = ca.reshape(ca.mtimes(b.T, lam_g[:n_defects]), n_states, n_points)
    mu_path = ca.reshape(lam_g[n_defects:n_defects + n_path * n_points], n_path, n_points)
    mu_ineq = ca.reshape(lam_g[n_defects + n_path * n_points:], n_ineq, n_points)
    summed = (2,) if n_globals else ()
    second_values = map_points(second, n_points, n_globals, summed).call([z, data, q, mu_rates, mu_path, mu_ineq,
                                                                       lam_f * quad])
    hess_zz = _block_diagonal(second_values[0], sparsities[3], n_points)
    hess_zq = _transposed_stack(second_values[1]) if n_globals else None
    hess_qq = ca.triu(second_values[2]) if n_globals else None
    return _SegmentParts(f, grad_z, grad_q, g, jac_z, jac_q, (hess_zz, hess_zq, hess_qq))


def nlp_derivatives(segments: list[Segment], n_globals: int, objective_scale: float,
                    functions: list[PointFunctions] | None = None) -> NlpDerivatives:
    """The derivative functions of min sum_t sum_k w_tk integrand_tk / scale s.t. each segment's
    [defects; path; inequalities], for x = [vec(Z_1); ...; vec(Z_T); q]; ``functions``: the segments' point
    functions where the caller has them already."""
    functions = functions or [point_functions(s, n_globals) for s in segments]
    n_x = sum(s.size for s in segments) + n_globals
    x = ca.MX.sym("x", n_x)
    q = x[n_x - n_globals:] if n_globals else ca.MX(0, 1)
    lam_f = ca.MX.sym("lam_f")
    linear = [_linear_parts(s.transcription, s.n_rows, s.n_points, f.values.size1_out(0), s.start_states)
              for s, f in zip(segments, functions)]
    n_g = [a.size1() + (f.values.size1_out(1) + f.values.size1_out(2)) * s.n_points
           for s, f, (a, _) in zip(segments, functions, linear)]
    lam_g = ca.MX.sym("lam_g", sum(n_g))
    parts, start, row = [], 0, 0
    for segment, own, linear_parts, rows in zip(segments, functions, linear, n_g):
        z = ca.reshape(x[start:start + segment.size], segment.n_rows, segment.n_points)
        parts.append(_segment_parts(segment, own, linear_parts, z, q, lam_f, lam_g[row:row + rows], n_globals,
                                    objective_scale))
        start, row = start + segment.size, row + rows
    empty = ca.MX.sym("p", 0)
    f = sum((part.f for part in parts), ca.MX(0))
    gradient = ca.vertcat(*[part.grad_z for part in parts],
                          *([sum((part.grad_q for part in parts), ca.MX(n_globals, 1))] if n_globals else []))
    grad_f = ca.Function("grad_f", [x, empty], [f, gradient], ["x", "p"], ["f", "grad_f_x"])
    g = ca.vertcat(*[part.g for part in parts])
    jac = ca.diagcat(*[part.jac_z for part in parts])
    hess = ca.diagcat(*[part.hess[0] for part in parts])
    if n_globals:
        jac = ca.horzcat(jac, ca.vertcat(*[part.jac_q for part in parts]))
        hess_qq = sum((part.hess[2] for part in parts), ca.MX(n_globals, n_globals))
        hess = ca.blockcat([[hess, ca.vertcat(*[part.hess[1] for part in parts])],
                            [ca.MX(n_globals, hess.size2()), hess_qq]])
    jac_g = ca.Function("jac_g", [x, empty], [g, jac], ["x", "p"], ["g", "jac_g_x"])
    hess_lag = ca.Function("hess_lag", [x, empty, lam_f, lam_g], [hess],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    return NlpDerivatives(grad_f, jac_g, hess_lag)
