"""The methods and their typed settings: one frozen dataclass per method family, every option declared once.

``settings_for(method, options)`` checks a request's raw options into the settings of its method
(defaults filled in, values checked, unknown keys refused with the key named); the solver reads
attributes, never dict keys, and the family of a method is its settings class (``isinstance``).
``to_dict()`` is the normalized form a result reports and the service stores with a job; it reads
back through ``settings_for`` unchanged.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Mapping

from .errors import ProblemError
from .limits import MAX_MESH_INTERVALS, MAX_NODES
from .options import describe, from_options, option, to_options

if TYPE_CHECKING:  # the numerics load only when a solve needs them: the CLI parses its arguments without them
    from ..numerics.collocation import Transcription
    from .formulations import Formulation

STATIC = "static"
DYNAMIC_FORMULATIONS = (
    "fiber-length-explicit",
    "tendon-force-explicit",
    "fiber-length-implicit",
    "tendon-force-implicit",
)
PARAMETER_OPTIMIZATION = "parameter-optimization"
METHODS = (STATIC, *DYNAMIC_FORMULATIONS, PARAMETER_OPTIMIZATION)

TRANSCRIPTIONS = ("radau", "hermite-simpson", "trapezoidal")
#: The muscle energy models a result can report (see :mod:`solver.analysis.metabolics`).
METABOLIC_MODELS = ("bhargava2004", "umberger2010", "uchida2016")
#: Specific tension of mammalian muscle (Pa), OpenSim's default for the muscle mass.
DEFAULT_SPECIFIC_TENSION = 0.25e6
LINEAR_SOLVERS = ("mumps", "ma27")


@functools.cache
def hsl_available() -> bool:
    """Whether HSL's library (for ma27) can be found; MUMPS ships in the CasADi wheel."""
    import ctypes.util

    return any(ctypes.util.find_library(name) for name in ("hsl", "coinhsl"))


@dataclass(frozen=True)
class MethodSettings:
    """The settings of one solve: the method's name plus its options (subclasses declare them)."""

    method: str = ""

    def __post_init__(self) -> None:
        """Checks across options (each settings class adds its own, after its bases')."""

    def to_dict(self) -> dict[str, Any]:
        """Every option, defaults included (JSON-ready)."""
        return to_options(self)


@dataclass(frozen=True)
class SolverOptions(MethodSettings):
    """IPOPT's stopping rules and linear solver."""

    tolerance: float = option(1e-6, "float", minimum=1e-14, maximum=1e-1,
                              help="IPOPT's tol on the scaled NLP; tighten it when comparing solutions closely")
    max_iterations: int = option(3000, "int", minimum=1, maximum=100_000, help="IPOPT's max_iter")
    max_wall_time: float | None = option(None, "optional-float", minimum=0.01, maximum=7 * 24 * 3600.0,
                                         help="time limit of the solve in seconds (none: no limit)")
    linear_solver: str = option("mumps", "choice", choices=LINEAR_SOLVERS,
                                help="IPOPT's linear solver (ma27 only where an HSL library is installed)")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.linear_solver == "ma27" and not hsl_available():
            raise ProblemError("options.linear_solver", "ma27 needs HSL's library (libhsl or libcoinhsl), which "
                                                        "this machine does not have; use mumps")


@dataclass(frozen=True)
class RedundancyOptions(MethodSettings):
    """How muscles and reserves share the joint torques."""

    passive_fiber_forces: bool = option(True, "bool",
                                        help="include passive fiber forces; false ignores them, as Moco's "
                                             "ModOpIgnorePassiveFiberForcesDGF does, for generic models that "
                                             "over-stretch some fibers")
    reserve_weight: float = option(1000.0, "float", minimum=0.0, maximum=1e9,
                                   help="weight w of the reserve penalty w * sum (R_d / reserve_scale)^2")
    reserve_scale: float = option(1.0, "float", minimum=1e-6, maximum=1e6, help="reserve torque scale (N*m)")
    tendon_stiffness: float | None = option(None, "optional-float", minimum=1.0, maximum=1e3,
                                            help="kT for every muscle (none: each muscle's own value, default 35)")


@dataclass(frozen=True)
class ActivationOptions(MethodSettings):
    """The activation dynamics of De Groote et al. (2016)."""

    activation_time_constant: float = option(0.01, "float", minimum=1e-4, maximum=1.0, help="tau_a (s)")
    deactivation_time_constant: float = option(0.04, "float", minimum=1e-4, maximum=1.0, help="tau_d (s)")
    activation_smoothing: float = option(0.1, "float", minimum=1e-6, maximum=1e3,
                                         help="b in f = 0.5 tanh(b (e - a)) of the activation dynamics")


@dataclass(frozen=True)
class TrackingOptions(MethodSettings):
    """How measured EMG and ultrasound fiber lengths enter the solve (see :mod:`solver.methods.tracking`)."""

    emg_weight: float = option(0.0, "float", minimum=0.0, maximum=1e6,
                               help="weight of the EMG tracking term emg_weight * sum_m (e_m - s_m EMG_m)^2 over the "
                                    "muscles the problem's emg block drives (a weight of 1 weighs as much as their "
                                    "effort; 0: EMG does not enter the solve, its fit is still reported)")
    emg_band: float | None = option(None, "optional-float", minimum=0.0, maximum=1.0,
                                    help="bound |e_m - s_m EMG_m| <= band at every point (0: EMG-driven muscles; "
                                         "none: no bound)")
    emg_scale_min: float = option(0.01, "float", minimum=1e-6, maximum=1e3,
                                  help="lower bound of each EMG-driven muscle's scale factor s_m")
    emg_scale_max: float = option(5.0, "float", minimum=1e-6, maximum=1e3,
                                  help="upper bound of each EMG-driven muscle's scale factor s_m")
    emg_normalize: bool = option(False, "bool",
                                 help="divide each EMG channel by its peak before scaling (for envelopes in volts)")
    emg_delay: float = option(0.0, "float", minimum=0.0, maximum=0.2,
                              help="electromechanical delay (s): the excitation at t follows the EMG at t - delay")
    ultrasound_weight: float = option(0.0, "float", minimum=0.0, maximum=1e6,
                                      help="weight of the fiber-length tracking term sum_u ((lM_u - lM_meas,u) / "
                                           "lMopt_u)^2 over the problem's ultrasound muscles (0: reported only)")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.emg_scale_min > self.emg_scale_max:
            raise ProblemError("options.emg_scale_min", f"must be at most emg_scale_max ({self.emg_scale_max:g}), "
                                                        f"got {self.emg_scale_min:g}")


@dataclass(frozen=True)
class AnalysisOptions(MethodSettings):
    """What is computed from the solution after the solve: muscle energy and joint loads."""

    metabolics: tuple[str, ...] = option(("bhargava2004",), "choice-list", choices=METABOLIC_MODELS,
                                         help="muscle energy models evaluated on the solution (rate per muscle over "
                                              "time, mean rate, energy over the window): bhargava2004, "
                                              "umberger2010, uchida2016, or none")
    body_mass: float | None = option(None, "optional-float", minimum=1.0, maximum=1000.0,
                                     help="body mass (kg) for rates per kilogram (none: the problem's "
                                          "metadata.body_mass, which mrs import records from the model)")
    specific_tension: float = option(DEFAULT_SPECIFIC_TENSION, "float", minimum=1e4, maximum=1e7,
                                     help="specific tension (Pa) that sizes each muscle's mass "
                                          "m = Fmax / sigma * density * lMopt")
    muscle_specific_tension: tuple[tuple[str, float], ...] = option(
        (), "name-map", minimum=1e4, maximum=1e7, help="{muscle: specific tension (Pa)} overriding specific_tension")
    slow_twitch_fraction: tuple[tuple[str, float], ...] = option(
        (), "name-map", minimum=0.0, maximum=1.0,
        help="{muscle: fraction of slow-twitch fibers} overriding the literature defaults (README)")
    joint_loads: tuple[str, ...] = option((), "name-list",
                                          help="joints whose reaction loads OpenSim's JointReaction analysis "
                                               "reports (imported jobs with --grf and --external-loads only)")


@dataclass(frozen=True)
class StaticSettings(SolverOptions, RedundancyOptions, TrackingOptions, AnalysisOptions):
    """Static optimization: per frame, rigid tendon."""

    family: ClassVar[str] = "static"

    mesh_intervals: int | None = option(None, "optional-int", minimum=1, maximum=MAX_MESH_INTERVALS,
                                        help="none: solve at the data frames; N: at N+1 evenly spaced points")
    tolerance: float = option(1e-8, "float", minimum=1e-14, maximum=1e-1, help="IPOPT's tol")


_FIBER_VELOCITY_HELP = ("weight w_v of w_v * sum_m vM~^2 in the cost integrand (compliant tendons): a small penalty "
                        "on normalized fiber velocity that removes near-flat directions of the NLP; on by default "
                        "where vM~ is a control, off where it inverts the force-velocity curve (explicit "
                        "formulations), whose tails make the penalty's curvature explode far from the optimum")


@dataclass(frozen=True)
class DynamicSettings(SolverOptions, RedundancyOptions, ActivationOptions, TrackingOptions, AnalysisOptions):
    """Direct collocation in one of the four formulations of De Groote et al. (2016)."""

    family: ClassVar[str] = "dynamic"

    mesh_intervals: int = option(200, "int", minimum=2, maximum=MAX_MESH_INTERVALS,
                                 help="number of collocation mesh intervals")
    transcription: str = option("radau", "choice", choices=TRANSCRIPTIONS,
                                help="collocation scheme: radau (Radau IIA, 3rd order, stiffly accurate; the fastest "
                                     "on large models), hermite-simpson (4th order, Moco's default; the smallest mesh "
                                     "error) or trapezoidal (2nd order)")
    tendon: str = option("compliant", "choice", choices=("compliant", "rigid"), help="tendon model")
    initial_guess: str = option("static", "choice", choices=("static", "constant"),
                                help="static: from the static-optimization solution; constant: a = e = 0.1, "
                                     "isometric fibers (to check that the optimum does not depend on the guess)")
    fiber_velocity_weight: float = option(1e-3, "float", minimum=0.0, maximum=1e3, help=_FIBER_VELOCITY_HELP)
    min_activation: float = option(0.01, "float", minimum=0.0, maximum=0.5,
                                   help="lower bound of a in every formulation (explicit ones divide by a, so they "
                                        "need >= 0.001); one bound for all keeps the four equivalent")
    split_independent_groups: bool = option(True, "bool",
                                            help="solve groups of dofs and muscles that share no muscle (both legs) "
                                                 "one after the other: the same optimum, smaller NLPs")
    initial_activation: str = option("static", "choice", choices=("static", "free"),
                                     help="static: a(t0) pinned to the static-optimization activation; free: a(t0) "
                                          "free")

    @property
    def formulation(self) -> Formulation:
        """The contraction dynamics of this method and tendon model."""
        from .formulations import make_formulation

        return make_formulation(self.method, self.tendon)

    @property
    def scheme(self) -> type[Transcription]:
        """The transcription class of the ``transcription`` option."""
        from ..numerics.collocation import SCHEMES

        return SCHEMES[self.transcription]


@dataclass(frozen=True)
class ExplicitDynamicSettings(DynamicSettings):
    """The explicit formulations: they divide by the activation, and their default has no velocity penalty."""

    fiber_velocity_weight: float = option(0.0, "float", minimum=0.0, maximum=1e3, help=_FIBER_VELOCITY_HELP)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.min_activation < 1e-3:
            raise ProblemError("options.min_activation", f"must be at least 0.001 for {self.method!r}: explicit "
                                                         "formulations divide by the activation")


@dataclass(frozen=True)
class PlanarLegSettings(SolverOptions, ActivationOptions, AnalysisOptions):
    """Inverse-dynamics parameter optimization of the planar leg (rigid tendons)."""

    family: ClassVar[str] = "planar_leg"

    coordinates: str = option("generalized", "choice", choices=("generalized", "natural"),
                              help="multibody coordinates of the planar leg")
    cost: str = option("mechanical-energy", "choice", choices=("mechanical-energy", "activations-squared",
                                                               "forces-squared"), help="objective")
    activation_dynamics: bool = option(False, "bool", help="bound excitations (inverted activation dynamics)")
    nodes: int = option(61, "int", minimum=3, maximum=MAX_NODES, help="number of time nodes")
    initial_guess: str = option("static", "choice", choices=("static", "zero"), help="initial guess")
    tolerance: float = option(1e-10, "float", minimum=1e-14, maximum=1e-1,
                              help="IPOPT's tol; the energy minimizer is weakly determined, so a loose tolerance "
                                   "leaves the forces far from it")


Settings = MethodSettings
#: The settings class of every method.
SETTINGS_CLASSES: dict[str, type[MethodSettings]] = {
    STATIC: StaticSettings,
    **{name: ExplicitDynamicSettings if name.endswith("-explicit") else DynamicSettings
       for name in DYNAMIC_FORMULATIONS},
    PARAMETER_OPTIMIZATION: PlanarLegSettings,
}


def check_method(method: Any) -> str:
    """The method name, or a ProblemError listing the known ones."""
    if method not in METHODS:
        raise ProblemError("method", f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    return method


def settings_for(method: str, options: Mapping[str, Any] | None = None) -> MethodSettings:
    """The checked settings of ``method`` from raw options (defaults filled in); ProblemError naming the field."""
    check_method(method)
    return from_options(SETTINGS_CLASSES[method], options, method, method=method)


def describe_options() -> dict[str, dict[str, dict[str, Any]]]:
    """Every option of every method as plain data (``GET /methods``, the CLI's flags)."""
    return {method: describe(cls) for method, cls in SETTINGS_CLASSES.items()}
