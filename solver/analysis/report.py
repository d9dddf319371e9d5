"""Trust report of one solution: plain checks (value, threshold, verdict, one sentence) a person can act on.

Reads a :class:`Result` and the typed problem, plus what :mod:`solver.analysis.references` gives to
compare with: the inverse-dynamics torques at the result's times and, for dynamic methods, the
static-optimization solution at its points. Thresholds and their sources are in :data:`THRESHOLDS`
and the README's "Trust report" section.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..model.problem import GaitData
from ..model.settings import DYNAMIC_FORMULATIONS
from ..result import Result
from .check_rows import check_row
from .report_energy import KNEE_CONTACT_BW, WALKING_RATE, joint_load_checks, metabolic_checks

VERDICTS = ("ok", "warn", "fail")

#: Every threshold of the report (README, "Trust report", says where each comes from).
THRESHOLDS: dict[str, Any] = {
    "torque_balance": (1e-3, 1e-2),      # max |error| / peak |ID torque|: warn, fail
    "reserve_share": (0.05, 0.20),       # RMS reserve / RMS ID torque: warn, fail
    "reserve_peak": 0.05,                # peak |reserve| / peak |ID torque| (Hicks et al. 2015), reported
    "saturation_activation": 0.95,       # an activation at least this high is saturated ...
    "saturation_time": (0.05, 0.25),     # ... for more than this share of the time: warn, fail
    "fiber_length": (0.5, 1.5),          # normalized fiber length outside this range: warn
    "fiber_velocity": 0.999,             # |normalized fiber velocity| at least this: at the bound (warn)
    "passive_share": 0.5,                # summed |passive| / summed |tendon force| above this: warn
    "negative_tendon_force": (1e-3, 1e-2),  # most negative force / Fmax below minus these: warn, fail
    "edge_seconds": 0.05,                # the first and last 50 ms are edge effects
    "static_agreement": (0.25, 0.5),     # RMS(F - F_static) / RMS(F_static), away from the edges: warn, fail
    "emg_correlation": (0.5, 0.0),       # mean r of e with EMG below: warn; a muscle's r below: named (warn)
    "ultrasound_rms_mm": (5.0, 15.0),    # RMS(model - measured fiber length), mm: warn, fail
    "metabolic_rate_walking": WALKING_RATE,  # mean muscle metabolic rate, W/kg body mass: warn outside
    "knee_contact_bw": KNEE_CONTACT_BW,  # peak knee contact force in walking, body weights: warn outside
}


def _grade(value: float, warn: float, fail: float | None = None) -> str:
    """``fail`` above ``fail``, ``warn`` above ``warn``, else ``ok``."""
    if fail is not None and value > fail:
        return "fail"
    return "warn" if value > warn else "ok"


def worst(verdicts: Sequence[str]) -> str:
    """The worst of some verdicts (``ok`` for none)."""
    return max(verdicts, key=VERDICTS.index, default="ok")


def _fmt_time(t: float) -> str:
    return f"{t:.2f} s"


def _peak_times(t: np.ndarray, y: np.ndarray, count: int = 3) -> list[float]:
    """Times of the ``count`` largest local maxima of |y| (largest first)."""
    a = np.abs(np.nan_to_num(y))
    if a.size < 3:
        return [float(t[int(np.argmax(a))])] if a.size else []
    inner = np.flatnonzero((a[1:-1] >= a[:-2]) & (a[1:-1] > a[2:])) + 1
    candidates = np.concatenate(([0], inner, [a.size - 1]))
    best = candidates[np.argsort(-a[candidates], kind="stable")][:count]
    return [round(float(t[i]), 4) for i in best if a[i] > 0]


def _rms(x: np.ndarray, axis: int = 0) -> np.ndarray:
    return np.sqrt(np.nanmean(np.square(x), axis=axis))


class _Data:
    """The arrays the checks read, normalized once."""

    def __init__(self, result: Result, data: GaitData | None, id_torques: np.ndarray | None) -> None:
        self.time, self.muscles, self.dofs = result.time, list(result.muscles), list(result.dofs)
        self.k = self.time.size
        params = {m.name: m for m in data.muscles} if data is not None else {}

        def parameter(name: str) -> np.ndarray:
            return np.array([getattr(params[m], name) if m in params else np.nan for m in self.muscles])

        lopt, vmax = parameter("optimal_fiber_length"), parameter("max_contraction_velocity")
        self.fmax = parameter("max_isometric_force")
        self.activations, self.tendon_forces = result.activations, result.tendon_forces
        lm, vm = result.fiber_lengths, result.fiber_velocities
        self.norm_lengths = None if lm is None else lm / lopt
        self.norm_velocities = None if vm is None else vm / (vmax * lopt)
        self.reserves, self.muscle_torques = result.reserve_torques, result.muscle_torques
        self.id_torques = id_torques
        edge = THRESHOLDS["edge_seconds"]
        self.interior = ((self.time >= self.time[0] + edge) & (self.time <= self.time[-1] - edge)
                         if self.k else np.zeros(0, bool))


def _convergence(result: Result) -> dict[str, Any]:
    status = result.status.value
    iterations = result.stats.iterations
    message = result.message or result.solver_status
    ok = result.converged
    sentence = (f"The solver converged ({message})." if ok else
                f"The solver did not converge ({status}: {message}); this is its last iterate, not a solution.")
    return check_row("convergence", status, "converged", "ok" if ok else "fail", sentence,
                  message=message, iterations=iterations, solver_status=result.solver_status)


def _torque_balance(d: _Data) -> list[dict[str, Any]]:
    if d.id_torques is None or d.muscle_torques is None or d.reserves is None:
        return []
    warn, fail = THRESHOLDS["torque_balance"]
    out = []
    for j, dof in enumerate(d.dofs):
        peak = max(float(np.nanmax(np.abs(d.id_torques[:, j]))), 1.0)
        err = d.muscle_torques[:, j] + d.reserves[:, j] - d.id_torques[:, j]
        worst_at = int(np.nanargmax(np.abs(err)))
        value = float(np.abs(err[worst_at]) / peak)
        verdict = _grade(value, warn, fail)
        sentence = (f"At {dof}, muscles plus reserve match the ID torque within {value:.1e} of its peak "
                    f"({peak:.1f} N*m)." if verdict == "ok" else
                    f"At {dof}, muscles plus reserve miss the ID torque by {abs(err[worst_at]):.2f} N*m "
                    f"({value:.1%} of its peak) at {_fmt_time(d.time[worst_at])}.")
        out.append(check_row("torque_balance", value, [warn, fail], verdict, sentence, dof,
                          max_error=float(abs(err[worst_at])), at=float(d.time[worst_at]), peak_id_torque=peak))
    return out


def _reserve_share(d: _Data) -> list[dict[str, Any]]:
    if d.id_torques is None or d.reserves is None:
        return []
    warn, fail = THRESHOLDS["reserve_share"]
    out = []
    for j, dof in enumerate(d.dofs):
        rms_id = max(float(_rms(d.id_torques[:, j])), 1e-9)
        share = float(_rms(d.reserves[:, j]) / rms_id)
        peak_id = max(float(np.nanmax(np.abs(d.id_torques[:, j]))), 1e-9)
        peak_reserve = float(np.nanmax(np.abs(d.reserves[:, j])))
        times = _peak_times(d.time, d.reserves[:, j])
        verdict = _grade(share, warn, fail)
        when = ", ".join(_fmt_time(t) for t in times) or "nowhere"
        sentence = (f"The {dof} reserve supplies {share:.1%} of the ID torque (RMS); it peaks at "
                    f"{peak_reserve:.1f} N*m ({peak_reserve / peak_id:.1%} of the peak ID torque) at {when}.")
        if verdict != "ok":
            sentence += " The muscles cannot produce this torque: check strength, moment arms or the ID torque."
        out.append(check_row("reserve_share", share, [warn, fail], verdict, sentence, dof,
                          peak_reserve=peak_reserve, peak_ratio=peak_reserve / peak_id, peak_times=times))
    return out


def _saturation(d: _Data) -> list[dict[str, Any]]:
    if d.activations is None or not d.muscles:
        return []
    level = THRESHOLDS["saturation_activation"]
    warn, fail = THRESHOLDS["saturation_time"]
    share = np.mean(d.activations >= level, axis=0)
    hits = {name: round(float(s), 4) for name, s in zip(d.muscles, share) if s > warn}
    value = float(np.max(share))
    verdict = _grade(value, warn, fail)
    if hits:
        names = ", ".join(f"{n} ({s:.0%})" for n, s in sorted(hits.items(), key=lambda x: -x[1])[:5])
        sentence = (f"{len(hits)} muscle(s) are at activation >= {level} for more than {warn:.0%} of the time: "
                    f"{names}; the model may be too weak for this motion.")
    else:
        sentence = f"No muscle stays at activation >= {level} for more than {warn:.0%} of the time."
    return [check_row("saturated_muscles", value, [warn, fail], verdict, sentence, muscles=hits)]


def _fibers(d: _Data) -> list[dict[str, Any]]:
    out = []
    if d.norm_lengths is not None:
        lo, hi = THRESHOLDS["fiber_length"]
        mins, maxs = np.nanmin(d.norm_lengths, axis=0), np.nanmax(d.norm_lengths, axis=0)
        bad = {n: [round(float(a), 3), round(float(b), 3)] for n, a, b in zip(d.muscles, mins, maxs)
               if a < lo or b > hi}
        if bad:
            names = ", ".join(f"{n} ({a:.2f}-{b:.2f})" for n, (a, b) in list(bad.items())[:5])
            sentence = (f"{len(bad)} muscle(s) leave {lo}-{hi} optimal fiber lengths, where active force is "
                        f"small: {names}.")
        else:
            sentence = f"Every fiber stays within {lo}-{hi} optimal fiber lengths."
        out.append(check_row("fiber_lengths", len(bad), [lo, hi], "warn" if bad else "ok", sentence, muscles=bad))
    if d.norm_velocities is not None:
        bound = THRESHOLDS["fiber_velocity"]
        peak = np.nanmax(np.abs(d.norm_velocities), axis=0)
        bad_v = {n: round(float(v), 3) for n, v in zip(d.muscles, peak) if v >= bound}
        sentence = (f"{len(bad_v)} muscle(s) reach the maximum contraction velocity: {', '.join(list(bad_v)[:5])}."
                    if bad_v else "No fiber reaches its maximum contraction velocity.")
        out.append(check_row("fiber_velocities", len(bad_v), bound, "warn" if bad_v else "ok", sentence,
                          muscles=bad_v))
    return out


def _passive(result: Result, d: _Data) -> list[dict[str, Any]]:
    shares = result.stats.extra.get("passive_share")
    if not isinstance(shares, list) or len(shares) != len(d.muscles):
        return []
    limit = THRESHOLDS["passive_share"]
    bad = {n: round(float(s), 3) for n, s in zip(d.muscles, shares) if s is not None and s > limit}
    names = ", ".join(f"{n} ({s:.0%})" for n, s in sorted(bad.items(), key=lambda x: -x[1])[:5])
    sentence = (f"In {len(bad)} muscle(s) passive fiber force dominates the tendon force: {names}; check their "
                f"lengths (or solve with passive_fiber_forces: false)." if bad else
                f"Passive fiber force is under {limit:.0%} of every muscle's tendon force.")
    value = max((float(s) for s in shares if s is not None), default=0.0)
    return [check_row("passive_forces", value, limit, "warn" if bad else "ok", sentence, muscles=bad)]


def _negative_force(d: _Data) -> list[dict[str, Any]]:
    if d.tendon_forces is None or not d.muscles:
        return []
    warn, fail = THRESHOLDS["negative_tendon_force"]
    relative = np.nanmin(d.tendon_forces, axis=0) / d.fmax
    value = max(0.0, float(-np.nanmin(relative)))
    bad = {n: round(float(r), 4) for n, r in zip(d.muscles, relative) if -r > warn}
    sentence = (f"{len(bad)} tendon(s) push (negative force down to {value:.1%} of Fmax): "
                f"{', '.join(list(bad)[:5])}." if bad else "No tendon pushes (no negative tendon force).")
    return [check_row("negative_tendon_force", value, [warn, fail], _grade(value, warn, fail), sentence, muscles=bad)]


def _edges(d: _Data) -> list[dict[str, Any]]:
    if not d.k:
        return []
    edge = THRESHOLDS["edge_seconds"]
    windows = [[float(d.time[0]), float(d.time[0] + edge)], [float(d.time[-1] - edge), float(d.time[-1])]]
    peaks: list[str] = []
    if d.activations is not None and d.interior.any():
        at = np.nanargmax(d.activations, axis=0)
        interior_peak = np.nanmax(d.activations[d.interior], axis=0)
        peaks = [n for j, (n, i) in enumerate(zip(d.muscles, at))
                 if not d.interior[i] and d.activations[i, j] > 1.1 * interior_peak[j]]
    sentence = (f"The first and last {edge * 1000:.0f} ms ({windows[0][0]:.2f}-{windows[0][1]:.2f} s and "
                f"{windows[1][0]:.2f}-{windows[1][1]:.2f} s) are edge effects of the boundaries; read them with care.")
    if peaks:
        sentence += f" {len(peaks)} muscle(s) peak there: {', '.join(peaks[:5])}."
    return [check_row("edge_effects", len(peaks), edge, "warn" if peaks else "ok", sentence, windows=windows,
                   muscles=peaks)]


def _static_agreement(d: _Data, static: Result | None) -> list[dict[str, Any]]:
    if d.tendon_forces is None:
        return []
    warn, fail = THRESHOLDS["static_agreement"]
    if (static is None or static.tendon_forces is None or not static.converged
            or any(n not in static.muscles for n in d.muscles)):
        return [check_row("static_agreement", None, [warn, fail], "warn",
                       "Static optimization did not give a solution to compare these forces with.")]
    st, names, forces = static.time, list(static.muscles), static.tendon_forces
    ref = np.column_stack([np.interp(d.time, st, forces[:, names.index(n)]) for n in d.muscles])
    mask = d.interior if d.interior.any() else np.ones(d.k, bool)
    diff = d.tendon_forces[mask] - ref[mask]
    value = float(_rms(diff.ravel()) / max(float(_rms(ref[mask].ravel())), 1e-9))
    per_muscle = _rms(diff) / np.maximum(_rms(ref[mask]), 1e-9 * np.ones(len(d.muscles)))
    order = np.argsort(-per_muscle)[:3]
    most = ", ".join(f"{d.muscles[i]} ({per_muscle[i]:.0%})" for i in order)
    verdict = _grade(value, warn, fail)
    sentence = (f"Tendon forces differ from static optimization's by {value:.0%} (RMS, edges excluded); "
                f"most in {most}.")
    if verdict != "ok":
        sentence += " Activation and tendon dynamics explain some difference; this much deserves a look."
    return [check_row("static_agreement", value, [warn, fail], verdict, sentence,
                   per_muscle={d.muscles[i]: round(float(per_muscle[i]), 4) for i in order})]


def _emg(result: Result) -> list[dict[str, Any]]:
    """How the excitations follow the measured EMG (r per mapped muscle), tracked or not."""
    fit = result.extra.get("emg_fit")
    if not isinstance(fit, dict) or not fit:
        return []
    low, opposite = THRESHOLDS["emg_correlation"]
    r = {name: float(v["r"]) for name, v in fit.items() if isinstance(v, dict) and _finite(v.get("r"))}
    if not r:
        return []
    mean = float(np.mean(list(r.values())))
    against = {n: round(v, 3) for n, v in sorted(r.items(), key=lambda x: x[1]) if v < opposite}
    sentence = f"The excitations follow the measured EMG at r = {mean:.2f} on average over {len(r)} muscle(s)"
    if against:
        names = ", ".join(f"{n} r = {v:.2f}" for n, v in list(against.items())[:5])
        sentence += f"; {len(against)} run against it ({names})"
    sentence += "." if mean >= low and not against else (
        "; track it (emg_weight) or check the channel-to-muscle mapping and the EMG's processing.")
    verdict = "warn" if mean < low or against else "ok"
    return [check_row("emg_agreement", round(mean, 4), [low, opposite], verdict, sentence, per_muscle={
        n: round(v, 4) for n, v in r.items()})]


def _ultrasound(result: Result) -> list[dict[str, Any]]:
    """How the model's fiber lengths agree with the measured ones (RMS in mm per measured muscle)."""
    fit = result.extra.get("ultrasound_fit")
    if not isinstance(fit, dict) or not fit:
        return []
    warn, fail = THRESHOLDS["ultrasound_rms_mm"]
    out = []
    for name, values in fit.items():
        if not isinstance(values, dict) or not _finite(values.get("rms_mm")):
            continue
        rms, r = float(values["rms_mm"]), values.get("r")
        shift = values.get("mean_difference_mm")
        sentence = f"The model's {name} fiber length differs from the measured one by {rms:.1f} mm RMS"
        if _finite(shift):
            sentence += f" ({'longer' if shift > 0 else 'shorter'} by {abs(shift):.1f} mm on average"
            sentence += f", r = {r:.2f} in shape)" if _finite(r) else ")"
        verdict = _grade(rms, warn, fail)
        sentence += "." if verdict == "ok" else (
            "; its generic parameters may not fit this subject: calibrate them (POST /calibrations) "
            "or track the measurement (ultrasound_weight).")
        out.append(check_row("ultrasound_agreement", round(rms, 3), [warn, fail], verdict, sentence, name,
                          r=r, mean_difference_mm=shift))
    return out


#: The result's arrays the finite-values check reads (the ones the other checks compute with).
ARRAYS = ("time", "excitations", "activations", "tendon_forces", "fiber_lengths", "fiber_velocities",
          "passive_forces", "reserve_torques", "muscle_torques")


def _not_finite(result: Result) -> dict[str, int]:
    """Per array of :data:`ARRAYS` with NaN or infinite values, how many there are (none: an empty dict)."""
    counts = {}
    for name in ARRAYS:
        values = getattr(result, name, None)
        if values is None:
            continue
        bad = int(np.size(values) - np.count_nonzero(np.isfinite(np.asarray(values, dtype=float))))
        if bad:
            counts[name] = bad
    return counts


def _finite_values(bad: dict[str, int]) -> list[dict[str, Any]]:
    """A failed check naming the arrays with values that are not finite (a NaN iterate of a failed solve), since
    no other check can be computed from them; none when every value is finite."""
    if not bad:
        return []
    names = ", ".join(f"{name} ({count})" for name, count in bad.items())
    sentence = (f"The result's values are not finite (NaN or infinite) in {names}; it is no solution, and the "
                "other checks were not computed from it.")
    return [check_row("finite_values", sum(bad.values()), 0, "fail", sentence, arrays=bad)]


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and bool(np.isfinite(value))


def build_report(result: Result, data: GaitData | None, id_torques: np.ndarray | None = None,
                 static: Result | None = None, compare_static: bool = False) -> dict[str, Any]:
    """The checks of one result and the overall verdict (the worst), as plain data.

    ``id_torques`` are the ID torques at the result's times (see :func:`references.id_torques_at`);
    with ``compare_static``, a dynamic result is compared with ``static`` (a warning when there is none).
    """
    d = _Data(result, data, id_torques)
    bad = _not_finite(result)
    checks = [_convergence(result)] + _finite_values(bad)
    if d.k and not bad:
        checks += (_torque_balance(d) + _reserve_share(d) + _saturation(d) + _fibers(d) + _passive(result, d)
                   + _negative_force(d) + _edges(d) + _emg(result) + _ultrasound(result) + metabolic_checks(result)
                   + joint_load_checks(result))
        if compare_static and result.method in DYNAMIC_FORMULATIONS:
            checks += _static_agreement(d, static)
    verdict = worst([c["verdict"] for c in checks])
    counts = {v: sum(c["verdict"] == v for c in checks) for v in VERDICTS}
    return {"verdict": verdict, "counts": counts, "method": result.method, "checks": checks,
            "thresholds": THRESHOLDS, "static_compared": compare_static and static is not None,
            # what the torque checks compared with: ID torques at the result's times, [K][D]
            "id_torques": None if d.id_torques is None else d.id_torques.tolist()}
