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
    "synthetic-subject-walk": "one trial of the synthetic subject (the leg with gastroc_r and soleus_r unlike the "
                              "model), with EMG of every muscle and ultrasound of those two (101 frames)",
    "synthetic-subject-calibration": "a calibration request (mrs calibrate): two trials of the synthetic subject, "
                                     "its two muscles' three parameters to estimate",
}


def example(name: str = "synthetic-2dof", **parameters: Any) -> dict[str, Any]:
    """A synthesized problem in the gait-data schema (see :data:`EXAMPLES`; ``synthetic-subject-calibration`` is a
    calibration request)."""
    if name not in EXAMPLES:
        raise ProblemError("example", f"unknown example {name!r}; choose one of {', '.join(EXAMPLES)}")
    if name.startswith("synthetic-subject"):
        from . import subject

        if name == "synthetic-subject-calibration":
            return subject.make_request(**parameters)
        return subject.trial_problem(subject.TRIALS[0], **parameters)
    if name == "synthetic-leg":
        from .leg import make_problem as make_leg

        return make_leg(**parameters)
    from .two_dof import make_problem

    return make_problem(**parameters)
