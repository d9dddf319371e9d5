"""An import job's first step in the worker: its uploaded OpenSim files become the job's problem.

OpenSim runs in a fresh interpreter (``api.import_opensim`` isolates itself, as OpenSim and casadi
cannot share a process); the files live in a temporary folder, under their uploaded names, only for
the import, and the importer's messages name them without that folder.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any, Mapping

from solver import api

#: The roles of the uploaded files and the name each gets when the client sent none.
DEFAULT_NAMES = {"model": "model.osim", "ik": "ik.mot", "id": "id.sto", "emg": "emg.mot", "ultrasound": "us.sto",
                 "grf": "grf.mot", "external_loads": "external_loads.xml"}
#: The form fields of the importer's fields that are named as the CLI's flags (``mrs import --us``).
FORM_FIELDS = {"us": "ultrasound"}
#: The uploads OpenSim's JointReaction needs again after the solve (option joint_loads).
JOINT_LOAD_ROLES = ("model", "ik", "id", "grf", "external_loads")


def _write(folder: Path, role: str, name: str | None, text: str) -> Path:
    """One upload as ``folder/role/<its own base name>``."""
    path = folder / role / (Path(name or "").name or DEFAULT_NAMES[role])
    path.parent.mkdir()
    path.write_text(text, encoding="utf-8")
    return path


def _import(folder: Path, uploads: Mapping[str, Any]) -> dict[str, Any]:
    choices, names = uploads.get("choices", {}), uploads.get("names", {})
    paths = {role: _write(folder, role, names.get(role), text) for role, text in uploads["files"].items()
             if role in DEFAULT_NAMES}
    check_ground_reactions(paths)
    side = choices.get("side") or (None if choices.get("dofs") else "r")
    problem = api.import_opensim(paths["model"], paths["ik"], paths["id"], dofs=choices.get("dofs"), side=side,
                                 start=choices.get("start"), end=choices.get("end"), muscles=choices.get("muscles"),
                                 name=choices.get("name") or paths["ik"].stem)
    problem = api.attach_measurements(problem, paths.get("emg"), choices.get("emg_map") or [],
                                      paths.get("ultrasound"), choices.get("us_map") or [],
                                      choices.get("us_unit") or "m")
    problem["metadata"]["opensim_files"] = {role: path.name for role, path in paths.items()
                                            if role in JOINT_LOAD_ROLES}
    return problem


def check_ground_reactions(paths: Mapping[str, Path]) -> None:
    """The GRF upload read now, as the IK and ID are (finite numbers, named by column, row and time): OpenSim reads
    it only after the solve, for the option joint_loads, and a bad value should fail the import, not the solve."""
    if "grf" in paths:
        api.read_sto(paths["grf"], "grf")


def import_uploads(uploads: Mapping[str, Any]) -> dict[str, Any]:
    """The problem of an import job's files and choices; raises api.ProblemError or OpenSimUnavailableError."""
    with tempfile.TemporaryDirectory(prefix="mrs-import-") as name:
        folder = Path(name)
        try:
            return _import(folder, uploads)
        except api.ProblemError as exc:
            raise _without_folder(exc, folder) from None


def _without_folder(exc: api.ProblemError, folder: Path) -> api.ProblemError:
    """The error on the upload's form field, naming files by their own names: never the server's temporary folder."""
    field, reason = FORM_FIELDS.get(exc.field, exc.field), exc.reason
    for role in DEFAULT_NAMES:
        prefix = f"{folder / role}/"
        if field.startswith(prefix):  # an error on a file's path: on its upload, naming the file
            field, reason = role, f"{field.removeprefix(prefix)}: {reason}"
        reason = reason.replace(prefix, "")
    return api.ProblemError(field, reason.replace(f"{folder}/", ""))


def joint_loads_from_uploads(uploads: Mapping[str, Any], result: api.Result, joints: list[str]) -> dict[str, Any]:
    """The ``joint_loads`` block of an import job's result, from its uploaded files written out again."""
    with tempfile.TemporaryDirectory(prefix="mrs-joint-loads-") as name:
        folder, names = Path(name), uploads.get("names", {})
        paths = {role: str(_write(folder, role, names.get(role), text)) for role, text in uploads["files"].items()
                 if role in JOINT_LOAD_ROLES}
        return api.joint_loads(paths, result, joints)
