"""Problems the project synthesizes itself: demos, docs and tests that need nothing beside the code.

The registry loads without the numerics, so the CLI can list the examples cheaply; a problem is
made only when asked for.
"""

from __future__ import annotations

from typing import Any

from ..model.errors import ProblemError

#: Problems the project synthesizes itself (name -> one-line description).
EXAMPLES: dict[str, str] = {
    "synthetic-leg": "hip, knee and ankle over a gait-like cycle, nine gait10dof18musc-like muscles, "
                     "torques from a gait-like activation pattern (101 frames)",
    "synthetic-2dof": "two joints, six muscles, torques from a chosen activation pattern (small, fast)",
}


def example(name: str = "synthetic-2dof", **parameters: Any) -> dict[str, Any]:
    """A synthesized problem in the gait-data schema (see :data:`EXAMPLES`)."""
    if name not in EXAMPLES:
        raise ProblemError("example", f"unknown example {name!r}; choose one of {', '.join(EXAMPLES)}")
    if name == "synthetic-leg":
        from .leg import make_problem as make_leg

        return make_leg(**parameters)
    from .two_dof import make_problem

    return make_problem(**parameters)
