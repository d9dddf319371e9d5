"""Views of a result: tidy CSV (one row per (point, muscle), or per (point, dof)) and OpenSim ``.sto`` tables."""

from __future__ import annotations

import csv
import io

from solver import api

#: The tables of ``?format=csv``: one row per point and muscle, or per point and dof.
CSV_TABLES = ("muscles", "dofs")
#: The tables of ``?format=sto`` (OpenSim Storage files; ``states`` has OpenSim's state paths).
STO_TABLES = api.RESULT_TABLES
#: The tables a method's results lack (the planar leg has no reserve torques, no passive forces, and excitations
#: only with activation dynamics).
STO_TABLES_MISSING = {"parameter-optimization": ("excitations", "passive_forces", "reserves")}


def result_csv(result: api.Result, table: str = "muscles") -> str:
    """CSV text of the muscle columns (``muscles``) or of the dof columns (``dofs``) of the result registry."""
    over = "dofs" if table == "dofs" else "muscles"
    columns = [c for c in api.RESULT_COLUMNS if c.over == over]
    arrays = [result.column(c.key) for c in columns]
    names = result.dofs if over == "dofs" else result.muscles
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(("time", over[:-1], *(c.header for c in columns)))
    for t, when in enumerate(result.time.tolist()):
        for j, name in enumerate(names):
            writer.writerow((when, name, *("" if a is None or a[t, j] != a[t, j] else float(a[t, j])
                                           for a in arrays)))
    return out.getvalue()


def sto_tables(method: str) -> list[str]:
    """The ``?format=sto`` tables a result of ``method`` has (what the job page links to)."""
    return [t for t in STO_TABLES if t not in STO_TABLES_MISSING.get(method, ())]


def result_sto(result: api.Result, table: str, data: api.GaitData | None) -> str:
    """One table of the result as the text of an OpenSim ``.sto`` file (raises api.ProblemError when absent)."""
    tables = api.result_tables(result, data)
    if table not in tables:
        raise api.ProblemError("table", f"the {result.method} result has no {table} "
                                        f"(it has {', '.join(tables)})")
    out = io.StringIO()
    api.write_sto(out, result.time, tables[table], name=f"{result.method or 'result'} {table}")
    return out.getvalue()
