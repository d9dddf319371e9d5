"""The shipped examples (mrs example), the emg block, results on the frames and mrs import's error lines."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solver import api
from solver.model.plausibility import check_plausibility, rigid_fiber_lengths

from shared_data import SHARED_DATA, load_shared

LEG = api.example("synthetic-leg")
SOLVABLE = [m for m in api.METHODS if m != "parameter-optimization"]  # that one needs a planar_leg block
OPENSIM = SHARED_DATA.parent / "opensim"


def _mrs(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    root = str(Path(__file__).resolve().parents[1])
    path = os.pathsep.join([root, *filter(None, [os.environ.get("PYTHONPATH")])])
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=600,
                          cwd=cwd, env={**os.environ, "PYTHONPATH": path})


def test_the_leg_is_a_plausible_gait_cycle_without_warnings():
    data, _ = api.validate(LEG, "static")
    assert data.dofs == ("hip_flexion_r", "knee_angle_r", "ankle_angle_r") and data.n_muscles >= 9
    assert check_plausibility(data) == []
    fibers = rigid_fiber_lengths(data)
    assert 0.5 < fibers.min() and fibers.max() < 1.5  # near the plateau of the force-length curve
    # r = -dlMT/dq: the lengths are the integrals of the moment arms along the motion
    q = np.array(LEG["joint_angles"])
    dl = np.diff(data.muscle_tendon_lengths, axis=0)
    r_mid = 0.5 * (data.moment_arms[1:] + data.moment_arms[:-1])
    assert np.allclose(dl, -np.einsum("tdm,td->tm", r_mid, np.diff(q, axis=0)), atol=2e-5)
    # hip flexed at heel strike and extended near push-off; knee flexes most in swing
    assert q[0, 0] > 0.4 and q[:, 0].min() < -0.1 and np.argmin(q[:, 1]) > 0.6 * len(q)


@pytest.mark.slow
@pytest.mark.parametrize("method", SOLVABLE)
def test_the_leg_solves_with_every_method_and_near_zero_reserves(method: str):
    result = api.solve(LEG, method, {"mesh_intervals": 100} if method != "static" else {})
    assert result.converged and result.warnings == ()
    assert np.max(np.abs(result.reserve_torques)) < 1e-2  # N*m, against torques of 70 to 150 N*m
    assert np.all(result.activations <= 1.0) and np.max(result.activations) > 0.1


def test_mrs_example_lists_and_writes_the_examples(tmp_path: Path):
    listing = _mrs("example", "--list")
    assert listing.returncode == 0 and all(name in listing.stdout for name in api.EXAMPLES)
    out = tmp_path / "leg.json"
    assert _mrs("example", "synthetic-leg", "-o", str(out)).returncode == 0
    assert json.loads(out.read_text()) == LEG
    unknown = _mrs("example", "nope", "-o", str(out))
    assert unknown.returncode == 2 and unknown.stderr.startswith("error: example: unknown example 'nope'")


def test_at_frames_resamples_the_collocation_grid_at_the_frames():
    result = api.solve(LEG, "tendon-force-implicit", {"mesh_intervals": 40})
    frames = api.at_frames(result, np.array(LEG["time"]))
    assert len(result.time) == 81 and frames.time.tolist() == LEG["time"] and frames.to_dict()["sampled_at"] == "frames"
    grid, forces = result.time, result.tendon_forces
    linear = np.column_stack([np.interp(LEG["time"], grid, forces[:, m]) for m in range(forces.shape[1])])
    assert np.max(np.abs(frames.tendon_forces - linear)) < 0.02 * np.max(forces)
    # every other point of a 100-interval Radau grid is a mesh node, and the nodes are the frames here:
    # the spline passes through them
    fine = api.solve(LEG, "tendon-force-implicit", {"mesh_intervals": 100})
    assert np.allclose(api.at_frames(fine, np.array(LEG["time"])).tendon_forces, fine.tendon_forces[::2],
                       rtol=1e-9, atol=1e-6)
    with pytest.raises(api.ProblemError, match="outside"):
        api.at_frames(result, np.array(LEG["time"]) + 1.0)


def _emg(**changes) -> dict:
    block = {"time": [0.0, 0.5, 1.0], "channels": ["EMG1", "EMG2"], "values": [[0.1, 0.2], [0.3, 0.1], [0.2, 0.2]],
             "muscles": {"EMG1": "soleus_r", "EMG2": "tib_ant_r"}}
    return {**LEG, "emg": {**block, **changes}}


@pytest.mark.parametrize("changes,field,reason", [
    ({"muscles": {"EMG1": "soleus", "EMG2": "tib_ant_r"}}, "emg.muscles.EMG1", "did you mean 'soleus_r'"),
    ({"muscles": {"EMG1": "soleus_r"}}, "emg.muscles.EMG2", "is required"),
    ({"values": [[0.1, 0.2], [0.3], [0.2, 0.2]]}, "emg.values[1]", "length 2"),
    ({"values": [[0.1, 0.2], [0.3, 0.1]]}, "emg.values", "length 3"),
    ({"time": [0.0, 0.5, 0.5]}, "emg.time[2]", "strictly increasing"),
    ({"channels": ["EMG1", "EMG1"]}, "emg.channels", "unique"),
])
def test_emg_block_is_checked(changes: dict, field: str, reason: str):
    with pytest.raises(api.ProblemError) as info:
        api.validate(_emg(**changes), "static")
    assert info.value.field.startswith(field) and reason in info.value.reason


def test_emg_travels_with_the_result_and_comes_from_a_storage_file(tmp_path: Path):
    problem = _emg()
    assert api.solve(problem, "static").to_dict()["emg"] == problem["emg"]
    path = tmp_path / "emg.mot"
    api.write_sto(path, [0.0, 0.5, 1.0], {"SOL": [0.1, 0.3, 0.2], "soleus_r": [0.2, 0.1, 0.0]})
    muscles = [m["name"] for m in LEG["muscles"]]
    assert api.emg_block(path, muscles)["muscles"] == {"soleus_r": "soleus_r"}
    mapped = api.emg_block(path, muscles, api.parse_emg_mapping(["SOL=soleus_r"]))
    assert mapped["channels"] == ["SOL"] and mapped["values"] == [[0.1], [0.3], [0.2]]
    api.validate({**LEG, "emg": mapped}, "static")
    with pytest.raises(api.ProblemError, match="not a column"):
        api.emg_block(path, muscles, {"EMG9": "soleus_r"})


def test_mrs_import_errors_are_one_line_and_exit_2(tmp_path: Path):
    done = _mrs("import", "--model", str(tmp_path / "none.osim"), "--ik", "a.mot", "--id", "b.sto", "-o", "p.json",
                cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.startswith("error: model: ") and len(done.stderr.strip().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.shared_data
@pytest.mark.skipif(importlib.util.find_spec("opensim") is None, reason="needs the opensim extra")
def test_mrs_import_reproduces_the_shared_walking_problem_then_solves(tmp_path: Path):
    if not OPENSIM.is_dir():
        pytest.skip(f"the shared OpenSim files are not at {OPENSIM}")
    reference = load_shared("gait10dof18musc_walk_r.json")
    start, end = reference["gait_events"]["right_heel_strike"]
    base = OPENSIM / "Pipelines/Gait10dof18musc/OutputReference"
    files = ["--model", str(OPENSIM / "Models/Gait10dof18musc/subject01.osim"),
             "--ik", str(base / "IK/subject01_walk_IK.mot"), "--id", str(base / "ID/Results/subject01_walk_ID.sto")]
    emg = tmp_path / "emg.mot"
    api.write_sto(emg, [start, end], {"SOL": [0.1, 0.2], "TA": [0.3, 0.1], "GAS": [0.2, 0.2]})
    us = tmp_path / "us.sto"
    api.write_sto(us, [start, end], {"soleus_r": [41.0, 43.5]})
    out = tmp_path / "walk.json"
    done = _mrs("import", *files, "--side", "r", "--start", str(start), "--end", str(end), "--emg", str(emg),
                "--emg-map", "SOL=soleus_r", "TA=tib_ant_r", "GAS=gastroc_r+vasti_r", "--us", str(us),
                "--us-unit", "mm", "-o", str(out))
    assert done.returncode == 0, done.stderr
    problem = json.loads(out.read_text())
    assert problem["dofs"] == reference["dofs"] and len(problem["time"]) == len(reference["time"])
    assert np.allclose(problem["moment_arms"], reference["moment_arms"], rtol=1e-6, atol=1e-9)
    assert problem["emg"]["muscles"] == {"SOL": "soleus_r", "TA": "tib_ant_r", "GAS": ["gastroc_r", "vasti_r"]}
    assert problem["ultrasound"]["muscles"] == ["soleus_r"]
    assert np.allclose(problem["ultrasound"]["fiber_lengths"], [[0.041], [0.0435]])
    sto = tmp_path / "sto"
    solved = _mrs("solve", str(out), "--method", "static", "--sto-dir", str(sto), "-o", str(tmp_path / "r.json"))
    assert solved.returncode == 0, solved.stderr
    assert api.read_sto(sto / "activations.sto")[0] == [m["name"] for m in problem["muscles"]]
    wrong = _mrs("import", *files, "--dofs", "knee_angel_r", "-o", str(out))
    assert wrong.returncode == 2 and wrong.stderr.startswith("error: dofs: ") and "knee_angle_r" in wrong.stderr
    bad_map = _mrs("import", *files, "--emg", str(emg), "--emg-map", "SOL=soleus", "-o", str(out))
    assert bad_map.returncode == 2 and bad_map.stderr.startswith("error: emg.muscles.SOL: ")
