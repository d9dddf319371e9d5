"""Default fractions of slow-twitch fibers per muscle, and muscle mass from Fmax, lMopt and specific tension.

The fractions are those Uchida et al. (2016, PLoS ONE 11(3): e0150378, after Johnson et al.
1973) give for the gait2392 muscles, as listed by Falisse et al. (2019, 3dpredictsim
``getSlowTwitchRatios.m``); 0.5 where no data exist (OpenSim's default). The lumped muscles of
gait10dof18musc take the mean over the gait2392 muscles they stand for. A name matches with its side
suffix (``_r``, ``_l``) removed.
"""

from __future__ import annotations

import re

#: Density of mammalian muscle (kg/m^3): Ward and Lieber (2005), OpenSim's default.
MUSCLE_DENSITY = 1059.7
#: Fraction of slow-twitch fibers where the literature gives none (OpenSim's default).
DEFAULT_SLOW_TWITCH = 0.5

_GAIT2392 = {
    "glut_med1": 0.55, "glut_med2": 0.55, "glut_med3": 0.55, "glut_min1": 0.55, "glut_min2": 0.55,
    "glut_min3": 0.55, "semimem": 0.4925, "semiten": 0.425, "bifemlh": 0.5425, "bifemsh": 0.529,
    "sar": 0.50, "add_mag1": 0.552, "add_mag2": 0.552, "add_mag3": 0.552, "tfl": 0.50, "pect": 0.50,
    "grac": 0.50, "glut_max1": 0.55, "glut_max2": 0.55, "glut_max3": 0.55, "iliacus": 0.50, "psoas": 0.50,
    "quad_fem": 0.50, "gem": 0.50, "peri": 0.50, "rect_fem": 0.3865, "vas_med": 0.503, "vas_int": 0.543,
    "vas_lat": 0.455, "med_gas": 0.566, "lat_gas": 0.507, "soleus": 0.803, "tib_post": 0.60,
    "flex_dig": 0.60, "flex_hal": 0.60, "tib_ant": 0.70, "per_brev": 0.60, "per_long": 0.60, "per_tert": 0.75,
    "ext_dig": 0.75, "ext_hal": 0.75, "ercspn": 0.60, "intobl": 0.56, "extobl": 0.58, "add_long": 0.50,
    "add_brev": 0.50,
}
#: gait10dof18musc's lumped muscles: the mean of the gait2392 muscles each one lumps.
_LUMPED = {
    "hamstrings": ("semimem", "semiten", "bifemlh"), "glut_max": ("glut_max1", "glut_max2", "glut_max3"),
    "iliopsoas": ("iliacus", "psoas"), "vasti": ("vas_med", "vas_int", "vas_lat"),
    "gastroc": ("med_gas", "lat_gas"),
}
#: Slow-twitch fraction per muscle name without side suffix.
SLOW_TWITCH_FRACTIONS: dict[str, float] = {
    **_GAIT2392, **{name: round(sum(_GAIT2392[p] for p in parts) / len(parts), 4) for name, parts in _LUMPED.items()},
}
_SIDE = re.compile(r"_(r|l)$")


def default_slow_twitch(muscle: str) -> float:
    """The literature fraction of slow-twitch fibers of a muscle (by name, side suffix dropped), else 0.5."""
    return SLOW_TWITCH_FRACTIONS.get(_SIDE.sub("", muscle), DEFAULT_SLOW_TWITCH)


def muscle_mass(max_isometric_force: float, optimal_fiber_length: float, specific_tension: float) -> float:
    """Muscle mass (kg) = PCSA * density * lMopt, PCSA = Fmax / specific tension (as OpenSim's probes)."""
    return max_isometric_force / specific_tension * MUSCLE_DENSITY * optimal_fiber_length
