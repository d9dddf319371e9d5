"""OpenSim Storage files (``.sto``/``.mot``) in plain Python: a writer, a reader and result tables.

``write_sto`` writes the header OpenSim's ``STOFileAdapter`` expects (``name``, ``version=1``,
``nRows``, ``nColumns`` counting the time column, ``inDegrees``, ``endheader``) and a tab-separated
``time`` table; ``read_sto`` parses that layout and OpenSim's own files, including the old
SIMM-style headers and the header-only files OpenSim's ``STOFileAdapter`` writes. ``result_tables``
turns a :class:`Result` into named tables, ``states`` labelled with OpenSim state paths,
so that OpenSim can load a solution. No OpenSim here.

Values are written as the shortest text that reads back to the same double, times with 12 significant
digits (:data:`TIME_DIGITS`: ``0.011``, not ``0.011000000000000001``). Gaps (JSON nulls) are written as
``nan``: ``TimeSeriesTable`` reads them, but OpenSim's older ``Storage`` reader (used by the GUI and the
classic tools) drops or zeroes a row that holds one.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import IO, Any, Callable, Iterable, Mapping, Sequence, Union

import numpy as np

from ..model.problem import GaitData, ProblemError
from ..model.settings import METABOLIC_MODELS
from ..result import COLUMNS, Result

PathOrStream = Union[str, Path, IO[str]]
#: A table as written: column labels (without ``time``) and a [frames, columns] matrix.
Table = tuple[list[str], np.ndarray]
Columns = Union[Mapping[str, Any], tuple[Sequence[str], Any]]

#: Methods whose contraction state is the fiber length (Millard2012EquilibriumMuscle's ``fiber_length``).
FIBER_LENGTH_METHODS = ("fiber-length-explicit", "fiber-length-implicit")
#: Methods whose contraction state is the normalized tendon force (DeGrooteFregly2016Muscle's state).
TENDON_FORCE_METHODS = ("tendon-force-explicit", "tendon-force-implicit")
#: The tables of a result: one per column that has a Storage table of its own, then ``states``.
RESULT_TABLES = (tuple(c.sto_table for c in COLUMNS if c.sto_table) + ("states",)
                 + tuple(f"metabolics_{m}" for m in METABOLIC_MODELS) + ("joint_loads",))


def _as_table(columns: Columns, n_rows: int) -> Table:
    """Labels and a float matrix [n_rows, C] from a dict of columns or a (labels, matrix) pair."""
    if isinstance(columns, Mapping):
        labels = [str(k) for k in columns]
        matrix = np.column_stack([np.asarray(v, dtype=float).reshape(-1) for v in columns.values()]) \
            if labels else np.zeros((n_rows, 0))
    else:
        labels, values = [str(k) for k in columns[0]], columns[1]
        matrix = np.asarray(values, dtype=float).reshape(-1, len(labels)) if labels else np.zeros((n_rows, 0))
    if matrix.shape != (n_rows, len(labels)):
        raise ValueError(f"columns must be [{n_rows} frames, {len(labels)} labels], got {list(matrix.shape)}")
    return labels, matrix


#: Significant digits of a written time: computed times such as 0.011000000000000001 are written 0.011, and a
#: time stays within 5e-12 of its value (5 ns at 1000 s), far below any frame or collocation spacing.
TIME_DIGITS = 12


def _number(value: float) -> str:
    """The shortest text that reads back to the same double; gaps as ``nan`` (as OpenSim writes them)."""
    return repr(float(value)) if math.isfinite(value) else ("nan" if math.isnan(value) else
                                                            ("inf" if value > 0 else "-inf"))


def _time(value: float) -> str:
    """A time with :data:`TIME_DIGITS` significant digits, as the shortest text of that rounded value."""
    return _number(float(f"{value:.{TIME_DIGITS}g}")) if math.isfinite(value) else _number(value)


def _lines(time: np.ndarray, labels: list[str], matrix: np.ndarray, name: str, in_degrees: bool) -> Iterable[str]:
    """Every line of the file, header first."""
    yield name
    yield "version=1"
    yield f"nRows={len(time)}"
    yield f"nColumns={len(labels) + 1}"
    yield f"inDegrees={'yes' if in_degrees else 'no'}"
    yield "endheader"
    yield "\t".join(["time", *labels])
    for t, row in zip(time, matrix):
        yield "\t".join([_time(t), *map(_number, row)])


def write_sto(path_or_stream: PathOrStream, time: Any, columns: Columns, name: str = "table",
              in_degrees: bool = False) -> None:
    """Write an OpenSim Storage file: the standard header, then a tab-separated ``time`` table."""
    times = np.asarray(time, dtype=float).reshape(-1)
    labels, matrix = _as_table(columns, len(times))
    if "\n" in name or not name.strip():
        raise ValueError("the table name must be one non-empty line")
    text = "\n".join(_lines(times, labels, matrix, name.strip(), in_degrees)) + "\n"
    if hasattr(path_or_stream, "write"):
        path_or_stream.write(text)
    else:
        Path(path_or_stream).write_text(text)


def _split_header(lines: Iterable[str], source: str) -> tuple[dict[str, str], int]:
    """The ``key=value`` header entries (plus ``name``, the first line) and the index after ``endheader``."""
    header: dict[str, str] = {}
    for index, raw in enumerate(lines):
        line = raw.strip()
        if line.lower() == "endheader":
            return header, index + 1
        if "=" in line:
            key, _, value = line.partition("=")
            header[key.strip()] = value.strip()
        elif index == 0:
            header["name"] = line
    raise ProblemError(source, "has no 'endheader' line: not an OpenSim Storage file")


def read_header(path: str | Path) -> dict[str, str]:
    """Only the header entries of a Storage file (reads no further than ``endheader``)."""
    with open(path, encoding="utf-8", errors="replace") as lines:
        return _split_header(lines, str(path))[0]


def read_sto(path: str | Path, field: str | None = None, finite: bool | None = None
             ) -> tuple[list[str], np.ndarray, np.ndarray, dict[str, str]]:
    """Read a Storage file: (labels without time, time [N], matrix [N, C], header entries).

    Its errors name the path; with ``field`` (the flag or upload the file came in) they name that field and only the
    file's own name, so that no folder of the machine that reads it shows. ``finite`` (default: when ``field`` is
    given, as a problem's inputs hold no gaps) refuses ``nan`` and ``inf``, naming the column, row and time."""
    finite = field is not None if finite is None else finite
    if field is None:
        return _read_sto(path, finite)
    try:
        return _read_sto(path, finite)
    except ProblemError as exc:
        raise ProblemError(field, f"{Path(path).name}: {exc.reason}") from None


def _read_sto(path: str | Path, finite: bool = False) -> tuple[list[str], np.ndarray, np.ndarray, dict[str, str]]:
    """:func:`read_sto`, its errors on the path."""
    source = str(path)
    header, labels, body = _table_lines(path)
    rows = [_row(line, labels, source, number, row, finite) for row, (number, line) in enumerate(body, start=1)]
    data = np.array(rows, dtype=float).reshape(len(rows), len(labels))
    if finite:
        reason = first_non_finite(labels, data, lambda row, column: body[row - 1][1].split()[column])
        if reason is not None:
            raise ProblemError(source, reason)
    return labels[1:], data[:, 0], data[:, 1:], header


def _table_lines(path: str | Path) -> tuple[dict[str, str], list[str], list[tuple[int, str]]]:
    """The header entries, the column labels (``time`` first) and the data lines (line number, text) of a file."""
    source = str(path)
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError:
        raise ProblemError(source, "is not a text file (UTF-8)") from None
    header, start = _split_header(lines, source)
    body = [(number, line) for number, line in enumerate(lines[start:], start=start + 1) if line.strip()]
    if not body:
        raise ProblemError(source, "has no column labels after 'endheader'")
    first = body[0][1]
    labels = [label.strip() for label in (first.split("\t") if "\t" in first else first.split())]
    if labels[0].lower() != "time":
        raise ProblemError(source, f"the first column must be 'time', got {labels[0]!r}")
    return header, labels, body[1:]


def _row(line: str, labels: list[str], source: str, line_number: int, row: int, finite: bool) -> list[float]:
    """One data row as floats, with the file, line, column and row named when it does not parse (a finite number
    is asked for with ``finite``)."""
    fields = line.split()
    if len(fields) != len(labels):
        raise ProblemError(source, f"line {line_number} has {len(fields)} values for {len(labels)} columns")
    try:
        return [float(text) for text in fields]
    except ValueError:
        column = next(i for i, text in enumerate(fields) if _float(text) is None)
        time = _float(fields[0]) if column else None
        raise ProblemError(source, bad_value(labels[column], row, time, fields[column], finite)) from None


def _float(text: str) -> float | None:
    """The number a value's text reads as, or None when it is none."""
    try:
        return float(text)
    except ValueError:
        return None


def bad_value(label: str, row: int, time: float | None, text: str, finite: bool = True) -> str:
    """Why a table's value is refused, saying where it is: its column, its row (from 1) and the row's time."""
    at = f" (t = {time:g} s)" if time is not None and math.isfinite(time) else ""
    return f"column {label}, row {row}{at}: {text!r} is not a {'finite ' if finite else ''}number"


def first_non_finite(labels: list[str], table: np.ndarray, text_of: Callable[[int, int], str | None]) -> str | None:
    """Why a table ([rows, columns], ``time`` first, as ``labels``) is refused at its first value that is not a
    finite number (its column, row from 1, time and own text, ``text_of(row, column)``); None when all are."""
    bad = np.argwhere(~np.isfinite(table))
    if bad.size == 0:
        return None
    row, column = int(bad[0][0]) + 1, int(bad[0][1])
    text = text_of(row, column) or repr(float(table[row - 1, column]))
    return bad_value(labels[column], row, float(table[row - 1, 0]) if column else None, text)


def cell_text(path: str | Path, row: int, column: int) -> str | None:
    """The text of one value of a Storage file's table (row from 1, column 0 the time), or None when the file's
    layout does not say (what an error about that value may quote)."""
    try:
        fields = _table_lines(path)[2][row - 1][1].split()
        return fields[column]
    except (ProblemError, IndexError, OSError):
        return None


def _max_isometric_forces(data: GaitData | None, muscles: list[str], method: str) -> np.ndarray:
    """The muscles' Fmax from the problem, needed to normalize the tendon force states."""
    if data is None:
        raise ProblemError("problem", f"a {method!r} result's normalized tendon forces need the problem "
                                      "(the muscles' max_isometric_force)")
    by_name = {m.name: m.max_isometric_force for m in data.muscles}
    missing = [m for m in muscles if m not in by_name]
    if missing:
        raise ProblemError("problem.muscles", f"has no muscle named {missing[0]!r} of the result")
    return np.array([by_name[m] for m in muscles])


def _state_columns(result: Result, data: GaitData | None) -> dict[str, np.ndarray]:
    """Contraction-state columns per suffix: fiber_length (m) or normalized_tendon_force, or none."""
    if result.rigid_tendon:
        return {}
    if result.method in FIBER_LENGTH_METHODS and result.fiber_lengths is not None:
        return {"fiber_length": result.fiber_lengths}
    if result.method in TENDON_FORCE_METHODS and result.tendon_forces is not None:
        return {"normalized_tendon_force": result.tendon_forces
                / _max_isometric_forces(data, result.muscles, result.method)}
    return {}


def _states_table(result: Result, data: GaitData | None) -> Table | None:
    """Activations and contraction states labelled ``/forceset/<muscle>/<state>``, grouped per muscle."""
    if result.activations is None:
        return None
    states = {"activation": result.activations, **_state_columns(result, data)}
    labels = [f"/forceset/{m}/{s}" for m in result.muscles for s in states]
    matrix = np.stack([states[s] for s in states], axis=2).reshape(result.time.size, -1)
    return labels, matrix


def result_tables(result: Result, data: GaitData | None = None) -> dict[str, Table]:
    """A solver result as Storage tables: one per column (activations, ..., reserves), then ``states``.

    Tables whose columns the result lacks are left out. ``states`` has ``/forceset/<m>/activation`` and,
    for compliant fiber-length methods, ``/forceset/<m>/fiber_length`` (m), or for compliant tendon-force
    methods ``/forceset/<m>/normalized_tendon_force``, which needs the problem ``data`` for Fmax.
    """
    tables: dict[str, Table] = {}
    for column in COLUMNS:
        values = result.column(column.key)
        if column.sto_table and values is not None:
            tables[column.sto_table] = (list(result.names(column)), values)
    states = _states_table(result, data)
    if states is not None:
        tables["states"] = states
    tables.update(_metabolics_tables(result))
    return tables


def _metabolics_tables(result: Result) -> dict[str, Table]:
    """``metabolics_<model>``: each muscle's rate and the total (W), at the result's points."""
    block = result.extra.get("metabolics")
    if not isinstance(block, Mapping) or len(block.get("time") or ()) != result.time.size:
        return {}
    tables: dict[str, Table] = {}
    for model in block.get("models") or []:
        summary = block.get(model) or {}
        rate = np.array(summary.get("rate"), dtype=float)
        if rate.shape != (result.time.size, len(result.muscles)):
            continue
        total = np.array(summary.get("total_rate"), dtype=float).reshape(-1, 1)
        tables[f"metabolics_{model}"] = ([*result.muscles, "total"], np.hstack([rate, total]))
    return tables


def joint_loads_table(result: Result) -> tuple[np.ndarray, Table] | None:
    """``joint_loads``: per joint ``<joint>_fx`` ... ``_mz`` (N, N*m; on the child, in the child frame) at the
    block's own times (OpenSim's IK frames), or None when the result has no joint loads."""
    block = result.extra.get("joint_loads")
    if not isinstance(block, Mapping) or not block.get("joints"):
        return None
    labels, columns = [], []
    for joint, values in block["joints"].items():
        labels += [f"{joint}_{c}" for c in ("fx", "fy", "fz", "mx", "my", "mz")]
        columns += [np.array(values["force"], dtype=float), np.array(values["moment"], dtype=float)]
    return np.array(block["time"], dtype=float), (labels, np.hstack(columns))


def write_result_sto(result: Result, directory: str | Path, data: GaitData | None = None,
                     prefix: str = "") -> dict[str, Path]:
    """Write every table of :func:`result_tables` (and ``joint_loads``) as ``<prefix><table>.sto`` in a directory."""
    folder = Path(directory)
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for table, columns in result_tables(result, data).items():
        paths[table] = folder / f"{prefix}{table}.sto"
        write_sto(paths[table], result.time, columns, name=f"{result.method or 'result'} {table}")
    loads = joint_loads_table(result)
    if loads is not None:
        paths["joint_loads"] = folder / f"{prefix}joint_loads.sto"
        write_sto(paths["joint_loads"], loads[0], loads[1], name=f"{result.method or 'result'} joint_loads")
    return paths
