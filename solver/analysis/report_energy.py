"""Trust-report checks of what is computed after the solve: the metabolic rate per kilogram, the joint loads.

The walking range of the metabolic check, 2 to 4.5 W/kg, spans the measured net rate of level walking
at usual speeds (about 3 W/kg net, 4 W/kg gross at 1.3 m/s: Waters and Mulroy 1999, Gait Posture 9:
207-231) and the muscle-model estimates of it that Koelewijn et al. (2019, PLoS ONE 14: e0222037) compare.
"""

from __future__ import annotations

from typing import Any

from ..result import Result
from .check_rows import check_row

#: Mean muscle metabolic rate per kg body mass plausible for level walking (W/kg): below, above.
WALKING_RATE = (2.0, 4.5)
WALKING_SOURCE = ("level walking at usual speeds: about 3 W/kg net measured (Waters and Mulroy 1999), and the "
                  "muscle-model estimates Koelewijn et al. 2019 compare")
#: Peak knee contact force in walking, body weights (instrumented knees: Kutzner et al. 2010, J Biomech 43: 2164).
KNEE_CONTACT_BW = (2.0, 5.0)


def metabolic_checks(result: Result) -> list[dict[str, Any]]:
    """Per energy model: the mean rate per kg against the walking range (warn outside), when the mass is known."""
    block = result.extra.get("metabolics")
    if not isinstance(block, dict):
        return []
    out = []
    low, high = WALKING_RATE
    for model in block.get("models") or []:
        summary = block.get(model) or {}
        rate = summary.get("mean_rate_per_kg")
        if not isinstance(rate, (int, float)):
            total = summary.get("total_mean_rate")
            out.append(check_row("metabolic_rate", total, None, "ok",
                              f"The muscles' mean {model} metabolic rate is {total:.1f} W over the window; give "
                              "a body mass (option body_mass or metadata.body_mass) to compare it per kilogram "
                              "with walking." if isinstance(total, (int, float)) else
                              f"The {model} metabolic rate could not be evaluated.", model))
            continue
        inside = low <= rate <= high
        sentence = (f"The muscles' mean {model} metabolic rate is {rate:.2f} W/kg (basal rate excluded)")
        if inside:
            sentence += f", inside {low:g}-{high:g} W/kg ({WALKING_SOURCE})."
        else:
            sentence += (f": metabolic rate implausible for walking, outside {low:g}-{high:g} W/kg "
                         f"({WALKING_SOURCE}). If this is walking, check the body mass, the reserves, the "
                         "passive forces and whether the problem holds both legs' muscles (one leg gives about "
                         "half).")
        out.append(check_row("metabolic_rate", round(float(rate), 4), [low, high], "ok" if inside else "warn",
                          sentence, model, source=WALKING_SOURCE, body_mass=block.get("body_mass")))
    return out


def joint_load_checks(result: Result) -> list[dict[str, Any]]:
    """The peak knee contact force in body weights against instrumented-knee walking (warn outside 2-5 BW)."""
    loads = result.extra.get("joint_loads")
    if not isinstance(loads, dict):
        return []
    out = []
    low, high = KNEE_CONTACT_BW
    for joint, values in (loads.get("joints") or {}).items():
        peak = values.get("peak_force_bw") if isinstance(values, dict) else None
        if "knee" not in joint or not isinstance(peak, (int, float)):
            continue
        inside = low <= peak <= high
        sentence = (f"The {joint} reaction force peaks at {peak:.2f} body weights"
                    + (f", inside {low:g}-{high:g} BW" if inside else f", outside {low:g}-{high:g} BW")
                    + " (instrumented knees in walking, Kutzner et al. 2010)"
                    + ("." if inside else "; if this is walking, check the reserves, the external loads and the "
                                          "body mass."))
        out.append(check_row("knee_contact", round(float(peak), 4), [low, high], "ok" if inside else "warn", sentence,
                          joint, source="Kutzner et al. 2010, J Biomech 43: 2164-2173"))
    return out
