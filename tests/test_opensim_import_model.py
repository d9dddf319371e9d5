"""The OpenSim importer on a small model built in code: thigh and shank on pin joints, a foot on a slider.

Every expected number comes from the model's construction: path lengths are distances between the two
path points (closed form), moment arms are -dL/dq of those (analytic, and by central differences of
imported lengths), the torques are what the ID file holds, and the muscle choice is the 1e-4 m rule.
OpenSim never loads in the test process (it cannot share one with casadi): the models are built by
this file run as a script (``python test_opensim_import_model.py DIR``) and the importer isolates itself.
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from solver.io import opensim as oi
from solver.io.sto import write_sto
from solver.model.problem import ProblemError

needs_opensim = pytest.mark.skipif(importlib.util.find_spec("opensim") is None,
                                   reason="OpenSim's Python package is not installed (pip install '.[opensim]')")

THIGH_LENGTH = 0.4  # knee center in the thigh frame: (0, -0.4, 0)
#: Muscles: (name, kind, (origin body, point), (insertion body, point), Fmax, lopt, lts, alpha0, vmax).
MUSCLES = [
    ("uni_hip", "DeGrooteFregly2016Muscle", ("ground", (0.05, 0.10, 0.0)), ("thigh", (0.04, -0.15, 0.0)),
     900.0, 0.11, 0.21, 0.05, 10.0),
    ("uni_knee", "Millard2012EquilibriumMuscle", ("thigh", (-0.03, -0.20, 0.01)), ("shank", (-0.03, -0.05, 0.01)),
     1200.0, 0.09, 0.15, 0.10, 12.0),
    ("bi", "DeGrooteFregly2016Muscle", ("ground", (-0.06, 0.05, 0.0)), ("shank", (-0.04, -0.10, 0.0)),
     700.0, 0.12, 0.35, 0.0, 8.0),
    # |r| about the hip <= |insertion| = 7.1e-5 m at any angle: below the 1e-4 m selection threshold.
    ("tiny", "DeGrooteFregly2016Muscle", ("ground", (0.0, 0.30, 0.0)), ("thigh", (5e-5, -5e-5, 0.0)),
     100.0, 0.10, 0.10, 0.0, 10.0),
    # |r| about the hip ~ 1.5e-4 cos(q) m: above the threshold for |q| < 0.8 rad.
    ("small", "DeGrooteFregly2016Muscle", ("ground", (0.0, 0.30, 0.0)), ("thigh", (1.5e-4, 0.0, 0.0)),
     100.0, 0.10, 0.10, 0.0, 10.0),
]
COORDINATES = ("hip_q", "knee_q", "slide_x")
DEFAULTS = {"hip_q": 0.1, "knee_q": -0.2, "slide_x": 0.03}


def rotation(angle: float) -> np.ndarray:
    """The planar rotation about +z of a pin joint."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def in_ground(body: str, point: tuple[float, ...], hip: float, knee: float) -> np.ndarray:
    """A body-fixed point in the ground frame (the slider's foot carries no muscle)."""
    p = np.array(point)
    if body == "ground":
        return p
    if body == "thigh":
        return rotation(hip) @ p
    return rotation(hip) @ (np.array([0.0, -THIGH_LENGTH, 0.0]) + rotation(knee) @ p)


def hand_length(muscle: tuple, hip: float, knee: float) -> float:
    """The straight path length between the muscle's two points, in closed form."""
    (_, _, (b0, p0), (b1, p1), *_rest) = muscle
    return float(np.linalg.norm(in_ground(b1, p1, hip, knee) - in_ground(b0, p0, hip, knee)))


def hand_moment_arms(muscle: tuple, hip: float, knee: float) -> np.ndarray:
    """r = -dL/dq for (hip, knee, slide) from d|B - A|/dq = (B - A).dB/dq / L with dR/dq = R S."""
    (_, _, (b0, p0), (b1, p1), *_rest) = muscle
    skew = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    a, b = in_ground(b0, p0, hip, knee), in_ground(b1, p1, hip, knee)
    unit = (b - a) / np.linalg.norm(b - a)

    def velocity(body: str, point: tuple[float, ...], coordinate: str) -> np.ndarray:
        if body == "ground" or (body == "thigh" and coordinate == "knee"):
            return np.zeros(3)
        if coordinate == "hip":
            return rotation(hip) @ skew @ (in_ground(body, point, 0.0, knee))
        return rotation(hip) @ rotation(knee) @ skew @ np.array(point)

    return np.array([-unit @ (velocity(b1, p1, c) - velocity(b0, p0, c)) for c in ("hip", "knee")] + [0.0])


def build_model(path: Path, *, knee_locked: bool = False, hip_clamped: bool = False) -> Path:
    """Write the three-joint, five-muscle model as an .osim file (in a process without casadi)."""
    osim = oi.load_opensim()
    model = osim.Model()
    model.setName("two_segment_leg")
    bodies = {"ground": model.getGround()}
    for name, mass in (("thigh", 6.0), ("shank", 3.0), ("foot", 1.0)):
        bodies[name] = osim.Body(name, mass, osim.Vec3(0, -0.2, 0), osim.Inertia(0.05, 0.01, 0.05))
        model.addBody(bodies[name])
    zero = osim.Vec3(0)
    joints = [osim.PinJoint("hip", bodies["ground"], zero, zero, bodies["thigh"], zero, zero),
              osim.PinJoint("knee", bodies["thigh"], osim.Vec3(0, -THIGH_LENGTH, 0), zero, bodies["shank"], zero, zero),
              osim.SliderJoint("slide", bodies["shank"], osim.Vec3(0, -0.4, 0), zero, bodies["foot"], zero, zero)]
    for joint, name in zip(joints, COORDINATES):
        coordinate = joint.updCoordinate()
        coordinate.setName(name)
        coordinate.setDefaultValue(DEFAULTS[name])
        model.addJoint(joint)
    hip = joints[0].updCoordinate()
    hip.setRangeMin(-1.0)
    hip.setRangeMax(1.0)
    hip.setDefaultClamped(hip_clamped)
    joints[1].updCoordinate().setDefaultLocked(knee_locked)
    for name, kind, (b0, p0), (b1, p1), fmax, lopt, lts, alpha, vmax in MUSCLES:
        muscle = getattr(osim, kind)()
        muscle.setName(name)
        muscle.set_max_isometric_force(fmax)
        muscle.set_optimal_fiber_length(lopt)
        muscle.set_tendon_slack_length(lts)
        muscle.set_pennation_angle_at_optimal(alpha)
        muscle.set_max_contraction_velocity(vmax)
        muscle.addNewPathPoint(f"{name}_origin", bodies[b0], osim.Vec3(*p0))
        muscle.addNewPathPoint(f"{name}_insertion", bodies[b1], osim.Vec3(*p1))
        model.addForce(muscle)
    model.finalizeConnections()
    model.printToXML(str(path))
    return path


def trajectory(n: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """IK times (60 Hz) and coordinate values [n, 3] in rad and m."""
    time = np.arange(n) / 60.0
    phase = 2 * math.pi * time / time[-1]
    q = np.column_stack([0.6 * np.sin(phase), -0.7 + 0.5 * np.cos(phase), 0.02 * np.sin(phase)])
    return time, q


def ik_columns(q: np.ndarray, coordinates: tuple[str, ...] = COORDINATES) -> dict[str, np.ndarray]:
    """IK columns in degrees (rotations) and m, plus a marker column that is not a coordinate."""
    columns = {name: np.degrees(q[:, i]) if name != "slide_x" else q[:, i]
               for i, name in enumerate(COORDINATES) if name in coordinates}
    columns["RKNE_tx"] = np.linspace(0.1, 0.2, len(q))
    return columns


def write_ik(path: Path, time: np.ndarray, columns: dict[str, np.ndarray], *, header_in_degrees: bool = True) -> Path:
    """An IK .mot: the standard header with inDegrees=yes, or an old SIMM-style header with none."""
    if header_in_degrees:
        write_sto(path, time, columns, name="Coordinates", in_degrees=True)
        return path
    labels = ["time", *columns]
    lines = ["leg trial", f"nRows={len(time)}", f"nColumns={len(labels)}", "", "# SIMM Motion File Header:",
             "name leg trial", f"datacolumns {len(labels)}", f"datarows {len(time)}", "otherdata 1",
             f"range {time[0]:f} {time[-1]:f}", "endheader", "\t".join(labels)]
    lines += ["\t".join(f"{v:.17g}" for v in [t, *(c[k] for c in columns.values())]) for k, t in enumerate(time)]
    path.write_text("\n".join(lines) + "\n")
    return path


def id_torque(time: np.ndarray) -> dict[str, np.ndarray]:
    """ID columns: linear in time for the hip (exact under linear interpolation), quadratic for the knee."""
    return {"hip_q_moment": 3.0 - 20.0 * time, "knee_q_moment": 50.0 * time**2, "slide_x_force": 7.0 + time}


def write_id(path: Path, time: np.ndarray, drop: tuple[str, ...] = ()) -> Path:
    """An ID .sto sampled at other times than the IK (OpenSim's own layout)."""
    write_sto(path, time, {k: v for k, v in id_torque(time).items() if k not in drop},
              name="Inverse Dynamics Generalized Forces")
    return path


#: The model variants built once per module: file name -> build_model options.
VARIANTS = {"leg.osim": {}, "locked.osim": {"knee_locked": True}, "clamped.osim": {"hip_clamped": True}}


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The model variants, built by this file run in a fresh interpreter."""
    folder = tmp_path_factory.mktemp("models")
    done = oi.run_fresh_python([__file__, str(folder)], timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    return {name: folder / name for name in VARIANTS}


@pytest.fixture
def files(tmp_path: Path, models: dict[str, Path]) -> dict[str, Path]:
    """The model, an IK with inDegrees=yes, one with a SIMM header, and an ID file covering 0-0.2 s."""
    time, q = trajectory()
    return {
        **models,
        "model": models["leg.osim"],
        "ik": write_ik(tmp_path / "leg_ik.mot", time, ik_columns(q)),
        "ik_simm": write_ik(tmp_path / "leg_simm.mot", time, ik_columns(q), header_in_degrees=False),
        "id": write_id(tmp_path / "leg_id.sto", np.linspace(-0.01, 0.2, 22)),
    }


def imported(files: dict[str, Path], ik: str = "ik", **options) -> dict:
    """The problem imported from the plain model, one of the IK files and the ID file."""
    return oi.import_problem(files["model"], files[ik], files["id"], **options)


def muscle_tuple(name: str) -> tuple:
    """One muscle's definition in MUSCLES by name."""
    return next(m for m in MUSCLES if m[0] == name)


@needs_opensim
@pytest.mark.parametrize("ik", ["ik", "ik_simm"])
def test_lengths_and_moment_arms_match_the_hand_geometry(files, ik):
    problem = imported(files, ik, dofs=["hip_q", "knee_q", "slide_x"], muscles=[m[0] for m in MUSCLES])
    time, q = trajectory()
    np.testing.assert_allclose(problem["time"], time, atol=1e-12, rtol=0)  # .sto times have 12 digits
    np.testing.assert_allclose(problem["joint_angles"], q, atol=1e-12)
    lengths, arms = np.array(problem["muscle_tendon_lengths"]), np.array(problem["moment_arms"])
    for m, muscle in enumerate(MUSCLES):
        expected_l = [hand_length(muscle, hip, knee) for hip, knee, _ in q]
        expected_r = np.array([hand_moment_arms(muscle, hip, knee) for hip, knee, _ in q])
        np.testing.assert_allclose(lengths[:, m], expected_l, atol=1e-12, err_msg=muscle[0])
        np.testing.assert_allclose(arms[:, :, m], expected_r, atol=1e-12, err_msg=muscle[0])
    crossed = np.any(arms != 0, axis=0)
    assert crossed.tolist() == [[True, False, True, True, True], [False, True, True, False, False],
                                [False, False, False, False, False]]  # exactly 0 where not crossed
    simm_warning = any("no inDegrees header line" in w for w in problem["metadata"]["import_warnings"])
    assert simm_warning == (ik == "ik_simm")


@needs_opensim
def test_moment_arms_are_minus_central_differences_of_imported_lengths(files, tmp_path):
    _, q = trajectory(4)
    step = 1e-5
    rows = [base + sign * step * np.eye(3)[j] for base in q for j in range(2) for sign in (-1, 1)]
    poses = np.vstack([q, rows])
    ik = write_ik(tmp_path / "fd.mot", np.arange(len(poses)) / 1000.0, ik_columns(poses))
    problem = oi.import_problem(files["model"], ik, files["id"], dofs=["hip_q", "knee_q"], muscles=["uni_hip", "bi"])
    lengths, arms = np.array(problem["muscle_tendon_lengths"]), np.array(problem["moment_arms"])
    pairs = lengths[4:].reshape(4, 2, 2, -1)  # base, dof, (minus, plus), muscle
    minus_dl_dq = -(pairs[:, :, 1] - pairs[:, :, 0]) / (2 * step)
    np.testing.assert_allclose(arms[:4], minus_dl_dq, atol=1e-8)


@needs_opensim
def test_muscle_parameters_come_from_the_model(files):
    problem = imported(files, dofs=["hip_q"], muscles=["bi", "uni_knee"])
    for got in problem["muscles"]:
        _, _, _, _, fmax, lopt, lts, alpha, vmax = muscle_tuple(got["name"])
        assert got == {"name": got["name"], "max_isometric_force": fmax, "optimal_fiber_length": lopt,
                       "tendon_slack_length": lts, "pennation_angle_at_optimal": alpha,
                       "max_contraction_velocity": vmax}
    assert [m["name"] for m in problem["muscles"]] == ["bi", "uni_knee"]  # the order given


@needs_opensim
def test_torques_are_the_id_interpolated_linearly_to_the_ik_times(files):
    problem = imported(files, dofs=["hip_q", "knee_q", "slide_x"], muscles=["uni_hip"])
    time = np.array(problem["time"])
    torques = np.array(problem["joint_torques"])
    np.testing.assert_allclose(torques[:, 0], 3.0 - 20.0 * time, atol=1e-12)  # linear: exact
    np.testing.assert_allclose(torques[:, 2], 7.0 + time, atol=1e-12)  # the translational dof's _force
    id_time = np.linspace(-0.01, 0.2, 22)
    upper = np.searchsorted(id_time, time)
    weight = (time - id_time[upper - 1]) / (id_time[upper] - id_time[upper - 1])
    chord = 50.0 * ((1 - weight) * id_time[upper - 1] ** 2 + weight * id_time[upper] ** 2)
    np.testing.assert_allclose(torques[:, 1], chord, atol=1e-12)  # the chord, not the parabola 50 t^2
    assert np.max(np.abs(torques[:, 1] - 50.0 * time**2)) > 1e-4


@needs_opensim
def test_frames_are_restricted_to_the_overlap_and_the_window(files, tmp_path):
    time, _ = trajectory()
    late_id = write_id(tmp_path / "late_id.sto", np.linspace(0.05, 0.3, 26))
    problem = oi.import_problem(files["model"], files["ik"], late_id, dofs=["hip_q"])
    np.testing.assert_allclose(problem["time"], time[time >= 0.05 - 1e-12])
    windowed = imported(files, dofs=["hip_q"], start=time[2] - 1e-7, end=time[8] + 1e-7)
    np.testing.assert_allclose(windowed["time"], time[2:9])


@needs_opensim
def test_default_muscles_are_those_above_the_moment_arm_threshold(files):
    _, q = trajectory()
    hip_max = {m[0]: max(abs(hand_moment_arms(m, hip, knee)[0]) for hip, knee, _ in q) for m in MUSCLES}
    assert hip_max["tiny"] < oi.MOMENT_ARM_THRESHOLD < hip_max["small"]  # the rule is tested on both sides
    hip = imported(files, dofs=["hip_q"])
    assert [m["name"] for m in hip["muscles"]] == [n for n in hip_max if hip_max[n] > oi.MOMENT_ARM_THRESHOLD]
    assert [m["name"] for m in hip["muscles"]] == ["uni_hip", "bi", "small"]
    knee = imported(files, dofs=["knee_q"])
    assert [m["name"] for m in knee["muscles"]] == ["uni_knee", "bi"]


@needs_opensim
def test_missing_locked_and_clamped_coordinates(files, tmp_path):
    time, q = trajectory()
    no_slider = write_ik(tmp_path / "no_slider.mot", time, ik_columns(q, ("hip_q", "knee_q")))
    problem = oi.import_problem(files["model"], no_slider, files["id"], dofs=["hip_q"])
    assert any("'slide_x' is not in" in w and "default value 0.03" in w for w in problem["metadata"]["import_warnings"])

    problem = oi.import_problem(files["locked.osim"], files["ik"], files["id"], dofs=["hip_q", "knee_q"],
                                muscles=["bi"])
    expected = [hand_length(muscle_tuple("bi"), hip, DEFAULTS["knee_q"]) for hip, _, _ in q]
    np.testing.assert_allclose(np.array(problem["muscle_tendon_lengths"])[:, 0], expected, atol=1e-12)
    assert any("'knee_q' is locked" in w for w in problem["metadata"]["import_warnings"])

    wide = q * np.array([2.0, 1.0, 1.0])  # the hip reaches 1.2 rad, past its range of [-1, 1]
    wide_ik = write_ik(tmp_path / "wide.mot", time, ik_columns(wide))
    problem = oi.import_problem(files["clamped.osim"], wide_ik, files["id"], dofs=["hip_q"], muscles=["uni_hip"])
    np.testing.assert_allclose(np.array(problem["joint_angles"])[:, 0], np.clip(wide[:, 0], -1.0, 1.0), atol=1e-12)
    assert any("'hip_q' is clamped" in w for w in problem["metadata"]["import_warnings"])
    unclamped = oi.import_problem(files["model"], wide_ik, files["id"], dofs=["hip_q"], muscles=["uni_hip"])
    np.testing.assert_allclose(np.array(unclamped["joint_angles"])[:, 0], wide[:, 0], atol=1e-12)


@needs_opensim
@pytest.mark.parametrize("options, field, words", [
    ({"dofs": ["hip_q", "ankle_q"]}, "dofs", ["'ankle_q'", "leg.osim"]),
    ({"side": "r"}, "dofs", ["'hip_flexion_r'", "leg.osim"]),
    ({"side": "up"}, "side", ["'up'"]),
    ({"dofs": ["hip_q"], "side": "r"}, "side", ["not both"]),
    ({}, "dofs", ["by name"]),
    ({"dofs": ["hip_q"], "muscles": ["bi", "glut_max"]}, "muscles", ["'glut_max'", "leg.osim"]),
    ({"dofs": ["hip_q"], "start": -0.5}, "start", ["outside the data", "leg_ik.mot", "leg_id.sto"]),
    ({"dofs": ["hip_q"], "end": 5.0}, "end", ["outside the data"]),
    ({"dofs": ["hip_q"], "start": 0.1, "end": 0.05}, "end", ["after start"]),
    ({"dofs": ["slide_x"]}, "muscles", ["no muscle", "0.0001 m"]),
    ({"dofs": "hip_q", "start": "soon"}, "start", ["'soon'"]),
])
def test_bad_choices_name_the_input(files, options, field, words):
    with pytest.raises(ProblemError) as error:
        imported(files, **options)
    assert error.value.field == field
    for word in words:
        assert word in str(error.value)


@needs_opensim
def test_a_dof_missing_from_the_id_file_names_the_file_and_column(files, tmp_path):
    id_file = write_id(tmp_path / "no_knee.sto", np.linspace(-0.01, 0.2, 22), drop=("knee_q_moment",))
    with pytest.raises(ProblemError) as error:
        oi.import_problem(files["model"], files["ik"], id_file, dofs=["hip_q", "knee_q"])
    assert error.value.field == "id"
    assert "no_knee.sto" in str(error.value) and "'knee_q_moment'" in str(error.value)


@needs_opensim
def test_a_dof_missing_from_the_ik_file_is_named(files, tmp_path):
    time, q = trajectory()
    hip_only = write_ik(tmp_path / "hip_only.mot", time, ik_columns(q, ("hip_q",)))
    with pytest.raises(ProblemError, match="hip_only.mot has no column for the chosen dof 'knee_q'") as error:
        oi.import_problem(files["model"], hip_only, files["id"], dofs=["knee_q"])
    assert error.value.field == "ik"


@needs_opensim
@pytest.mark.parametrize("role, content, words", [
    ("model", None, "nowhere.osim: no such file"),
    ("model", "not xml\n", "bad.osim: OpenSim cannot load the model"),
    ("ik", "Coordinates\nno header end\n", "bad.mot: has no 'endheader' line"),  # OpenSim would loop forever
    ("id", "Inverse Dynamics\nendheader\ntime\thip_q_moment\n0.1\t1\n0.0\t2\n", "bad.sto: OpenSim cannot read it"),
])
def test_missing_and_unreadable_files_are_named(files, tmp_path, role, content, words):
    name = {"model": "nowhere.osim" if content is None else "bad.osim", "ik": "bad.mot", "id": "bad.sto"}[role]
    if content is not None:
        (tmp_path / name).write_text(content)
    paths = {**{k: files[k] for k in ("model", "ik", "id")}, role: tmp_path / name}
    with pytest.raises(ProblemError, match=words) as error:
        oi.import_problem(paths["model"], paths["ik"], paths["id"], dofs=["hip_q"])
    assert error.value.field == role


@needs_opensim
def test_the_import_leaves_no_opensim_log_behind(files, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the fresh interpreter works in this directory
    imported(files, dofs=["knee_q"])  # loading the Millard muscle logs at info level (as building it did)
    assert not (tmp_path / "opensim.log").exists()


@needs_opensim
def test_the_isolated_import_is_bounded_in_time(files):
    with pytest.raises(TimeoutError, match="within 0.01 s"):
        oi.import_problem(files["model"], files["ik"], files["id"], dofs=["hip_q"], timeout=0.01)


def test_without_opensim_the_error_says_how_to_install_it(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "opensim", None)  # makes `import opensim` raise ImportError
    with pytest.raises(oi.OpenSimUnavailableError, match=r"pip install '\.\[opensim\]'") as error:
        oi.import_problem(tmp_path / "m.osim", tmp_path / "ik.mot", tmp_path / "id.sto", side="r", isolate=False)
    assert isinstance(error.value, ImportError)


@needs_opensim
def test_in_a_process_with_casadi_only_the_isolated_import_works(files):
    script = ("import json, sys, casadi\n"
              "from solver.io import opensim as oi\n"
              "model, ik, id_file = sys.argv[1:4]\n"
              "problem = oi.import_problem(model, ik, id_file, dofs=['knee_q'])\n"
              "try:\n"
              "    oi.import_problem(model, ik, id_file, dofs=['knee_q'], isolate=False)\n"
              "except oi.OpenSimUnavailableError as exc:\n"
              "    print(json.dumps({'muscles': [m['name'] for m in problem['muscles']], 'error': str(exc)}))\n")
    done = oi.run_fresh_python(["-c", script, str(files["model"]), str(files["ik"]), str(files["id"])], timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    outcome = json.loads(done.stdout.splitlines()[-1])
    assert outcome["muscles"] == ["uni_knee", "bi"]
    assert "isolate=True" in outcome["error"] and "casadi" in outcome["error"]


if __name__ == "__main__":  # build the model variants into a folder (OpenSim loads only here)
    for model_name, options in VARIANTS.items():
        build_model(Path(sys.argv[1]) / model_name, **options)
