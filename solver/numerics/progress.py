"""What a progress callback receives for each IPOPT iteration, and how it asks the solve to stop."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Callable


@dataclass(frozen=True)
class IterationInfo:
    """One IPOPT iteration as seen from the outside."""

    iteration: int
    objective: float
    infeasibility: float  # max constraint violation (unscaled)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


#: Called once per IPOPT iteration; returning True asks IPOPT to stop (status User_Requested_Stop).
ProgressCallback = Callable[[IterationInfo], "bool | None"]

#: An NLP with this many variables or more has every iteration passed to a :class:`SparseProgress`; a smaller one
#: every ``ceil(SPARSE_VARIABLES / n)``-th (at most :data:`SPARSE_MAX_STEP`): CasADi's callback costs about 0.1 ms
#: per call of its own, a sixth of an iteration of a tiny static solve.
SPARSE_VARIABLES = 10_000
SPARSE_MAX_STEP = 10


@dataclass(frozen=True)
class SparseProgress:
    """A progress callback that needs only about one iteration per millisecond or two, not each one (a service
    that forwards progress a few times a second, and whose stop may wait a few iterations of a small NLP).

    The solver calls it every :meth:`step` iterations (0, step, 2 step, ...); on an NLP of
    :data:`SPARSE_VARIABLES` variables or more, at every iteration."""

    callback: ProgressCallback

    def __call__(self, info: IterationInfo) -> "bool | None":
        return self.callback(info)

    @staticmethod
    def step(n_variables: int) -> int:
        """How many iterations apart this callback is called on an NLP of ``n_variables``."""
        return max(1, min(SPARSE_MAX_STEP, -(-SPARSE_VARIABLES // max(n_variables, 1))))


def callback_step(on_iteration: ProgressCallback, n_variables: int) -> int:
    """Every how many IPOPT iterations ``on_iteration`` is called: 1, unless it is a :class:`SparseProgress`."""
    return on_iteration.step(n_variables) if isinstance(on_iteration, SparseProgress) else 1
