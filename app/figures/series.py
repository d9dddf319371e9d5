"""What a static figure of a result shows, as plain arrays (no matplotlib): panels of labelled lines, muscles
grouped by the dof of their largest moment arm, the problem's gait events, and the EMG and ultrasound overlays.

Kept apart from the drawing so that the service can tell a kind without data (409) before it loads matplotlib."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from solver import api

#: Every kind of figure, in the order of the CLI's help.
KINDS = ("activations", "forces", "emg", "fiber-lengths", "reserves", "metabolics", "joint-loads")
#: Line roles of the energy models of a metabolics figure, in the order of the block's models.
MODEL_ROLES = ("model", "second", "third")
#: The joint-load curves drawn: legend label, SVG id prefix, line role.
LOAD_COMPONENTS = (("|F|", "magnitude", "model"), ("Fx", "fx", "second"), ("Fy", "fy", "third"),
                   ("Fz", "fz", "passive"))


class NoFigureData(ValueError):
    """The result (or its problem) has nothing to draw for this kind; the message says what is missing."""


@dataclass(frozen=True)
class Line:
    """One curve; ``gid`` becomes the id of its SVG group (``<role>-<muscle or dof>``)."""

    gid: str
    label: str
    y: np.ndarray
    role: str  # model, excitation, passive, emg, ultrasound, id, muscle-torque


@dataclass(frozen=True)
class Panel:
    """One small axes: a muscle (or a dof) with its lines."""

    title: str
    lines: tuple[Line, ...]


@dataclass(frozen=True)
class Group:
    """Panels drawn together under one heading (the dof the muscles cross)."""

    heading: str
    panels: tuple[Panel, ...]


@dataclass(frozen=True)
class FigureSpec:
    """A whole figure: shared time axis, one y label with its unit, groups of panels, events and bounds."""

    kind: str
    title: str
    time: np.ndarray
    xlabel: str
    ylabel: str
    groups: tuple[Group, ...]
    events: tuple[tuple[str, float], ...] = ()
    bounds: tuple[float, float] | None = None
    #: (bottom, top) of every panel; top None: the panel's own peak (so a force axis starts at 0)
    ylim: tuple[float, float | None] | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)


def muscle_groups(result: api.Result, data: api.GaitData | None) -> list[tuple[str, list[int]]]:
    """(dof, result muscle indices): each muscle under the dof of the result about which its peak |moment arm| is
    largest; muscles the problem does not describe (or all, without a problem) under ``muscles``."""
    if data is None:
        return [("muscles", list(range(len(result.muscles))))]
    names, dofs = data.muscle_names, list(data.dofs)
    shown = [d for d in result.dofs if d in dofs]
    members: dict[str, list[int]] = {d: [] for d in shown}
    rest = []
    for j, muscle in enumerate(result.muscles):
        if muscle not in names or not shown:
            rest.append(j)
            continue
        arms = np.abs(data.moment_arms[:, [dofs.index(d) for d in shown], names.index(muscle)]).max(axis=0)
        if arms.max() <= 0.0:
            rest.append(j)
        else:
            members[shown[int(np.argmax(arms))]].append(j)
    groups = [(d, m) for d, m in members.items() if m]
    if rest:
        groups.append(("other" if groups else "muscles", rest))
    return groups


def gait_events(data: api.GaitData | None, time: np.ndarray) -> tuple[tuple[str, float], ...]:
    """The problem's ``gait_events`` ({name: time or [times]}, s) that fall within the result's time span."""
    raw = data.extra.get("gait_events") if data is not None else None
    if not isinstance(raw, dict) or time.size == 0:
        return ()
    events = []
    for name, value in raw.items():
        for t in value if isinstance(value, list) else [value]:
            if isinstance(t, (int, float)) and not isinstance(t, bool) and time[0] <= t <= time[-1]:
                events.append((str(name), float(t)))
    return tuple(sorted(events, key=lambda e: e[1]))


def scaled_emg(result: api.Result, data: api.GaitData | None) -> np.ndarray | None:
    """[P, M] s·EMG at the result's times (NaN for a muscle without EMG): the EMG as the solve saw it (normalized
    and delayed as its settings say) times the result's ``emg_scales`` (1 where it has none); None without EMG."""
    if data is None or data.emg is None:
        return None
    settings = result.settings
    known = [m for m in result.muscles if m in data.muscle_names]
    measured = data.emg.at(known, result.time, bool(settings.get("emg_normalize", False)),
                           float(settings.get("emg_delay") or 0.0))
    scales = result.extra.get("emg_scales") or {}
    out = np.full((result.time.size, len(result.muscles)), np.nan)
    for j, m in enumerate(result.muscles):
        if m in known:
            out[:, j] = float(scales.get(m, 1.0)) * measured[:, known.index(m)]
    return out if np.isfinite(out).any() else None


def _optimal_lengths(result: api.Result, data: api.GaitData | None) -> np.ndarray | None:
    if data is None:
        return None
    params = {m.name: m.optimal_fiber_length for m in data.muscles}
    if not all(m in params for m in result.muscles):
        return None
    return np.array([params[m] for m in result.muscles])


def _muscle_figure(result: api.Result, data: api.GaitData | None, kind: str, title: str, ylabel: str,
                   lines_of: Any, **extra: Any) -> FigureSpec:
    groups = []
    for dof, members in muscle_groups(result, data):
        panels = [Panel(result.muscles[j], tuple(lines_of(j))) for j in members]
        panels = [p for p in panels if p.lines]
        if panels:
            heading = dof if dof in ("muscles", "other") else f"crossing {dof}"
            groups.append(Group(heading, tuple(panels)))
    return FigureSpec(kind, title, result.time, "time (s)", ylabel, tuple(groups), gait_events(data, result.time),
                      **extra)


def _column(result: api.Result, key: str, what: str) -> np.ndarray:
    values = result.column(key)
    if values is None or not np.isfinite(values).any():
        raise NoFigureData(f"the {result.method or 'stored'} result has no {what}")
    return values


def figure_spec(result: api.Result, data: api.GaitData | None, kind: str) -> FigureSpec:
    """The figure of ``kind`` (one of :data:`KINDS`); NoFigureData when the result or problem lacks its data."""
    if kind not in KINDS:
        raise NoFigureData(f"kind {kind!r} is not one of {', '.join(KINDS)}")
    if result.time.size == 0:
        raise NoFigureData("the result has no points")
    name = f"{result.method}" + (f" on {data.name}" if data is not None and data.name else "")
    muscles = result.muscles
    if kind == "activations":
        act = _column(result, "activations", "activations")
        exc = result.excitations
        dynamic = exc is not None and not np.allclose(np.nan_to_num(exc), np.nan_to_num(act))

        def lines(j: int) -> list[Line]:
            out = [Line(f"activation-{muscles[j]}", "activation", act[:, j], "model")]
            if dynamic:
                out.append(Line(f"excitation-{muscles[j]}", "excitation", exc[:, j], "excitation"))
            return out

        return _muscle_figure(result, data, kind, f"Activations, {name}", "activation (0-1)", lines, ylim=(0.0, 1.0))
    if kind == "forces":
        force = _column(result, "tendon_forces", "tendon forces")
        passive = result.passive_forces

        def lines(j: int) -> list[Line]:
            out = [Line(f"force-{muscles[j]}", "tendon force", force[:, j], "model")]
            if passive is not None and np.isfinite(passive[:, j]).any() and np.abs(passive[:, j]).max() > 0:
                out.append(Line(f"passive-{muscles[j]}", "passive fiber force", passive[:, j], "passive"))
            return out

        return _muscle_figure(result, data, kind, f"Tendon forces, {name}", "force (N)", lines, ylim=(0.0, None))
    if kind == "emg":
        emg = scaled_emg(result, data)
        if emg is None:
            raise NoFigureData("the problem has no EMG (an emg block driving the result's muscles)")
        exc = _column(result, "excitations", "excitations")

        def lines(j: int) -> list[Line]:
            if not np.isfinite(emg[:, j]).any():
                return []
            return [Line(f"excitation-{muscles[j]}", "excitation", exc[:, j], "model"),
                    Line(f"emg-{muscles[j]}", "s·EMG", emg[:, j], "emg")]

        return _muscle_figure(result, data, kind, f"Excitations and scaled EMG, {name}", "excitation, s·EMG (0-1)",
                              lines, ylim=(0.0, 1.0))
    if kind == "fiber-lengths":
        lengths = _column(result, "fiber_lengths", "fiber lengths")
        lopt = _optimal_lengths(result, data)
        measured = None
        if data is not None and data.ultrasound is not None:
            measured = data.ultrasound.at(list(muscles), result.time)
        scale = lopt if lopt is not None else np.ones(len(muscles))

        def lines(j: int) -> list[Line]:
            out = [Line(f"fiber-{muscles[j]}", "model", lengths[:, j] / scale[j], "model")]
            if measured is not None and np.isfinite(measured[:, j]).any():
                out.append(Line(f"ultrasound-{muscles[j]}", "ultrasound", measured[:, j] / scale[j], "ultrasound"))
            return out

        if lopt is None:
            return _muscle_figure(result, data, kind, f"Fiber lengths, {name}", "fiber length (m)", lines)
        return _muscle_figure(result, data, kind, f"Normalized fiber lengths, {name}",
                              "fiber length / optimal (-)", lines, bounds=(0.5, 1.5))
    if kind == "metabolics":
        return _metabolics_figure(result, data, name)
    if kind == "joint-loads":
        return _joint_loads_figure(result, data, name)
    reserves = _column(result, "reserve_torques", "reserve torques")
    tau = None
    if data is not None:
        tau = api.as_array(api.id_torques_at(result, data), (result.time.size, len(result.dofs)))
    panels = []
    for d, dof in enumerate(result.dofs):
        lines = [Line(f"reserve-{dof}", "reserve", reserves[:, d], "model")]
        if tau is not None:
            lines.append(Line(f"id-{dof}", "inverse dynamics", tau[:, d], "id"))
        panels.append(Panel(dof, tuple(lines)))
    return FigureSpec(kind, f"Reserve torques, {name}", result.time, "time (s)", "torque (N·m)",
                      (Group("", tuple(panels)),), gait_events(data, result.time))


def _metabolics_figure(result: api.Result, data: api.GaitData | None, name: str) -> FigureSpec:
    """Total rate per energy model (per kg when the body mass is known), then each muscle's rate."""
    block = result.extra.get("metabolics")
    models = [m for m in (block or {}).get("models", []) if isinstance(block.get(m), dict)]
    if not models:
        raise NoFigureData("the result has no metabolics block (option metabolics)")
    time = np.asarray(block["time"], dtype=float)
    per_kg = block.get("body_mass") is not None
    totals = []
    for k, model in enumerate(models):
        key = "total_rate_per_kg" if per_kg else "total_rate"
        totals.append(Line(f"total-{model}", model, np.asarray(block[model][key], dtype=float), MODEL_ROLES[k % 3]))
    groups = [Group("all muscles", (Panel("total (W/kg)" if per_kg else "total (W)", tuple(totals)),))]
    rates = {m: api.as_array(block[m]["rate"], (time.size, len(result.muscles))) for m in models}
    for dof, members in muscle_groups(result, data):
        panels = tuple(Panel(result.muscles[j], tuple(
            Line(f"rate-{model}-{result.muscles[j]}", model, rates[model][:, j], MODEL_ROLES[k % 3])
            for k, model in enumerate(models))) for j in members)
        groups.append(Group(dof if dof in ("muscles", "other") else f"crossing {dof}", panels))
    return FigureSpec("metabolics", f"Metabolic rate, {name}", time, "time (s)", "metabolic rate (W; total W/kg)"
                      if per_kg else "metabolic rate (W)", tuple(groups), gait_events(data, time))


def _joint_loads_figure(result: api.Result, data: api.GaitData | None, name: str) -> FigureSpec:
    """Each joint's reaction force on its child body, in body weights: magnitude and components (child frame)."""
    block = result.extra.get("joint_loads")
    joints = (block or {}).get("joints") or {}
    if not joints:
        raise NoFigureData("the result has no joint_loads block (option joint_loads, for OpenSim imports)")
    time = np.asarray(block["time"], dtype=float)
    panels = []
    for joint, values in joints.items():
        force = api.as_array(values["force_bw"], (time.size, 3))
        magnitude = np.asarray(values["force_magnitude_bw"], dtype=float)
        series = (magnitude, force[:, 0], force[:, 1], force[:, 2])
        panels.append(Panel(joint, tuple(Line(f"{gid}-{joint}", label, y, role)
                                         for (label, gid, role), y in zip(LOAD_COMPONENTS, series))))
    frame = block.get("frame", "child")
    return FigureSpec("joint-loads", f"Joint reaction forces, {name}", time, "time (s)",
                      f"force on the child body, {frame} frame (body weights)",
                      (Group("", tuple(panels)),), gait_events(data, time))
