"""A problem's size before solving: NLP variables plus constraint rows, from its dimensions and settings.

Pure arithmetic, so the service can refuse a request that would exhaust memory during set-up.
Per collocation point a dynamic formulation has about 4M + D variables (two muscle states, their
controls, the reserves) and 2M + D constraint rows (the dynamics and the torque balance); static
optimization has M + D variables and D rows per frame.
"""

from __future__ import annotations

from ..model.settings import DynamicSettings, MethodSettings, PlanarLegSettings, StaticSettings

#: Variables plus rows per node of the planar-leg parameter optimization (its few muscles and dofs).
PLANAR_LEG_PER_NODE = 60


def estimate_size(n_frames: int, n_dofs: int, n_muscles: int, settings: MethodSettings) -> int:
    """Estimated NLP variables plus constraint rows of a solve with these settings."""
    m, d = n_muscles, n_dofs
    if isinstance(settings, StaticSettings):
        points = n_frames if settings.mesh_intervals is None else settings.mesh_intervals + 1
        return points * (m + 2 * d)
    if isinstance(settings, PlanarLegSettings):
        return settings.nodes * PLANAR_LEG_PER_NODE
    assert isinstance(settings, DynamicSettings)
    return settings.scheme.n_points(settings.mesh_intervals) * ((4 * m + d) + (2 * m + d))
