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
