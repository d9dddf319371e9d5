"""Views of a result: tidy CSV (one row per (point, muscle), or per (point, dof)) and OpenSim ``.sto`` tables."""

from __future__ import annotations

import csv
import io

from solver import api

#: The tables of ``?format=csv``: one row per point and muscle, or per point and dof; ``metabolics``: one row per
#: point and muscle (and ``total``) with each model's rate (W); ``joint_loads``: one row per point and joint.
CSV_TABLES = ("muscles", "dofs", "metabolics", "joint_loads")
#: ``.sto`` tables only some results have (the options metabolics and joint_loads decide).
OPTIONAL_STO_TABLES = tuple(t for t in api.RESULT_TABLES if t.startswith("metabolics_") or t == "joint_loads")
#: The tables of ``?format=sto`` (OpenSim Storage files; ``states`` has OpenSim's state paths).
STO_TABLES = api.RESULT_TABLES
#: The tables a method's results lack (the planar leg has no reserve torques, no passive forces, and excitations
#: only with activation dynamics).
STO_TABLES_MISSING = {"parameter-optimization": ("excitations", "passive_forces", "reserves")}


def result_csv(result: api.Result, table: str = "muscles") -> str:
    """CSV text of the muscle columns (``muscles``) or of the dof columns (``dofs``) of the result registry, or of
    the metabolic rates (``metabolics``)."""
    if table == "metabolics":
        return metabolics_csv(result)
    if table == "joint_loads":
        return joint_loads_csv(result)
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


def metabolics_csv(result: api.Result) -> str:
    """CSV of the metabolic rates: time, muscle (or ``total``), one ``<model>_rate`` column (W) per model."""
    block = result.extra.get("metabolics")
    if not isinstance(block, dict) or not block.get("models"):
        raise api.ProblemError("table", "the result has no metabolics (option metabolics is none)")
    models = list(block["models"])
    rates = [[*(block[m]["rate"][t]), block[m]["total_rate"][t]] for m in models for t in range(len(block["time"]))]
    n = len(block["time"])
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(("time", "muscle", *(f"{m}_rate" for m in models)))
    for t, when in enumerate(block["time"]):
        for j, name in enumerate([*result.muscles, "total"]):
            writer.writerow((when, name, *("" if rates[k * n + t][j] is None else rates[k * n + t][j]
                                           for k in range(len(models)))))
    return out.getvalue()


def joint_loads_csv(result: api.Result) -> str:
    """CSV of the joint loads: time, joint, force and moment (N, N*m; child frame) and the force in body weights."""
    block = result.extra.get("joint_loads")
    if not isinstance(block, dict) or not block.get("joints"):
        raise api.ProblemError("table", "the result has no joint loads (option joint_loads)")
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(("time", "joint", "fx", "fy", "fz", "mx", "my", "mz", "fx_bw", "fy_bw", "fz_bw", "f_bw"))
    for t, when in enumerate(block["time"]):
        for joint, v in block["joints"].items():
            writer.writerow((when, joint, *v["force"][t], *v["moment"][t], *v["force_bw"][t],
                             v["force_magnitude_bw"][t]))
    return out.getvalue()


def sto_tables(method: str, present: tuple[str, ...] = ()) -> list[str]:
    """The ``?format=sto`` tables a result of ``method`` has (what the job page links to); of the optional
    tables, those in ``present``."""
    return [t for t in STO_TABLES if t not in STO_TABLES_MISSING.get(method, ())
            and (t not in OPTIONAL_STO_TABLES or t in present)]


def result_sto(result: api.Result, table: str, data: api.GaitData | None) -> str:
    """One table of the result as the text of an OpenSim ``.sto`` file (raises api.ProblemError when absent)."""
    if table == "joint_loads":
        loads = api.joint_loads_table(result)
        if loads is None:
            raise api.ProblemError("table", "the result has no joint loads (option joint_loads)")
        out = io.StringIO()
        api.write_sto(out, loads[0], loads[1], name=f"{result.method or 'result'} joint_loads")
        return out.getvalue()
    tables = api.result_tables(result, data)
    if table not in tables:
        raise api.ProblemError("table", f"the {result.method} result has no {table} "
                                        f"(it has {', '.join(tables)})")
    out = io.StringIO()
    api.write_sto(out, result.time, tables[table], name=f"{result.method or 'result'} {table}")
    return out.getvalue()
