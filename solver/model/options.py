"""Method names and their options: defaults, allowed values and one checker.

Every option a method accepts is declared once here (``OPTION_SPECS``); ``check_options``
fills in defaults and rejects unknown keys or bad values with a :class:`ProblemError`
naming ``options.<key>``. The normalized dict is what results report as ``settings``.
"""

from __future__ import annotations

import ctypes.util
import difflib
import math
from dataclasses import dataclass
from typing import Any, Mapping

from .problem import ProblemError

STATIC = "static"
DYNAMIC_FORMULATIONS = (
    "fiber-length-explicit",
    "tendon-force-explicit",
    "fiber-length-implicit",
    "tendon-force-implicit",
)
PARAMETER_OPTIMIZATION = "parameter-optimization"
METHODS = (STATIC, *DYNAMIC_FORMULATIONS, PARAMETER_OPTIMIZATION)

MAX_MESH_INTERVALS = 5000
MAX_NODES = 2000


def _linear_solvers() -> tuple[str, ...]:
    """MUMPS ships in the CasADi wheel; HSL's ma27 is offered only when its library can be found."""
    hsl = any(ctypes.util.find_library(name) for name in ("hsl", "coinhsl"))
    return ("mumps", "ma27") if hsl else ("mumps",)


LINEAR_SOLVERS = _linear_solvers()


@dataclass(frozen=True)
class OptionSpec:
    """One option: its default, its kind and what values it may take."""

    default: Any
    kind: str  # "int", "float", "choice", "bool", "optional-float"
    choices: tuple[Any, ...] = ()
    minimum: float | None = None
    maximum: float | None = None
    help: str = ""


_SOLVER_SPECS: dict[str, OptionSpec] = {
    "tolerance": OptionSpec(1e-6, "float", minimum=1e-14, maximum=1e-1,
                            help="IPOPT tol (scaled NLP); the objective is within ~0.01% of the tight optimum at 1e-6"),
    "max_iterations": OptionSpec(3000, "int", minimum=1, maximum=100_000, help="IPOPT max_iter"),
    "max_wall_time": OptionSpec(None, "optional-float", minimum=0.01, maximum=7 * 24 * 3600.0,
                                help="IPOPT max_wall_time in seconds (none: no limit)"),
    "linear_solver": OptionSpec("mumps", "choice", LINEAR_SOLVERS,
                                help="IPOPT linear solver (ma27 only where an HSL library is installed)"),
}

_MUSCLE_SPECS: dict[str, OptionSpec] = {
    "activation_time_constant": OptionSpec(0.01, "float", minimum=1e-4, maximum=1.0, help="tau_a (s)"),
    "deactivation_time_constant": OptionSpec(0.04, "float", minimum=1e-4, maximum=1.0, help="tau_d (s)"),
    "activation_smoothing": OptionSpec(0.1, "float", minimum=1e-6, maximum=1e3,
                                       help="b in f = 0.5 tanh(b (e - a)) of the activation dynamics"),
    "tendon_stiffness": OptionSpec(None, "optional-float", minimum=1.0, maximum=1e3,
                                   help="kT for every muscle (none: per-muscle value from the problem, default 35)"),
}

_REDUNDANCY_SPECS: dict[str, OptionSpec] = {
    "passive_fiber_forces": OptionSpec(True, "bool",
                                       help="include passive fiber forces (false: ignore them, as Moco's "
                                            "ModOpIgnorePassiveFiberForcesDGF; generic models often over-stretch "
                                            "some fibers)"),
    "reserve_weight": OptionSpec(1000.0, "float", minimum=0.0, maximum=1e9,
                                 help="weight w of the reserve penalty w * sum (R_d / reserve_scale)^2"),
    "reserve_scale": OptionSpec(1.0, "float", minimum=1e-6, maximum=1e6, help="reserve torque scale (N*m)"),
}

def _fiber_velocity_weight(method: str) -> OptionSpec:
    """The fiber-velocity penalty: on by default where vM~ is a control or a rational function of one.

    In the explicit formulations vM~ comes from inverting the force-velocity curve, whose exponential
    tails give the penalty an exploding curvature far from the optimum (from the constant guess on
    gait2392, fiber-length-explicit stalled at 20-60 s per iteration); there it is off by default.
    """
    implicit = method.endswith("-implicit")
    return OptionSpec(1e-3 if implicit else 0.0, "float", minimum=0.0, maximum=1e3,
                      help="weight w_v of w_v * sum_m vM~^2 in the cost integrand (compliant tendons): a small "
                           "penalty on normalized fiber velocity that removes near-flat directions of the NLP (on "
                           "43 muscles it cuts IPOPT's iterations from 71 to 26 for a +0.04% objective); default "
                           "1e-3 for the implicit formulations, 0 for the explicit ones (their vM~ inverts the "
                           "force-velocity curve, and the penalty's curvature then explodes far from the optimum)")


OPTION_SPECS: dict[str, dict[str, OptionSpec]] = {
    STATIC: {
        **_REDUNDANCY_SPECS,
        "tendon_stiffness": _MUSCLE_SPECS["tendon_stiffness"],
        "tolerance": OptionSpec(1e-8, "float", minimum=1e-14, maximum=1e-1, help="IPOPT tol"),
        "max_iterations": _SOLVER_SPECS["max_iterations"],
        "max_wall_time": _SOLVER_SPECS["max_wall_time"],
        "linear_solver": _SOLVER_SPECS["linear_solver"],
        "mesh_intervals": OptionSpec(None, "optional-int", minimum=1, maximum=MAX_MESH_INTERVALS,
                                     help="none: solve at the data frames; N: at N+1 evenly spaced mesh points"),
    },
    **{
        name: {
            "mesh_intervals": OptionSpec(200, "int", minimum=2, maximum=MAX_MESH_INTERVALS,
                                         help="number of collocation mesh intervals"),
            "transcription": OptionSpec("radau", "choice", ("radau", "hermite-simpson", "trapezoidal"),
                                        help="collocation scheme: radau (Radau IIA, 3rd order, stiffly accurate, "
                                             "default: 1.5-1.8x faster on 43-86 muscles), hermite-simpson (4th "
                                             "order, Moco's default, about 0.6x radau's mesh error) or trapezoidal "
                                             "(2nd order, about 4x radau's mesh error)"),
            "tendon": OptionSpec("compliant", "choice", ("compliant", "rigid"), help="tendon model"),
            "initial_guess": OptionSpec("static", "choice", ("static", "constant"),
                                        help="static: from the static-optimization solution; constant: a = e = 0.1, isometric fibers"),
            "fiber_velocity_weight": _fiber_velocity_weight(name),
            "min_activation": OptionSpec(0.01, "float", minimum=0.0, maximum=0.5,
                                         help="lower bound of a for every formulation (explicit ones divide by a, so "
                                              "they need >= 0.001); one bound for all keeps the four equivalent"),
            "split_independent_groups": OptionSpec(True, "bool",
                                                   help="solve groups of dofs and muscles that share no muscle (both "
                                                        "legs) one after the other: the same optimum, 15-20% faster "
                                                        "on both legs of gait2392"),
            "initial_activation": OptionSpec("static", "choice", ("static", "free"),
                                             help="static: a(t0) pinned to the static-optimization activation; free: a(t0) free"),
            **_MUSCLE_SPECS,
            **_REDUNDANCY_SPECS,
            **_SOLVER_SPECS,
        }
        for name in DYNAMIC_FORMULATIONS
    },
    PARAMETER_OPTIMIZATION: {
        "coordinates": OptionSpec("generalized", "choice", ("generalized", "natural"),
                                  help="multibody coordinates of the planar leg"),
        "cost": OptionSpec("mechanical-energy", "choice",
                           ("mechanical-energy", "activations-squared", "forces-squared"), help="objective"),
        "activation_dynamics": OptionSpec(False, "bool", help="bound excitations (inverted activation dynamics)"),
        "nodes": OptionSpec(61, "int", minimum=3, maximum=MAX_NODES, help="number of time nodes"),
        "initial_guess": OptionSpec("static", "choice", ("static", "zero"), help="initial guess"),
        **{k: v for k, v in _MUSCLE_SPECS.items() if k != "tendon_stiffness"},  # rigid tendon: no effect
        **_SOLVER_SPECS,
        "tolerance": OptionSpec(1e-10, "float", minimum=1e-14, maximum=1e-1,
                                help="IPOPT tol; the energy minimizer is weakly determined (1e-6 leaves forces "
                                     "~2% Fmax off, 1e-10 costs ~0.1 s more)"),
    },
}


def check_method(method: Any) -> str:
    """The method name, or a ProblemError listing the known ones."""
    if method not in METHODS:
        raise ProblemError("method", f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    return method


def _check_value(key: str, spec: OptionSpec, value: Any) -> Any:
    field = f"options.{key}"
    kind = spec.kind
    if kind.startswith("optional-"):
        if value is None:
            return None
        kind = kind.removeprefix("optional-")
    if kind == "choice":
        if value not in spec.choices:
            raise ProblemError(field, f"must be one of {', '.join(map(str, spec.choices))}; got {value!r}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ProblemError(field, f"must be true or false, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProblemError(field, f"must be a number, got {value!r}")
    if kind == "int":
        if isinstance(value, float) and not value.is_integer():
            raise ProblemError(field, f"must be a whole number, got {value!r}")
        value = int(value)
    else:
        value = float(value)
        if not math.isfinite(value):
            raise ProblemError(field, "must be a finite number")
    if spec.minimum is not None and value < spec.minimum:
        raise ProblemError(field, f"must be at least {spec.minimum:g}, got {value:g}")
    if spec.maximum is not None and value > spec.maximum:
        raise ProblemError(field, f"must be at most {spec.maximum:g}, got {value:g}")
    return value


def check_options(method: str, options: Mapping[str, Any] | None) -> dict[str, Any]:
    """Defaults filled in, every value checked; unknown keys are an error naming the key."""
    check_method(method)
    if options is not None and not isinstance(options, Mapping):
        raise ProblemError("options", "must be an object")
    options = dict(options or {})
    specs = OPTION_SPECS[method]
    for key in options:
        if key not in specs:
            hint = difflib.get_close_matches(str(key), specs, n=1)
            raise ProblemError(f"options.{key}",
                               (f"did you mean {hint[0]!r}? " if hint else "")
                               + f"is not an option of {method!r}; known options: {', '.join(sorted(specs))}")
    settings = {key: _check_value(key, spec, options.get(key, spec.default)) for key, spec in specs.items()}
    if method.endswith("-explicit") and settings["min_activation"] < 1e-3:
        raise ProblemError("options.min_activation",
                           f"must be at least 0.001 for {method!r}: explicit formulations divide by the activation")
    return settings


def describe_options() -> dict[str, dict[str, dict[str, Any]]]:
    """All options per method as plain data (for docs and `mrs` help)."""
    return {
        method: {
            key: {"default": s.default, "kind": s.kind, **({"choices": list(s.choices)} if s.choices else {}),
                  **({"minimum": s.minimum} if s.minimum is not None else {}),
                  **({"maximum": s.maximum} if s.maximum is not None else {}), "help": s.help}
            for key, s in specs.items()
        }
        for method, specs in OPTION_SPECS.items()
    }
