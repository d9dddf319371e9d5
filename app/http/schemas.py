"""Pydantic request and response models of the HTTP API (kept apart from the SQLAlchemy tables)."""

from __future__ import annotations

import math
from datetime import datetime, timezone
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool, create_model, field_validator

from solver import api

from ..store.models import JobStatus

_NUMBER_LIST = {"type": "array", "items": {"type": "number"}}
_MATRIX = {"type": "array", "items": _NUMBER_LIST}
_POINT = {**_NUMBER_LIST, "minItems": 2, "maxItems": 2}
_PATH = {"type": "array", "items": _POINT}
_NAMES = {"type": "array", "items": {"type": "string"}}
_FREE_FORM = "free form (at most 64 KiB as JSON), kept with the problem; the solver does not read it"
_SEGMENT = {
    "type": "object", "required": ["name", "mass", "com_in_segment_frame", "inertia_zz_about_com"],
    "properties": {
        "name": {"type": "string", "enum": ["thigh", "shank", "foot"], "description": "which segment"},
        "mass": {"type": "number", "exclusiveMinimum": 0, "description": "kg"},
        "com_in_segment_frame": {**_POINT, "description": "[x, y] m, the centre of mass in the segment's frame "
                                                         "(origin at its proximal joint centre)"},
        "inertia_zz_about_com": {"type": "number", "exclusiveMinimum": 0,
                                 "description": "kg*m^2, about the z axis through the centre of mass"}}}
#: The problem's JSON schema for the docs; keys, defaults and size limits come from the solver (``api``).
PROBLEM_JSON_SCHEMA: dict[str, Any] = {
    "title": "GaitData",
    "description": f"Gait data (schema {api.SCHEMA}): one motion, frame by frame, in SI units (s, m, N, N*m, rad). "
                   "N frames, D dofs, M muscles. Signs follow the model's coordinates (OpenSim's gait models: hip "
                   "flexion, knee extension and ankle dorsiflexion positive, so a flexed knee has a negative "
                   "knee_angle). Static optimization and the dynamic formulations hold the redundancy equation "
                   "sum_m moment_arms[t][d][m] * F_m(t) + R_d(t) = joint_torques[t][d] (F: tendon forces, N, "
                   "pulling; R: reserve torques, N*m). Keys not listed here are refused (they are usually typos).",
    "type": "object",
    "required": list(api.PROBLEM_REQUIRED_KEYS),
    "additionalProperties": False,
    "properties": {
        "schema": {"type": "string", "const": api.SCHEMA, "description": "the schema's name, when given"},
        "name": {"type": "string", "maxLength": 200, "description": "the problem's name in job listings"},
        "description": {"description": _FREE_FORM},
        "source": {"description": f"provenance: files, repository, software versions; {_FREE_FORM}"},
        "time": {**_NUMBER_LIST, "minItems": api.LIMITS.min_frames,
                 "maxItems": api.LIMITS.max_frames, "description": "[N] s: the frame times, strictly increasing"},
        "dofs": {**_NAMES, "minItems": 1, "maxItems": api.LIMITS.max_dofs, "uniqueItems": True,
                 "description": "[D] the joint coordinates the torques act on, by name (OpenSim's, e.g. "
                                "knee_angle_r)"},
        "joint_torques": {**_MATRIX, "description": "[N][D] N*m: each dof's generalized force from inverse dynamics "
                                                    "(OpenSim's <dof>_moment), positive in the direction the "
                                                    "coordinate increases"},
        "muscles": {
            "type": "array", "minItems": 1, "maxItems": api.LIMITS.max_muscles,
            "description": "[M] the muscles' parameters (unique names)",
            "items": {
                "type": "object",
                "required": list(api.MUSCLE_REQUIRED_KEYS),
                "additionalProperties": False,
                "properties": {
                    "name": {"type": "string", "maxLength": 200, "description": "the muscle's name (one line)"},
                    "max_isometric_force": {"type": "number", "exclusiveMinimum": 0,
                                            "description": "N: the largest active force at optimal length, rest"},
                    "optimal_fiber_length": {"type": "number", "exclusiveMinimum": 0,
                                             "description": "m: the fiber length of the largest active force"},
                    "tendon_slack_length": {"type": "number", "exclusiveMinimum": 0,
                                            "description": "m: the tendon length above which the tendon pulls"},
                    "pennation_angle_at_optimal": {"type": "number", "minimum": 0,
                                                   "exclusiveMaximum": math.pi / 2 - 1e-3,
                                                   "description": "rad: the pennation angle at the optimal fiber "
                                                                  "length, in [0, pi/2)"},
                    "max_contraction_velocity": {"type": "number", "exclusiveMinimum": 0,
                                                 "default": api.MUSCLE_OPTIONAL_KEYS["max_contraction_velocity"],
                                                 "description": "optimal fiber lengths per second"},
                    "tendon_stiffness": {"type": "number", "exclusiveMinimum": 0,
                                         "default": api.MUSCLE_OPTIONAL_KEYS["tendon_stiffness"],
                                         "description": "dimensionless kT of the tendon force-length curve"},
                },
            },
        },
        "muscle_tendon_lengths": {**_MATRIX, "description": "[N][M] m: each muscle-tendon path's length, positive"},
        "moment_arms": {"type": "array", "items": _MATRIX,
                        "description": "[N][D][M] m: r = -dL/dq (L the muscle-tendon length, q the coordinate): "
                                       "positive when the muscle shortens as the coordinate increases, so its "
                                       "tension drives the coordinate up; exactly 0 for a dof it does not cross; "
                                       "at most 1 m"},
        "joint_angles": {**_MATRIX, "description": "[N][D] rad: the coordinates from inverse kinematics (needed by "
                                                   "parameter-optimization)"},
        "joint_velocities": {**_MATRIX, "description": "[N][D] rad/s (parameter-optimization differentiates the "
                                                       "angles when absent)"},
        "joint_accelerations": {**_MATRIX, "description": "[N][D] rad/s^2 (likewise)"},
        "gait_events": {"description": f"event times in s, e.g. heel strikes and toe-offs; {_FREE_FORM}"},
        "metadata": {"description": f"anything the client wants kept with the problem; {_FREE_FORM} (the job page "
                                    "overlays metadata.emg like emg)"},
        "emg": {"type": "object", "required": ["time", "channels", "values", "muscles"], "additionalProperties": False,
                "description": "EMG envelopes at their own sampling. With the options emg_weight or emg_band a "
                               "solve tracks them (one scale factor per driven muscle); every result reports each "
                               "driven muscle's fit (r, RMS) and scale",
                "properties": {
                    "time": {**_NUMBER_LIST, "description": "[K] s, strictly increasing (usually faster than the "
                                                            "frames)"},
                    "channels": {**_NAMES, "minItems": 1, "uniqueItems": True, "description": "[C] channel names"},
                    "values": {**_MATRIX, "description": "[K][C] the processed envelope of each channel at each "
                                                         "sample, about 0 to 1"},
                    "muscles": {"type": "object", "additionalProperties": {"anyOf": [{"type": "string"}, _NAMES]},
                                "description": "{channel: muscle or [muscles]}: the problem's muscle(s) each channel "
                                               "drives; a muscle is driven by at most one channel"},
                    "source": {"type": "string", "description": "where the EMG came from"}}},
        "ultrasound": {"type": "object", "required": ["time", "muscles", "fiber_lengths"],
                       "additionalProperties": False,
                       "description": "fiber lengths measured by ultrasound. With the option ultrasound_weight a "
                                      "dynamic solve tracks them; every result reports each muscle's fit "
                                      "(RMS in mm, r)",
                       "properties": {
                           "time": {**_NUMBER_LIST, "description": "[K] s, strictly increasing"},
                           "muscles": {**_NAMES, "minItems": 1, "uniqueItems": True,
                                       "description": "[U] muscles of the problem"},
                           "fiber_lengths": {**_MATRIX, "description": "[K][U] m, along the fiber (like the model's "
                                                                       "lM, not its projection)"},
                           "unit": {"type": "string", "const": "m", "description": "the unit of fiber_lengths: m"},
                           "source": {"type": "string", "description": "where the measurement came from"}}},
        "planar_leg": {
            "type": "object", "required": ["segments", "gravity", "knee_center_in_thigh_frame",
                                           "ankle_center_in_shank_frame", "mtp_in_foot_frame", "joint_positions"],
            "description": "the sagittal-plane thigh-shank-foot leg of the parameter-optimization method (its dofs: "
                           "one hip_flexion*, knee_angle* and ankle_angle* each); ground frame x forward, y up, "
                           "angles positive about +z; other keys are carried along",
            "properties": {
                "segments": {"type": "array", "items": _SEGMENT, "minItems": 3, "maxItems": 3,
                             "description": "thigh, shank and foot; their frames at the hip, knee and ankle centres"},
                "gravity": {**_POINT, "description": "[x, y] m/s^2, e.g. [0, -9.80665]"},
                "knee_center_in_thigh_frame": {**_PATH, "description": "[N][2] m, per frame (the knee centre moves "
                                                                       "with the knee angle)"},
                "ankle_center_in_shank_frame": {**_POINT, "description": "[x, y] m"},
                "mtp_in_foot_frame": {**_POINT, "description": "[x, y] m"},
                "joint_positions": {"type": "object", "required": ["hip_center"],
                                    "description": "joint centres in the ground frame",
                                    "properties": {key: {**_PATH, "description": "[N][2] m"} for key in
                                                   ("hip_center", "knee_center", "ankle_center", "mtp")}}}},
    },
}

#: A tiny valid problem (4 frames, 1 dof, 1 muscle) for the OpenAPI examples.
EXAMPLE_PROBLEM: dict[str, Any] = {
    "schema": api.SCHEMA,
    "name": "example-1dof-1musc",
    "time": [0.0, 0.01, 0.02, 0.03],
    "dofs": ["knee_angle"],
    "joint_torques": [[10.0], [12.0], [14.0], [12.0]],
    "muscles": [{"name": "vasti", "max_isometric_force": 5000.0, "optimal_fiber_length": 0.09,
                 "tendon_slack_length": 0.22, "pennation_angle_at_optimal": 0.05, "max_contraction_velocity": 10.0}],
    "muscle_tendon_lengths": [[0.31], [0.312], [0.314], [0.312]],
    "moment_arms": [[[0.04]], [[0.04]], [[0.04]], [[0.04]]],
}


#: Two valid requests, shown in the docs (and checked by the tests).
JOB_CREATE_EXAMPLES: dict[str, dict[str, Any]] = {
    "static": {"summary": "static optimization",
               "value": {"problem": EXAMPLE_PROBLEM, "method": "static", "options": {}}},
    "dynamic": {"summary": "De Groote 2016, implicit fiber length",
                "value": {"problem": EXAMPLE_PROBLEM, "method": "fiber-length-implicit",
                          "options": {"mesh_intervals": 50, "tendon": "compliant", "tolerance": 1e-6,
                                      "max_wall_time": 600}}},
    "emg and ultrasound": {
        "summary": "tracking measured EMG and an ultrasound fiber length",
        "value": {"problem": {**EXAMPLE_PROBLEM,
                              "emg": {"time": [0.0, 0.01, 0.02, 0.03], "channels": ["VL"],
                                      "values": [[0.05], [0.06], [0.07], [0.06]], "muscles": {"VL": "vasti"}},
                              "ultrasound": {"time": [0.0, 0.015, 0.03], "muscles": ["vasti"],
                                             "fiber_lengths": [[0.088], [0.089], [0.09]]}},
                  "method": "tendon-force-implicit",
                  "options": {"mesh_intervals": 6, "emg_weight": 10.0, "ultrasound_weight": 1.0}}},
}


PRIORITY_HELP = ("-10..10, higher is claimed first; jobs of one priority are claimed round-robin across API keys. "
                 "Above 0 needs an admin key (any key may lower its own jobs, e.g. a background batch)")


class JobCreate(BaseModel):
    """A solve request: the gait data, the method and its options."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        example["value"] for example in JOB_CREATE_EXAMPLES.values()]})

    problem: dict[str, Any] = Field(..., description="gait data", json_schema_extra=PROBLEM_JSON_SCHEMA)
    method: str = Field(..., description=f"one of {', '.join(api.METHODS)} (GET /methods lists them with "
                                         "their options)", examples=["static"])
    options: dict[str, Any] = Field(default_factory=dict,
                                    description="method options (GET /methods lists them); "
                                                "max_wall_time is the job's time limit in seconds")
    max_attempts: int | None = Field(None, ge=1, le=100,
                                     description="claims allowed before a job whose workers keep dying fails")
    priority: int = Field(0, ge=-10, le=10, strict=True, description=PRIORITY_HELP)


class Progress(BaseModel):
    """The latest IPOPT iteration of a running job, or before the first one what its solve does (``phase``)."""

    iteration: int | None = None
    objective: float | None = None
    infeasibility: float | None = None
    elapsed_seconds: float | None = None
    phase: str | None = Field(None, description="before IPOPT's first iteration, a long step the solve announced "
                                                "(the first solve of a model compiles its point functions to C)",
                              exclude_if=lambda value: value is None)


class ProblemSummary(BaseModel):
    """What a listing shows of a job's problem (a calibration's: its trials' frames summed)."""

    name: str = ""
    frames: int
    dofs: int
    muscles: int
    trials: int | None = Field(None, description="a calibration's number of trials (absent for a solve)",
                               exclude_if=lambda value: value is None)


def _utc(value: datetime | None) -> datetime | None:
    if value is not None and value.tzinfo is None:
        return value.replace(tzinfo=timezone.utc)
    return value


class JobOut(BaseModel):
    """A job's state (the problem and result are fetched separately)."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "id": "3f2c0e6ad8a54cf1a8e1b0d0c1a2b3c4", "status": "running", "method": "fiber-length-implicit",
        "options": {"mesh_intervals": 50}, "problem": {"name": "gait10dof18musc_walk_r", "frames": 74, "dofs": 3,
                                                       "muscles": 9},
        "attempts": 1, "max_attempts": 3, "cancel_requested": False, "worker_id": "host:1234:ab12",
        "progress": {"iteration": 12, "objective": 3.21, "infeasibility": 1e-4, "elapsed_seconds": 0.8},
        "error": None, "has_result": False, "created_at": "2026-12-12T15:00:00Z",
        "started_at": "2026-12-12T15:00:01Z", "finished_at": None, "heartbeat_at": "2026-12-12T15:00:01Z",
        "lease_expires_at": "2026-12-12T15:00:31Z",
        "links": {"self": "/jobs/3f2c0e6ad8a54cf1a8e1b0d0c1a2b3c4",
                  "result": "/jobs/3f2c0e6ad8a54cf1a8e1b0d0c1a2b3c4/result",
                  "cancel": "/jobs/3f2c0e6ad8a54cf1a8e1b0d0c1a2b3c4/cancel"}}]})

    id: str
    kind: Literal["solve", "calibration"] = Field("solve", description="solve: one problem; calibration: "
                                                                         "parameters estimated over several trials")
    status: JobStatus
    method: str
    options: dict[str, Any]
    problem: ProblemSummary
    attempts: int
    max_attempts: int
    cancel_requested: bool
    worker_id: str | None
    progress: Progress | None
    error: str | None
    has_result: bool
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    heartbeat_at: datetime | None
    lease_expires_at: datetime | None
    priority: int = 0
    batch_id: str | None = Field(None, description="the batch the job was submitted in (none for a single job)")
    name: str | None = Field(None, description="the job's name in its batch (its trial); none for a single job")
    links: dict[str, str]

    @field_validator("created_at", "started_at", "finished_at", "heartbeat_at", "lease_expires_at")
    @classmethod
    def _aware(cls, value: datetime | None) -> datetime | None:
        return _utc(value)

    @classmethod
    def from_row(cls, row: dict[str, Any]) -> "JobOut":
        data = {k: v for k, v in row.items() if k in cls.model_fields}
        data["problem"] = row["summary"]
        base = f"/jobs/{row['id']}"
        data["links"] = {"self": base, "result": f"{base}/result", "cancel": f"{base}/cancel"}
        return cls(**data)


class JobList(BaseModel):
    """One page of jobs, newest first."""

    items: list[JobOut]
    total: int = Field(..., description="jobs matching the filter")
    limit: int
    offset: int
    next_offset: int | None = Field(None, description="offset of the next page (none on the last)")

    @classmethod
    def page(cls, rows: list[dict[str, Any]], total: int, limit: int, offset: int) -> "JobList":
        end = offset + len(rows)
        return cls(items=[JobOut.from_row(r) for r in rows], total=total, limit=limit, offset=offset,
                   next_offset=end if end < total else None)


class WorkerOut(BaseModel):
    id: str
    hostname: str
    pid: int
    started_at: datetime
    heartbeat_at: datetime
    current_job_id: str | None = Field(None, description="the job it runs; shown to an admin key only once API keys "
                                                         "exist (null for other callers)")

    @field_validator("started_at", "heartbeat_at")
    @classmethod
    def _aware(cls, value: datetime) -> datetime:
        return _utc(value)


class Health(BaseModel):
    """Service health: 200 when the database answers."""

    status: Literal["ok"]
    database: str
    queue: dict[str, int] = Field(..., description="jobs per status")
    queue_depth: int = Field(..., description="queued jobs")
    workers_active: int = Field(..., description="workers with a heartbeat within the window")
    workers: list[WorkerOut]


class Methods(BaseModel):
    """The solver's methods and, per method, every option (default, kind, choices, minimum, maximum, help)."""

    methods: list[str]
    options: dict[str, dict[str, dict[str, Any]]]
    opensim_import: bool = Field(False, description="whether POST /jobs/import can import OpenSim files here")


Matrix = list[list[float | None]]


class MetabolicModel(BaseModel):
    """One energy model's rates on the solution (basal rate excluded)."""

    model_config = ConfigDict(extra="allow")

    rate: Matrix = Field(..., description="[points][muscles] W: each muscle's metabolic rate")
    total_rate: list[float | None] = Field(..., description="[points] W: the sum over the muscles")
    mean_rate: list[float | None] = Field(..., description="[muscles] W: energy over the window / its duration")
    total_mean_rate: float | None = Field(..., description="W: the muscles' mean rate")
    energy: list[float | None] = Field(..., description="[muscles] J over the window (trapezoidal rule)")
    total_energy: float | None = Field(..., description="J: the muscles' energy over the window")
    total_rate_per_kg: list[float | None] | None = Field(None, description="[points] W/kg body mass (with a mass)")
    mean_rate_per_kg: float | None = Field(None, description="W/kg body mass (with a mass)")
    energy_per_kg: float | None = Field(None, description="J/kg body mass (with a mass)")


class Metabolics(BaseModel):
    """Muscle energy of the solution per chosen model (option metabolics); the README names every constant."""

    model_config = ConfigDict(extra="allow")

    models: list[Literal[tuple(api.METABOLIC_MODELS)]] = Field(..., description="the models evaluated; each "
                                                                                 "has a block of its own")
    unit: str = "W"
    time: list[float] = Field(..., description="[points] s: the times of the rates (those of the result)")
    body_mass: float | None = Field(None, description="kg, from options.body_mass or metadata.body_mass")
    body_mass_source: str | None = None
    muscle_mass: list[float | None] = Field(..., description="[muscles] kg: Fmax / specific tension * density * "
                                                             "lMopt")
    slow_twitch_fraction: list[float | None] = Field(..., description="[muscles] fraction of slow-twitch fibers")
    specific_tension: list[float | None] = Field(..., description="[muscles] Pa")
    density: float = Field(..., description="kg/m^3")
    basal_rate_included: bool = False
    bhargava2004: MetabolicModel | None = None
    umberger2010: MetabolicModel | None = None
    uchida2016: MetabolicModel | None = None


class JointLoad(BaseModel):
    """One joint's reaction load on its child body, expressed in the child frame."""

    model_config = ConfigDict(extra="allow")

    force: Matrix = Field(..., description="[points][3] N: x, y, z")
    moment: Matrix = Field(..., description="[points][3] N*m: x, y, z")
    force_bw: Matrix = Field(..., description="[points][3] body weights")
    force_magnitude_bw: list[float | None] = Field(..., description="[points] |force| in body weights")
    peak_force_bw: float | None = Field(None, description="the peak of |force|, body weights")
    peak_time: float | None = Field(None, description="s: when it peaks")


class JointLoads(BaseModel):
    """OpenSim's JointReaction analysis with the result's muscle forces and reserves (option joint_loads)."""

    model_config = ConfigDict(extra="allow")

    time: list[float] = Field(..., description="[points] s")
    frame: Literal["child"] = "child"
    on: Literal["child"] = "child"
    body_weight: float = Field(..., description="N: the model's mass times g")
    joints: dict[str, JointLoad]
    computed_with: str = ""


class _SolveEnd(BaseModel):
    """How a solve ended: the fields a single result and a calibration share."""

    method: str
    status: Literal["converged", "not_converged", "infeasible", "time_limit", "stopped", "error"]
    converged: bool
    message: str = ""
    solver_status: str
    objective: float | None


class _ResultFields(_SolveEnd):
    """The result's fields other than its per-point columns."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [{
        "method": "static", "status": "converged", "converged": True, "message": "converged in 12 iterations",
        "solver_status": "Solve_Succeeded", "objective": 1.23, "objective_unit": "", "time": [0.0, 0.01],
        "dofs": ["knee_angle_r"], "muscles": ["vasti_r"], "excitations": [[0.1], [0.12]],
        "activations": [[0.1], [0.12]], "tendon_forces": [[500.0], [600.0]], "fiber_lengths": [[0.09], [0.091]],
        "fiber_velocities": [[0.0], [0.01]], "passive_forces": [[1.0], [1.1]], "reserve_torques": [[0.0], [0.0]],
        "muscle_torques": [[20.0], [24.0]],
        "stats": {"iterations": 12, "solve_seconds": 0.02, "total_seconds": 0.05, "n_variables": 4,
                  "n_constraints": 2}, "settings": {}, "warnings": []}]})

    objective_unit: str = ""
    time: list[float] = Field(..., description="[points] s: the data frames (static) or the collocation points")
    dofs: list[str]
    muscles: list[str]
    stats: dict[str, Any]
    settings: dict[str, Any] = Field(..., description="every option of the solve, defaults included")
    warnings: list[str] = []
    sampled_at: Literal["frames"] | None = Field(None, description="present when resampled at the problem's frames")
    emg: dict[str, Any] | None = Field(None, description="the problem's emg block, carried along")
    metabolics: Metabolics | None = Field(None, description="muscle energy per chosen model (option metabolics)")
    joint_loads: JointLoads | None = Field(None, description="joint reaction loads (option joint_loads, imported "
                                                             "jobs with external loads)")
    report: dict[str, Any] | None = Field(None, description="the trust report (GET /jobs/{id}/report), "
                                                            "stored by the worker with the result")


def _column_field(column: api.Column) -> tuple[Any, Any]:
    unit = f" {column.unit}" if column.unit else ""
    return Matrix | None, Field(None, description=f"[points][{column.over}]{unit}: {column.description}")


#: The solver's result (``Result.to_dict()``): its fields plus one per column of the solver's column registry.
ResultOut = create_model("ResultOut", __base__=_ResultFields, __doc__=(
    "The solver's result (``Result.to_dict()``): per point of ``time`` and per muscle or dof; nulls are gaps."),
    **{c.key: _column_field(c) for c in api.RESULT_COLUMNS})


class CalibrationOut(_SolveEnd):
    """A calibration job's result (``GET /jobs/{id}/result`` without ``trial``): the estimated parameters, the
    calibrated muscles, each trial's fits and solution (``results``), the validation when asked for."""

    model_config = ConfigDict(extra="allow")

    kind: Literal["calibration"]
    parameters: dict[str, dict[str, dict[str, float]]] = Field(
        ..., description="{muscle: {parameter: {value, scale, model_value}}}")
    muscles: list[dict[str, Any]] = Field(..., description="the complete calibrated muscle list (problem schema)")
    emg_scales: dict[str, float]
    trials: list[dict[str, Any]] = Field(..., description="per trial: name, status, fits, peak reserves")
    results: list[ResultOut] = Field(..., description="each trial's solution, with the calibrated muscles")
    stats: dict[str, Any]
    validation: list[dict[str, Any]] | None = Field(None, description="per trial: generic and calibrated fits "
                                                                      "without data terms (validate)")
    warnings: list[str] = []


#: The documented answers of GET /jobs/{id}/result.
RESULT_RESPONSE: dict[int | str, dict[str, Any]] = {200: {
    "model": ResultOut | CalibrationOut,
    "description": "the solver's result object, a calibration job's calibration (or CSV, or an OpenSim .sto "
                   "table)", "content": {
        "application/json": {"example": ResultOut.model_config["json_schema_extra"]["examples"][0]},
        "text/csv": {"example": "time,muscle," + ",".join(c.header for c in api.RESULT_COLUMNS if c.over == "muscles")
                                + "\n0.0,vasti,0.1,0.1,500.0,0.09,0.0,1.0\n"},
        "text/plain": {"example": "static activations\nversion=1\nnRows=2\nnColumns=2\ninDegrees=no\nendheader\n"
                                  "time\tvasti_r\n0.0\t0.1\n0.01\t0.12\n"}}}}


class ErrorItem(BaseModel):
    """One refusal: where (``loc``, ``field``) and why (``msg``)."""

    loc: list[str | int]
    msg: str
    type: str
    field: str = Field(..., description="the offending field as a path, e.g. problem.muscles[2].optimal_fiber_length")


class ErrorResponse(BaseModel):
    """Every error answer: a list of field errors (422) or one sentence (404, 409, 501, ...)."""

    model_config = ConfigDict(json_schema_extra={"examples": [
        {"detail": [{"loc": ["body", "problem", "muscles", 2, "optimal_fiber_length"],
                     "msg": "must be positive, got -0.1",
                     "type": "problem_error", "field": "problem.muscles[2].optimal_fiber_length"}]},
        {"detail": "job 3f2c0e6ad8a54cf1a8e1b0d0c1a2b3c4 is running; no result yet"}]})

    detail: list[ErrorItem] | str



#: The documented 429 of the submitting routes.
QUOTA_RESPONSE: dict[int | str, dict[str, Any]] = {429: {
    "model": ErrorResponse, "description": "over the key's quota (MRS_MAX_ACTIVE_JOBS_PER_KEY or "
                                           "MRS_MAX_STORED_BYTES_PER_KEY)",
    "headers": {"Retry-After": {"description": "seconds to wait before submitting again (30), when over the "
                                               "active-job quota; absent for the storage quota, which only "
                                               "deleting jobs frees", "schema": {"type": "integer"}}}}}


def _example_trial(torque: float) -> dict[str, Any]:
    return {**EXAMPLE_PROBLEM, "joint_torques": [[torque], [torque + 2], [torque + 4], [torque + 2]]}


#: A small valid calibration (two trials of the one-muscle example), shown in the docs.
CALIBRATION_EXAMPLE: dict[str, Any] = {
    "name": "example subject", "method": "tendon-force-implicit",
    "trials": [_example_trial(10.0), _example_trial(14.0)],
    "estimate": {"optimal_fiber_length": {"muscles": ["vasti"], "bounds": [0.7, 1.5]},
                 "tendon_slack_length": {"muscles": ["vasti"], "bounds": [0.8, 1.2]}},
    "options": {"mesh_intervals": 6}}


class CalibrationCreate(BaseModel):
    """A calibration: muscle-tendon parameters (scale factors of the model's) estimated over several trials.

    Every trial holds the same muscles (one subject's model); their dofs and frames may differ. Muscles coupled
    for a parameter share one scale factor. ``track`` sets the EMG and ultrasound weights of the tracking terms;
    ``options`` are the dynamic method's other options (``mesh_intervals`` defaults to one interval per frame)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [CALIBRATION_EXAMPLE]})

    trials: list[dict[str, Any]] = Field(..., min_length=1, description="the trials, each a problem (gait data)",
                                         json_schema_extra={"items": PROBLEM_JSON_SCHEMA})
    method: Literal[tuple(api.DYNAMIC_FORMULATIONS)] = Field(..., description="a dynamic formulation")
    estimate: dict[str, Any] = Field(..., description="{parameter: {muscles: [...], bounds: [low, high]}} for "
                                                      "optimal_fiber_length, tendon_slack_length, tendon_stiffness; "
                                                      "the bounds are scale factors of the model's value")
    couple: dict[str, list[list[str]]] | None = Field(None, description="{parameter: [[muscles sharing one scale "
                                                                        "factor], ...]}")
    track: dict[str, Any] | None = Field(None, description='{"emg": {"weight": w, "band": b}, "ultrasound": '
                                                           '{"weight": w}}: how measured EMG and fiber lengths enter')
    options: dict[str, Any] = Field(default_factory=dict, description="the method's options (GET /methods)")
    name: str | None = Field(None, description="the subject or study, shown in listings")
    validate_: StrictBool | list[dict[str, Any]] | None = Field(
        None, alias="validate", description="true: solve every trial again without data terms, generic and "
        "calibrated, and report both fits; a list of other trials of the subject (problems): validate on those "
        "(a fair validation uses trials the calibration did not see)", json_schema_extra={"items": PROBLEM_JSON_SCHEMA})
    max_attempts: int | None = Field(None, ge=1, le=100,
                                     description="claims allowed before a job whose workers keep dying fails")


class BatchJobCreate(BaseModel):
    """One job of a batch: a solve request, with the name of its trial."""

    model_config = ConfigDict(extra="forbid")

    problem: dict[str, Any] = Field(..., description="gait data", json_schema_extra=PROBLEM_JSON_SCHEMA)
    method: str = Field(..., description=f"one of {', '.join(api.METHODS)}", examples=["static"])
    options: dict[str, Any] = Field(default_factory=dict, description="method options (GET /methods lists them)")
    name: str | None = Field(None, max_length=200, description="the trial's name (default: the problem's name); "
                                                               "names the job's files in the results zip")
    max_attempts: int | None = Field(None, ge=1, le=100,
                                     description="claims allowed before a job whose workers keep dying fails")


BATCH_EXAMPLE: dict[str, Any] = {"name": "two trials", "jobs": [
    {"problem": EXAMPLE_PROBLEM, "method": "static", "name": "trial-1"},
    {"problem": {**EXAMPLE_PROBLEM, "joint_torques": [[11.0], [13.0], [15.0], [13.0]]}, "method": "static",
     "name": "trial-2"}]}


class BatchCreate(BaseModel):
    """Jobs submitted together: each is validated first, and none is queued when one is refused."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [BATCH_EXAMPLE]})

    jobs: list[BatchJobCreate] = Field(..., min_length=1, description="the jobs, at most MRS_MAX_BATCH_JOBS "
                                                                      "(1000 by default)")
    name: str | None = Field(None, max_length=200, description="the batch's name (the study)")
    priority: int = Field(0, ge=-10, le=10, strict=True, description=PRIORITY_HELP + "; every job of the batch gets it")


#: A batch's status: ``queued`` until a job starts, ``running`` while any job is unfinished, then ``succeeded``
#: (every job did), ``failed`` (some job failed) or ``cancelled`` (some job was cancelled and none failed).
BatchStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]


def batch_status(counts: dict[str, int]) -> str:
    """The batch's status from its jobs' counts by status (see :data:`BatchStatus`)."""
    total = sum(counts.values())
    if counts.get("queued", 0) == total:
        return "queued"
    if counts.get("queued", 0) or counts.get("running", 0):
        return "running"
    if counts.get("failed", 0):
        return "failed"
    return "cancelled" if counts.get("cancelled", 0) else "succeeded"


class BatchOut(BaseModel):
    """A batch: its status, its jobs' counts by status, the share finished, and the jobs."""

    id: str
    name: str | None
    priority: int
    status: BatchStatus
    counts: dict[str, int] = Field(..., description="jobs per status")
    total: int = Field(..., description="jobs in the batch (deleted jobs are no longer counted)")
    progress: float = Field(..., ge=0, le=1, description="the share of jobs finished, 0 to 1")
    created_at: datetime
    jobs: list[JobOut] = Field(..., description="in submission order")
    links: dict[str, str]

    @field_validator("created_at")
    @classmethod
    def _aware(cls, value: datetime) -> datetime:
        return _utc(value)

    @classmethod
    def from_rows(cls, batch: dict[str, Any], jobs: list[dict[str, Any]]) -> "BatchOut":
        counts = {s.value: 0 for s in JobStatus}
        for job in jobs:
            counts[job["status"]] += 1
        total = len(jobs)
        done = total - counts["queued"] - counts["running"]
        base = f"/batches/{batch['id']}"
        return cls(id=batch["id"], name=batch["name"], priority=batch["priority"], created_at=batch["created_at"],
                   status=batch_status(counts) if total else "cancelled", counts=counts, total=total,
                   progress=done / total if total else 1.0, jobs=[JobOut.from_row(j) for j in jobs],
                   links={"self": base, "results": f"{base}/results"})
