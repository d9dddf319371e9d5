"""The Storage writer and reader (plain Python), result tables, and OpenSim reading what they write.

OpenSim cannot share a process with casadi (the solver), so what OpenSim reads back is gathered by this
file run as a script in a fresh interpreter (``python test_sto.py DIR``), which never imports the solver.
"""

from __future__ import annotations

import importlib.util
import io
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from solver.io.opensim import load_opensim, run_fresh_python
from solver.io.sto import read_header, read_sto, result_tables, write_result_sto, write_sto
from solver.model.problem import ProblemError

from shared_data import SHARED_DATA

needs_opensim = pytest.mark.skipif(importlib.util.find_spec("opensim") is None,
                                   reason="OpenSim's Python package is not installed (pip install '.[opensim]')")
SHARED_OPENSIM = SHARED_DATA.parent / "opensim"
OPENSIM_ID = SHARED_OPENSIM / "Pipelines/Gait10dof18musc/OutputReference/ID/Results/subject01_walk_ID.sto"
OPENSIM_SIMM_IK = SHARED_OPENSIM / "Pipelines/Gait2392_Simbody/OutputReference/subject01_walk1_ik.mot"
TIME = np.array([0.0, 0.01, 0.02, 1 / 3])
COLUMNS = {"hip_flexion_r": [0.1, -2.5e-7, np.pi, 1e300], "/forceset/soleus_r/activation": [0.01, 0.5, 1.0, np.nan]}
FINITE = {"a": [1.0, 2.0, -3.5e-12, 4.0], "b": [0.1, 0.2, 0.3, 1 / 7]}
#: The OpenSim muscle class whose state names each method's states table uses.
STATE_CASES = {"fiber-length-implicit": "Millard2012EquilibriumMuscle",
               "tendon-force-explicit": "DeGrooteFregly2016Muscle"}


@pytest.fixture(scope="module")
def results() -> dict[str, Any]:
    """Three real solutions of a small synthetic problem: rigid static, fiber-length and tendon-force states."""
    from solver import api
    from solver.examples.two_dof import make_problem

    problem = make_problem(n_frames=11, muscles=3)
    solved = {m: api.solve(problem, m, {} if m == "static" else {"mesh_intervals": 10})
              for m in ("static", "fiber-length-implicit", "tendon-force-explicit")}
    return {"problem": problem, "data": api.validate(problem, "static")[0], **solved}


def test_round_trip_keeps_labels_every_bit_of_the_values_and_times_to_12_digits(tmp_path: Path):
    path = tmp_path / "table.sto"
    write_sto(path, TIME, COLUMNS, name="round trip")
    labels, time, matrix, header = read_sto(path)
    assert labels == list(COLUMNS)
    assert time.tolist() == [0.0, 0.01, 0.02, 0.333333333333]
    np.testing.assert_allclose(time, TIME, rtol=5e-12, atol=0)
    np.testing.assert_array_equal(matrix, np.column_stack(list(COLUMNS.values())))
    assert header == {"name": "round trip", "version": "1", "nRows": "4", "nColumns": "3", "inDegrees": "no"}
    assert read_header(path) == header
    assert path.read_text().splitlines()[:7] == ["round trip", "version=1", "nRows=4", "nColumns=3", "inDegrees=no",
                                                 "endheader", "time\thip_flexion_r\t/forceset/soleus_r/activation"]


def test_labels_and_matrix_to_a_stream_in_degrees():
    stream = io.StringIO()
    write_sto(stream, TIME, (["a", "b", "c"], np.arange(12.0).reshape(4, 3)), name="Coordinates", in_degrees=True)
    assert "inDegrees=yes\n" in stream.getvalue()
    assert stream.getvalue().splitlines()[-1] == "0.333333333333\t9.0\t10.0\t11.0"


def test_computed_times_are_written_cleanly_and_read_back(tmp_path: Path):
    time = np.cumsum([0.0] + [0.001] * 19)  # a grid summed step by step: 0.011000000000000003, ...
    assert repr(float(time[11])) == "0.011000000000000003"
    time = np.concatenate([time, [0.1 + 0.2, 1234.5678901234567, 1e-5]])
    time[11] = 0.1 * 0.11  # 0.011000000000000001: a rounding tail such as resampling leaves on frame times
    path = tmp_path / "times.sto"
    write_sto(path, time, {"a": np.arange(time.size) + 0.1}, name="times")
    rows = [line.split("\t") for line in path.read_text().splitlines()[7:]]
    assert [r[0] for r in rows][10:] == ["0.01", "0.011", "0.012", "0.013", "0.014", "0.015", "0.016", "0.017",
                                         "0.018", "0.019", "0.3", "1234.56789012", "1e-05"]
    _labels, read, values, _header = read_sto(path)
    assert read[11] == 0.011 and read[-3] == 0.3
    np.testing.assert_allclose(read, time, rtol=5e-12, atol=0)
    assert values[:, 0].tolist() == (np.arange(time.size) + 0.1).tolist()  # values keep every bit


def test_shapes_and_bad_files_are_refused(tmp_path: Path):
    with pytest.raises(ValueError, match="4 frames, 2 labels"):
        write_sto(tmp_path / "x.sto", TIME, (["a", "b"], np.zeros((3, 2))))
    (tmp_path / "no_end.sto").write_text("name\nversion=1\ntime\ta\n0\t1\n")
    with pytest.raises(ProblemError, match="no 'endheader'"):
        read_sto(tmp_path / "no_end.sto")
    (tmp_path / "short.sto").write_text("name\nendheader\ntime\ta\n0\t1\n\n0.1\n")
    with pytest.raises(ProblemError, match="line 6 has 1 values for 2 columns"):
        read_sto(tmp_path / "short.sto")


@pytest.mark.skipif(not OPENSIM_ID.exists(), reason=f"OpenSim's own files are not at {OPENSIM_ID.parent}")
def test_reads_opensim_files_including_a_simm_header():
    labels, time, matrix, header = read_sto(OPENSIM_ID)
    assert header["name"] == "Inverse Dynamics Generalized Forces" and header["inDegrees"] == "no"
    assert labels[3] == "hip_flexion_r_moment" and matrix.shape == (151, 10)
    assert time[0] == -5e-7 and matrix[0, 3] == 16.77513537
    labels, time, matrix, header = read_sto(OPENSIM_SIMM_IK)
    assert "inDegrees" not in header and header["nColumns"] == "165"
    assert labels[6] == "hip_flexion_r" and matrix.shape == (211, 164) and time[-1] == 4.0


@pytest.fixture(scope="module")
def read_by_opensim(results: dict[str, dict], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Write a table and the states of two results, then let OpenSim read them in a fresh interpreter."""
    folder = tmp_path_factory.mktemp("sto")
    write_sto(folder / "table.sto", TIME, COLUMNS, name="round trip")
    write_sto(folder / "finite.sto", TIME, FINITE, name="no gaps")  # Storage mangles rows holding nan
    cases = {}
    for method, kind in STATE_CASES.items():
        paths = write_result_sto(results[method], folder / method, results["data"], prefix="walk_")
        cases[method] = {"states": str(paths["states"]), "muscles": results[method].muscles, "kind": kind,
                         "files": sorted(p.name for p in paths.values())}
    (folder / "cases.json").write_text(json.dumps(cases))
    done = run_fresh_python([__file__, str(folder)], timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    return {"folder": folder, "cases": cases, **json.loads((folder / "opensim.json").read_text())}


@needs_opensim
@pytest.mark.parametrize("reader, columns", [("TimeSeriesTable", COLUMNS), ("Storage", FINITE)])
def test_opensim_reads_the_written_file_back(read_by_opensim, reader: str, columns: dict):
    table = read_by_opensim["tables"][reader]
    assert table["labels"] == list(columns)
    np.testing.assert_allclose(table["time"], TIME, rtol=5e-12, atol=0)  # times to 12 significant digits
    np.testing.assert_array_equal(table["matrix"], np.column_stack(list(columns.values())))
    assert table["inDegrees"] == "no"


@needs_opensim
def test_reads_what_opensim_writes(read_by_opensim):
    labels, time, matrix, header = read_sto(read_by_opensim["folder"] / "written_by_opensim.sto")
    assert labels == ["/forceset/a/activation", "b"] and time.tolist() == [0.0, 0.5, 1.0]
    np.testing.assert_allclose(matrix, [[0.25, -1.0], [0.5, 1e-9], [0.75, 3.0]], rtol=1e-12)
    assert header["inDegrees"] == "no" and header["version"] == "3"  # no name line, no nRows: version 3
    assert "name" not in header and header["OpenSimVersion"].startswith("4.")


def test_result_tables_name_columns_by_muscle_dof_and_state(results):
    problem, result = results["problem"], results["tendon-force-explicit"]
    tables = result_tables(result, results["data"])
    assert list(tables) == ["excitations", "activations", "tendon_forces", "fiber_lengths", "fiber_velocities",
                            "passive_forces", "reserves", "states", "metabolics_bhargava2004"]
    muscles = result.muscles
    labels, rates = tables["metabolics_bhargava2004"]
    assert labels == [*muscles, "total"]
    np.testing.assert_allclose(rates[:, -1], rates[:, :-1].sum(axis=1), rtol=1e-12)
    assert tables["reserves"][0] == result.dofs and tables["tendon_forces"][0] == muscles
    np.testing.assert_array_equal(tables["tendon_forces"][1], result.tendon_forces)
    labels, states = tables["states"]
    assert labels == [f"/forceset/{m}/{s}" for m in muscles for s in ("activation", "normalized_tendon_force")]
    fmax = np.array([m["max_isometric_force"] for m in problem["muscles"]])
    np.testing.assert_allclose(states[:, 1::2], result.tendon_forces / fmax, rtol=1e-15)
    np.testing.assert_array_equal(states[:, 0::2], result.activations)
    with pytest.raises(ProblemError, match="max_isometric_force"):
        result_tables(result)


def test_states_follow_the_formulation(results):
    labels, states = result_tables(results["fiber-length-implicit"])["states"]
    assert labels[:2] == [f"/forceset/{results['problem']['muscles'][0]['name']}/{s}"
                          for s in ("activation", "fiber_length")]
    np.testing.assert_array_equal(states[:, 1::2], results["fiber-length-implicit"].fiber_lengths)
    labels, _ = result_tables(results["static"])["states"]  # rigid tendon: no contraction state
    assert all(label.endswith("/activation") for label in labels)
    from solver import api

    stored = results["static"].to_dict()
    gapped = api.Result.from_dict({**stored, "reserve_torques": None,
                                   "activations": [[None, *row[1:]] for row in stored["activations"]]})
    tables = result_tables(gapped)
    assert "reserves" not in tables and np.isnan(tables["activations"][1][:, 0]).all()


@needs_opensim
@pytest.mark.parametrize("method", list(STATE_CASES))
def test_opensim_accepts_the_states_file(results, read_by_opensim, method: str):
    case, read = read_by_opensim["cases"][method], read_by_opensim["states"][method]
    assert case["files"] == sorted(f"walk_{t}.sto" for t in result_tables(results[method], results["data"]))
    labels, states = result_tables(results[method], results["data"])["states"]
    assert set(labels) <= set(read["state_names"])  # every label is a state of the model
    assert read["frames"] == len(results[method].time)
    assert read["last_state"] == states[-1].tolist()  # StatesTrajectory put each value in its state


def _muscle_model(muscles: list[str], kind: str) -> Any:
    """A pendulum carrying the named muscles, all of one OpenSim muscle class (compliant tendons)."""
    osim = load_opensim()
    model = osim.Model()
    body = osim.Body("link", 1.0, osim.Vec3(0, -0.2, 0), osim.Inertia(0.01))
    model.addBody(body)
    zero = osim.Vec3(0)
    model.addJoint(osim.PinJoint("pin", model.getGround(), zero, zero, body, zero, zero))
    for name in muscles:
        muscle = getattr(osim, kind)()
        muscle.setName(name)
        muscle.set_ignore_tendon_compliance(False)
        muscle.addNewPathPoint(f"{name}_o", model.getGround(), osim.Vec3(0.05, 0.1, 0))
        muscle.addNewPathPoint(f"{name}_i", body, osim.Vec3(0.03, -0.2, 0))
        model.addForce(muscle)
    model.finalizeConnections()
    model.initSystem()
    return model


def tables_written_by_opensim(osim: Any) -> Any:
    """A small TimeSeriesTable built with OpenSim's API, for STOFileAdapter.write."""
    table = osim.TimeSeriesTable()
    table.setColumnLabels(["/forceset/a/activation", "b"])
    for t, row in ((0.0, (0.25, -1.0)), (0.5, (0.5, 1e-9)), (1.0, (0.75, 3.0))):
        table.appendRow(t, osim.RowVector(list(row)))
    table.addTableMetaDataString("inDegrees", "no")
    return table


def _read_by_storage(osim: Any, path: Path) -> dict[str, Any]:
    """A file as OpenSim's older Storage class reads it (labels, time, matrix, inDegrees)."""
    storage = osim.Storage(str(path))
    labels = storage.getColumnLabels()
    names = [labels.get(i) for i in range(1, labels.getSize())]

    def column(fill: Any) -> list[float]:
        values = osim.ArrayDouble()
        fill(values)
        return [values.get(i) for i in range(values.getSize())]

    matrix = [column(lambda a, n=n: storage.getDataColumn(n, a)) for n in names]
    return {"labels": names, "time": column(storage.getTimeColumn), "matrix": np.transpose(matrix).tolist(),
            "inDegrees": "yes" if storage.isInDegrees() else "no"}


def _opensim_readback(folder: Path) -> dict[str, Any]:
    """What OpenSim reads from the files of ``read_by_opensim`` (runs in the fresh interpreter)."""
    osim = load_opensim()
    table = osim.TimeSeriesTable(str(folder / "table.sto"))
    tables = {"TimeSeriesTable": {"labels": list(table.getColumnLabels()), "time": list(table.getIndependentColumn()),
                                  "matrix": table.getMatrix().to_numpy().tolist(),
                                  "inDegrees": table.getTableMetaDataAsString("inDegrees")},
              "Storage": _read_by_storage(osim, folder / "finite.sto")}
    osim.STOFileAdapter.write(tables_written_by_opensim(osim), str(folder / "written_by_opensim.sto"))
    states = {}
    for method, case in json.loads((folder / "cases.json").read_text()).items():
        model = _muscle_model(case["muscles"], case["kind"])
        trajectory = osim.StatesTrajectory.createFromStatesTable(model, osim.TimeSeriesTable(case["states"]), True)
        last = trajectory.get(trajectory.getSize() - 1)
        states[method] = {
            "state_names": [model.getStateVariableNames().get(i) for i in range(model.getNumStateVariables())],
            "frames": trajectory.getSize(),
            "last_state": [model.getStateVariableValue(last, label) for label in read_sto(case["states"])[0]],
        }
    return {"tables": tables, "states": states}


if __name__ == "__main__":
    (Path(sys.argv[1]) / "opensim.json").write_text(json.dumps(_opensim_readback(Path(sys.argv[1]))))
