"""Joint reaction loads of a solution: OpenSim's JointReaction analysis with the result's muscle forces.

The forces file holds each muscle's tendon force and, for every coordinate of the model, a
``reserve_<coordinate>`` CoordinateActuator carrying what the muscles leave of the inverse-dynamics
generalized force, ID_j - sum_m r_mj F_m (OpenSim's moment arms at the IK pose): about the problem's
dofs that is the result's reserve torque (torque balance), about the others (pelvis, lumbar, hip
adduction ...) the residual that keeps the model on its IK trajectory, as Static Optimization's residual
and reserve actuators do. The AnalyzeTool then runs JointReaction on the IK coordinates (low-pass 6 Hz,
OpenSim's usual choice for ID) with the external loads, and reports each joint's load on its child
body expressed in the child frame. OpenSim runs in a fresh interpreter (see :mod:`solver.io.opensim`).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..model.problem import ProblemError
from .opensim import DEFAULT_TIMEOUT, _has_constraints, answer, load_opensim, read_table, run_isolated
from .sto import write_sto

MODULE = "solver.io.opensim_joint_loads"
#: Low-pass cutoff (Hz) of the IK coordinates in the AnalyzeTool.
COORDINATE_CUTOFF = 6.0
COMPONENTS = ("fx", "fy", "fz", "mx", "my", "mz")


def _coordinates_file(osim: Any, model: Any, ik_path: str, folder: Path) -> str:
    """The IK as a .sto in model units (radians, inDegrees=no), so that no header convention is guessed."""
    ik = read_table(osim, ik_path, "ik")
    coordinates = model.getCoordinateSet()
    labels, columns = [], []
    for i in range(coordinates.getSize()):
        coordinate = coordinates.get(i)
        if coordinate.getName() not in ik.labels:
            continue
        values = ik.column(coordinate.getName())
        if coordinate.getMotionType() == osim.Coordinate.Rotational and ik.in_degrees is not False:
            values = np.deg2rad(values)
        labels.append(coordinate.getName())
        columns.append(values)
    path = folder / "coordinates.sto"
    write_sto(path, ik.time, (labels, np.column_stack(columns)), name="coordinates")
    return str(path)


def _residuals(osim: Any, model: Any, state: Any, request: Mapping[str, Any]) -> tuple[list[str], np.ndarray]:
    """Per model coordinate with an ID column: ID_j - (muscles' generalized force)_j at the result's times [T, J].

    The muscles' generalized forces are the difference of two inverse-dynamics solves at zero acceleration,
    with the muscles' actuation overridden to their forces and to zero (gravity and velocity terms cancel).
    """
    id_table = read_table(osim, request["id"], "id")
    ik = read_table(osim, request["ik"], "ik")
    time = np.asarray(request["time"], dtype=float)
    forces = np.asarray(request["muscle_forces"], dtype=float)
    muscle_set = model.getMuscles()
    every = [muscle_set.get(i) for i in range(muscle_set.getSize())]
    ours = [muscle_set.get(name) for name in request["muscles"]]
    for muscle in every:
        muscle.overrideActuation(state, True)
    coordinate_set = model.getCoordinateSet()
    tree = [coordinate_set.get(i) for i in range(coordinate_set.getSize())]
    zero = osim.Vector(state.getNU(), 0.0)
    names, torques, columns = [], [], []
    for c in tree:
        label = next((c.getName() + s for s in ("_moment", "_force") if c.getName() + s in id_table.labels), None)
        if label is not None:
            names.append(c.getName())
            torques.append(np.interp(time, id_table.time, id_table.column(label)))
            columns.append(_speed_index(state, c, zero))
    solver = osim.InverseDynamicsSolver(model)
    constrained = _has_constraints(model, state)
    generalized = np.zeros((time.size, len(names)))
    for k, t in enumerate(time):
        for c in tree:
            if c.getName() in ik.labels and not c.getLocked(state):
                value = float(np.interp(t, ik.time, ik.column(c.getName())))
                rotational = c.getMotionType() == osim.Coordinate.Rotational and ik.in_degrees is not False
                c.setValue(state, float(np.deg2rad(value)) if rotational else value, False)
        if constrained:
            model.assemble(state)
        state.setU(zero)
        for muscle in every:
            muscle.setOverrideActuation(state, 0.0)
        without = solver.solve(state, zero).to_numpy()
        for i, muscle in enumerate(ours):
            muscle.setOverrideActuation(state, float(forces[k, i]))
        applied = without - solver.solve(state, zero).to_numpy()
        generalized[k] = applied[columns]
    return names, np.column_stack(torques) - generalized


def _speed_index(state: Any, coordinate: Any, zero: Any) -> int:
    """The index of a coordinate's speed in the state's u (the order of the inverse-dynamics solution)."""
    state.setU(zero)
    coordinate.setSpeedValue(state, 1.0)
    index = int(np.argmax(np.abs(state.getU().to_numpy())))
    state.setU(zero)
    return index


def _loads_here(request: Mapping[str, Any]) -> dict[str, Any]:
    """JointReaction in this process (OpenSim loaded here)."""
    osim = load_opensim()
    with tempfile.TemporaryDirectory(prefix="mrs-joint-loads-") as name:
        folder = Path(name)
        model = osim.Model(request["model"])
        model.initSystem()
        joints = [str(j) for j in request["joints"]]
        known = [model.getJointSet().get(i).getName() for i in range(model.getJointSet().getSize())]
        for joint in joints:
            if joint not in known:
                raise ProblemError("options.joint_loads", f"{joint!r} is not a joint of {Path(request['model']).name}"
                                                          f"; its joints: {', '.join(known)}")
        state = model.initSystem()
        names, residuals = _residuals(osim, model, state, request)
        for coordinate in names:
            actuator = osim.CoordinateActuator(coordinate)
            actuator.setName(f"reserve_{coordinate}")
            actuator.setOptimalForce(1.0)
            actuator.setMinControl(-1e9)
            actuator.setMaxControl(1e9)
            model.addForce(actuator)
        model.finalizeConnections()
        model_path = folder / "model.osim"
        model.printToXML(str(model_path))
        time = np.asarray(request["time"], dtype=float)
        forces_path = folder / "forces.sto"
        write_sto(forces_path, time, _forces_table(model, request, names, residuals), name="forces")
        loads = osim.ExternalLoads(request["external_loads"], True)
        loads.setDataFileName(str(Path(request["grf"]).resolve()))
        loads_path = folder / "external_loads.xml"
        loads.printToXML(str(loads_path))
        reaction = osim.JointReaction()
        reaction.setName("JointReaction")
        reaction.setForcesFileName(str(forces_path))
        reaction.setJointNames(_strings(osim, joints))
        reaction.setOnBody(_strings(osim, ["child"]))
        reaction.setInFrame(_strings(osim, ["child"]))
        tool = osim.AnalyzeTool()
        tool.setName("loads")
        tool.setModelFilename(str(model_path))
        tool.setCoordinatesFileName(_coordinates_file(osim, model, request["ik"], folder))
        tool.setLowpassCutoffFrequency(COORDINATE_CUTOFF)
        tool.setInitialTime(float(time[0]))
        tool.setFinalTime(float(time[-1]))
        tool.setExternalLoadsFileName(str(loads_path))
        tool.setResultsDir(str(folder / "results"))
        tool.getAnalysisSet().cloneAndAppend(reaction)
        setup = folder / "analyze.xml"
        tool.printToXML(str(setup))
        osim.AnalyzeTool(str(setup)).run()
        table = read_table(osim, folder / "results" / "loads_JointReaction_ReactionLoads.sto", "joint_loads")
    mass = float(sum(model.getBodySet().get(i).getMass() for i in range(model.getBodySet().getSize())))
    gravity = model.getGravity()
    weight = mass * float(np.sqrt(sum(gravity.get(i) ** 2 for i in range(3))))
    return {"time": table.time.tolist(), "body_weight": weight, "body_mass": mass,
            "computed_with": f"OpenSim {osim.__version__} JointReaction",
            "joints": {joint: _joint_columns(table, joint) for joint in joints}}


def _forces_table(model: Any, request: Mapping[str, Any], reserves: Sequence[str], residuals: np.ndarray
                  ) -> tuple[list[str], np.ndarray]:
    """Every actuator of the model in its order (JointReaction reads the file by position, and ignores one
    that lacks an actuator): the result's muscles their tendon forces, the reserves their residuals, others 0."""
    values = dict(zip(request["muscles"], np.asarray(request["muscle_forces"], dtype=float).T))
    values.update(zip((f"reserve_{c}" for c in reserves), residuals.T))
    actuators = model.getActuators()
    labels = [actuators.get(i).getName() for i in range(actuators.getSize())]
    zero = np.zeros(len(request["time"]))
    return labels, np.column_stack([values.get(label, zero) for label in labels])


def _strings(osim: Any, values: Sequence[str]) -> Any:
    array = osim.ArrayStr()
    for value in values:
        array.append(value)
    return array


def _joint_columns(table: Any, joint: str) -> dict[str, list[list[float]]]:
    """A joint's force and moment columns (``<joint>_on_<body>_in_<frame>_fx`` ...) as [points][3] lists."""
    prefix = next(label for label in table.labels if label.startswith(f"{joint}_on_") and label.endswith("_fx"))
    stem = prefix[:-3]
    values = {c: table.column(f"{stem}_{c}") for c in COMPONENTS}
    return {"force": np.column_stack([values[c] for c in COMPONENTS[:3]]).tolist(),
            "moment": np.column_stack([values[c] for c in COMPONENTS[3:]]).tolist(), "label": stem}


def joint_loads_block(outcome: Mapping[str, Any]) -> dict[str, Any]:
    """The result's ``joint_loads`` block from OpenSim's outcome: forces in body weights, peaks."""
    weight = float(outcome["body_weight"])
    time = np.asarray(outcome["time"], dtype=float)
    joints = {}
    for joint, values in outcome["joints"].items():
        force = np.asarray(values["force"], dtype=float)
        magnitude = np.linalg.norm(force, axis=1) / weight
        peak = int(np.argmax(magnitude)) if magnitude.size else None
        joints[joint] = {"force": force.tolist(), "moment": values["moment"], "force_bw": (force / weight).tolist(),
                         "force_magnitude_bw": magnitude.tolist(), "label": values.get("label", ""),
                         "peak_force_bw": None if peak is None else float(magnitude[peak]),
                         "peak_time": None if peak is None else float(time[peak])}
    return {"time": time.tolist(), "frame": "child", "on": "child", "body_weight": weight,
            "body_mass": outcome.get("body_mass"), "unit": "N", "moment_unit": "N*m", "joints": joints,
            "computed_with": outcome.get("computed_with", "")}


def joint_loads(files: Mapping[str, str], result: Any, joints: Sequence[str],
                timeout: float | None = DEFAULT_TIMEOUT) -> dict[str, Any]:
    """The ``joint_loads`` block of a result (at its points) from the OpenSim files it was imported from
    (``model``, ``ik``, ``id``, ``grf``, ``external_loads``), in a fresh interpreter."""
    for role in ("model", "ik", "id", "grf", "external_loads"):
        if not files.get(role) or not Path(files[role]).is_file():
            raise ProblemError("options.joint_loads", f"needs the OpenSim {role} file of the import "
                                                      f"({files.get(role) or 'not given'} is not a file)")
    request = {**{role: str(files[role]) for role in ("model", "ik", "id", "grf", "external_loads")},
               "joints": list(joints), "time": result.time.tolist(), "muscles": list(result.muscles),
               "muscle_forces": np.nan_to_num(np.asarray(result.tendon_forces, dtype=float)).tolist()}
    return joint_loads_block(run_isolated(MODULE, request, timeout, "OpenSim's JointReaction")["value"])


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(f"usage: python -m {MODULE} REQUEST.json OUTCOME.json (joint_loads' fresh interpreter)")
    sys.exit(answer(_loads_here, sys.argv[1], sys.argv[2]))
