"""Tidy CSV views of a result: one row per (frame, muscle), or per (frame, dof)."""

from __future__ import annotations

import csv
import io
from typing import Any

MUSCLE_COLUMNS = ("excitations", "activations", "tendon_forces", "fiber_lengths", "fiber_velocities")
MUSCLE_HEADERS = ("excitation", "activation", "tendon_force", "fiber_length", "fiber_velocity")
DOF_COLUMNS = ("reserve_torques", "muscle_torques")
DOF_HEADERS = ("reserve_torque", "muscle_torque")


def _table(result: dict[str, Any], names: list[str], keys: tuple[str, ...], headers: tuple[str, ...],
           label: str) -> str:
    time = result.get("time") or []
    arrays = []
    for key in keys:
        value = result.get(key)
        ok = isinstance(value, list) and len(value) == len(time) and all(
            isinstance(row, list) and len(row) == len(names) for row in value)
        arrays.append(value if ok else None)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(("time", label, *headers))
    for t, when in enumerate(time):
        for j, name in enumerate(names):
            writer.writerow((when, name, *("" if a is None or a[t][j] is None else a[t][j] for a in arrays)))
    return out.getvalue()


def result_csv(result: dict[str, Any], table: str = "muscles") -> str:
    """CSV text of the muscle quantities (``muscles``) or of the reserve and muscle torques (``dofs``)."""
    if table == "dofs":
        return _table(result, list(result.get("dofs") or []), DOF_COLUMNS, DOF_HEADERS, "dof")
    return _table(result, list(result.get("muscles") or []), MUSCLE_COLUMNS, MUSCLE_HEADERS, "muscle")
