"""The CasADi callback that hands each IPOPT iteration to a :data:`~solver.numerics.progress.ProgressCallback`."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from .progress import IterationInfo, ProgressCallback

_F, _G = ca.nlpsol_out().index("f"), ca.nlpsol_out().index("g")


class IterationCallback(ca.Callback):
    """CasADi callback that forwards IPOPT iterations to a ProgressCallback."""

    def __init__(self, n_x: int, n_g: int, lbg: np.ndarray, ubg: np.ndarray, callback: ProgressCallback,
                 objective_scale: float = 1.0) -> None:
        ca.Callback.__init__(self)
        self._nx, self._ng = n_x, n_g
        self._lbg, self._ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        self._callback = callback
        self._scale = objective_scale
        self._iteration = 0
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
        if name in ("f",):
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self._nx)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self._ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg: list[Any]) -> list[Any]:
        g = np.asarray(arg[_G]).ravel()
        f = float(arg[_F])
        violation = 0.0
        if g.size:
            violation = float(max(np.max(self._lbg - g, initial=0.0), np.max(g - self._ubg, initial=0.0)))
        info = IterationInfo(iteration=self._iteration, objective=f * self._scale, infeasibility=violation)
        self._iteration += 1
        stop = bool(self._callback(info))
        return [1 if stop else 0]
