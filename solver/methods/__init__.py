"""The methods: a request checked into typed data and settings, and the module that solves each settings class.

``api.validate`` and ``api.solve`` come through here, and so does the study. A problem's plausibility
is checked once (its warnings then travel with the :class:`GaitData`), however often it is solved.
The numerical modules load on the first solve (or :func:`preload`), so validating a request needs only numpy.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

from ..model.plausibility import checked
from ..model.problem import GaitData
from ..model.settings import DynamicSettings, MethodSettings, PlanarLegSettings, StaticSettings, settings_for
from ..numerics.progress import ProgressCallback
from ..result import Result


def preload() -> None:
    """Import every module a solve needs now (a solve process under a memory limit cannot map new libraries)."""
    from ..analysis import energy, references, report  # noqa: F401
    from ..io import resample  # noqa: F401
    from ..numerics import groups  # noqa: F401
    from . import dynamic, planar_leg, static  # noqa: F401


def validate(problem: Mapping[str, Any] | GaitData, method: str, options: Mapping[str, Any] | None = None
             ) -> tuple[GaitData, MethodSettings]:
    """A problem (shape and plausibility), a method and its options checked into typed data and settings."""
    settings = settings_for(method, options)
    data = checked(problem if isinstance(problem, GaitData) else GaitData.from_dict(problem))
    from ..analysis.energy import check_joint_load_inputs, check_muscle_names

    check_muscle_names(settings, data.muscle_names)
    check_joint_load_inputs(settings, data)
    if isinstance(settings, PlanarLegSettings):
        from .planar_leg import check

        check(data)
    return data, settings


def solve(data: GaitData, settings: MethodSettings, on_iteration: ProgressCallback | None = None,
          group_processes: int = 1) -> Result:
    """Solve checked data with checked settings; the plausibility warnings, the ``emg`` block and the
    ``metabolics`` block (see :mod:`solver.analysis.energy`) are attached. ``group_processes``: how many
    independent groups (both legs) a dynamic method may solve at once."""
    from ..analysis.energy import metabolics_block
    from .tracking import ineffective_tracking

    data = checked(data)
    result = _dispatch(data, settings, on_iteration, group_processes)
    extra = {**result.extra, "emg": data.extra["emg"]} if "emg" in data.extra else dict(result.extra)
    metabolics = metabolics_block(result, data, settings)
    if metabolics is not None:
        extra["metabolics"] = metabolics
    warnings = (*(data.warnings or ()), *ineffective_tracking(data, settings), *result.warnings)
    return dataclasses.replace(result, warnings=warnings, extra=extra)


def _dispatch(data: GaitData, settings: MethodSettings, on_iteration: ProgressCallback | None,
              group_processes: int = 1) -> Result:
    if isinstance(settings, StaticSettings):
        from .static import solve_static

        return solve_static(data, settings, on_iteration)
    if isinstance(settings, DynamicSettings):
        from ..numerics.groups import solve_by_groups
        from .dynamic import solve_dynamic

        return solve_by_groups(data, settings, solve_dynamic, on_iteration, group_processes)
    if isinstance(settings, PlanarLegSettings):
        from .planar_leg import solve as solve_planar_leg

        return solve_planar_leg(data, settings, on_iteration)
    raise TypeError(f"no method solves {type(settings).__name__}")
