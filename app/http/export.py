"""Views of a result: tidy CSV (one row per (frame, muscle), or per (frame, dof)) and OpenSim ``.sto`` tables."""

from __future__ import annotations

import csv
import io
from typing import Any

from solver import api

MUSCLE_COLUMNS = ("excitations", "activations", "tendon_forces", "fiber_lengths", "fiber_velocities", "passive_forces")
MUSCLE_HEADERS = ("excitation", "activation", "tendon_force", "fiber_length", "fiber_velocity", "passive_force")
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


#: The tables of ``?format=sto`` (OpenSim Storage files; ``states`` has OpenSim's state paths).
STO_TABLES = ("activations", "excitations", "tendon_forces", "fiber_lengths", "reserves", "states")
CSV_TABLES = ("muscles", "dofs")
#: The tables a method's results lack (the planar leg has neither excitations nor reserve torques).
STO_TABLES_MISSING = {"parameter-optimization": ("excitations", "reserves")}


def sto_tables(method: str) -> list[str]:
    """The ``?format=sto`` tables a result of ``method`` has (what the job page links to)."""
    return [t for t in STO_TABLES if t not in STO_TABLES_MISSING.get(method, ())]


def result_sto(result: dict[str, Any], table: str, problem: dict[str, Any] | None) -> str:
    """One table of the result as the text of an OpenSim ``.sto`` file (raises api.ProblemError when absent)."""
    tables = api.result_tables(result, problem)
    if table not in tables:
        raise api.ProblemError("table", f"the {result.get('method')} result has no {table} "
                                        f"(it has {', '.join(tables)})")
    out = io.StringIO()
    api.write_sto(out, result["time"], tables[table], name=f"{result.get('method', 'result')} {table}")
    return out.getvalue()
