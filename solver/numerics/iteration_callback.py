"""The CasADi callback that hands each IPOPT iteration to a :data:`~solver.numerics.progress.ProgressCallback`."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from .progress import IterationInfo, ProgressCallback

_F, _G = ca.nlpsol_out().index("f"), ca.nlpsol_out().index("g")


class IterationCallback(ca.Callback):
    """CasADi callback that forwards IPOPT iterations (every ``step``-th) to a ProgressCallback.

    It takes only the objective and the constraints (CasADi passes the other outputs empty, uncopied) and
    finds the largest bound violation in CasADi: about a millisecond an iteration on 70,000 constraints, where
    the conversion of g to NumPy alone took several."""

    def __init__(self, n_g: int, lbg: np.ndarray, ubg: np.ndarray, callback: ProgressCallback,
                 objective_scale: float = 1.0, step: int = 1) -> None:
        ca.Callback.__init__(self)
        self._ng = n_g
        self._lbg, self._ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        self._lbg_dm, self._ubg_dm = ca.DM(self._lbg), ca.DM(self._ubg)
        self._callback = callback
        self._scale = objective_scale
        self._iteration = 0
        self._step = step  # CasADi calls it at IPOPT iterations 0, step, 2 step, ... (``iteration_callback_step``)
        self.construct("mrs_iteration_callback", {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name == "g":
            return ca.Sparsity.dense(self._ng)
        return ca.Sparsity(0, 0)

    def _violation(self, g: ca.DM) -> float:
        """max(0, lbg - g, g - ubg) over the constraints (NaN when g holds a NaN)."""
        if not self._ng:
            return 0.0
        if not g.is_regular():  # NaN or Inf: NumPy's max keeps a NaN, CasADi's would drop it
            values = np.asarray(g).ravel()
            return float(max(np.max(self._lbg - values, initial=0.0), np.max(values - self._ubg, initial=0.0)))
        return max(float(ca.mmax(ca.fmax(self._lbg_dm - g, g - self._ubg_dm))), 0.0)

    def eval(self, arg: list[Any]) -> list[Any]:
        f = float(arg[_F])
        violation = self._violation(arg[_G])
        info = IterationInfo(iteration=self._iteration, objective=f * self._scale, infeasibility=violation)
        self._iteration += self._step
        stop = bool(self._callback(info))
        return [1 if stop else 0]
