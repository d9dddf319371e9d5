"""The parameter optimization of the planar leg as a CasADi NLP (one block of variables per node).

Decision vector (node-major, K nodes, M muscles): ``x = [x_0, ..., x_{K-1}]`` with

    generalized: x_k = (F_x / W, F_y / W, F_1 / Fmax_1, ..., F_M / Fmax_M)        (2 + M)
    natural:     x_k = (lambda_1 / W, ..., lambda_5 / W, F_1 / Fmax_1, ...)      (5 + M)

(W the leg weight). :meth:`ParameterNLP.decode` is the one place that unpacks it. Equality
constraints, linear in x, one block per node (divided by W):

    generalized (5 rows): Q_ID(q, q', q'') - (F_x, F_y, B_g^T R F) = 0
    natural     (8 rows): M q'' - f - B(q)^T R F + C(q)^T lambda = 0

with R [3, M] the file's moment arms at the node. Rigid tendon: fiber state from the kinematics,
so the activation ``a = (F / (Fmax cos alpha) - fpas) / (fact fv)`` is affine in F and
``0 <= a <= 1`` are simple bounds on F. With activation dynamics, the excitation that produces
``a`` and ``da/dt`` must lie in [0, 1]; da/dt is the 3-point finite difference of the node
values (central inside, second-order one-sided at the ends). Because ``da/dt = g(e, a)`` of the
seed dynamics increases with e (checked in the tests), ``0 <= e <= 1`` is imposed exactly as

    0 <= s = (da/dt - g(0, a)) / (g(1, a) - g(0, a)) <= 1        (one row per muscle and node)

without inverting the dynamics inside the NLP. Costs, time integrals by the trapezoidal rule:

    mechanical-energy:    sum_k w_k sum_m (sqrt((F v_MT)^2 + eps^2) - eps),  eps = POWER_SMOOTHING = 1e-3 W (J)
    activations-squared:  sum_k w_k sum_m a^2   (s)
    forces-squared:       sum_k w_k sum_m (F / Fmax)^2   (s)

The smoothed energy lies within ``eps * M * duration`` below the exact integral of |F v_MT|.
IPOPT sees the objective divided by :attr:`ParameterNLP.objective_scale` (the shared convention
of :func:`solver.ipopt.solve_nlp`: cost = f * objective_scale; 1 for the energy in J, duration / 1e4
for the two dimensionless costs, whose gradients are otherwise ~1e-2 and leave the forces inexact
by ~1e-4 Fmax at tolerance 1e-6). IPOPT runs with a small monotone barrier, ``IPOPT_EXTRA``.

The exact energy (|P| unsmoothed) is piecewise linear in the forces and its minimizer is not
unique: any force distribution among the shortening muscles that balances the torques costs
the same, since sum_m F_m v_MT,m = -q'.tau is fixed. The smoothing makes the minimizer unique
(strictly convex cost), but weakly determined: at IPOPT tol 1e-6 the forces are ~2% Fmax from
the tight (1e-10) solution although the cost agrees to 1e-6; see :mod:`solver.planar_leg.optima`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ...model import muscle as mm
from ...model.muscle_set import MuscleSet
from ...model.settings import PlanarLegSettings
from ...numerics.ipopt import IpoptOutcome, solve_nlp
from ...numerics.progress import ProgressCallback
from .data import NodeData
from .model import JOINT_TO_SEGMENT, GeneralizedModel, LegGeometry
from .natural import NaturalModel

#: eps (W) of the smoothed |power| sqrt(P^2 + eps^2) - eps.
POWER_SMOOTHING = 1e-3
COST_UNITS = {"mechanical-energy": "J", "activations-squared": "s", "forces-squared": "s"}
#: IPOPT options over the shared ones: IPOPT's own monotone barrier, started at 1e-3 instead of 0.1.
#: On the near-linear energy cost, with activation dynamics from the static guess at tol 1e-10, this
#: takes 397 iterations where mu_init 0.1 takes 1159 and the shared adaptive strategy 2327 (566 vs
#: 151 from the zero guess); it changes nothing measurable for the quadratic costs. The shared
#: constr_viol_tol (tol / 100) also caps IPOPT's bound relaxation (1e-8 by default), so at tol 1e-10
#: 0 <= a <= 1 holds to 1e-12: the costs are 1e-7 to 4e-7 (relative) above IPOPT's default settings'.
IPOPT_EXTRA: dict[str, Any] = {"mu_strategy": "monotone", "mu_init": 1e-3}


@dataclass(frozen=True)
class MuscleState:
    """Rigid-tendon fiber state at the nodes and the affine map a = slope * F/Fmax + offset; [K, M]."""

    norm_fiber_length: np.ndarray
    norm_fiber_velocity: np.ndarray
    cos_alpha: np.ndarray
    slope: np.ndarray
    offset: np.ndarray

    def activation(self, norm_force: np.ndarray) -> np.ndarray:
        return self.slope * norm_force + self.offset

    def force_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """F/Fmax at a = 0 and a = 1."""
        return -self.offset / self.slope, (1.0 - self.offset) / self.slope


def muscle_state(nodes: NodeData, muscles: MuscleSet) -> MuscleState:
    """Fiber length, velocity and pennation from the muscle-tendon kinematics (rigid tendon).

    The node arrays are [K, M], so the muscle set's [M, 1] columns enter as [1, M] rows.
    """
    sin_alpha0 = muscles.sin_alpha0.T
    length, velocity, cos_alpha = mm.rigid_tendon_state(
        nodes.muscle_tendon_lengths, nodes.muscle_tendon_velocities, muscles.optimal_fiber_length.T,
        muscles.tendon_slack_length.T, sin_alpha0, muscles.max_contraction_velocity.T)
    offset = mm.activation_from_force(0.0, length, velocity, sin_alpha0)
    slope = mm.activation_from_force(1.0, length, velocity, sin_alpha0) - offset
    return MuscleState(length, velocity, cos_alpha, slope, offset)


def derivative_matrix(time: np.ndarray) -> np.ndarray:
    """D [K, K] with D a = da/dt at the nodes (3-point finite differences, uniform nodes)."""
    k, h = time.size, float(time[1] - time[0])
    d = np.zeros((k, k))
    for i in range(1, k - 1):
        d[i, i - 1], d[i, i + 1] = -0.5 / h, 0.5 / h
    d[0, :3] = np.array([-1.5, 2.0, -0.5]) / h
    d[-1, -3:] = np.array([0.5, -2.0, 1.5]) / h
    return d


class ParameterNLP:
    """The NLP of one coordinate system, cost and activation-dynamics choice on given nodes."""

    def __init__(self, nodes: NodeData, geometry: LegGeometry, muscles: MuscleSet,
                 coordinates: str, cost: str, activation_dynamics: bool = False,
                 tau_a: float = mm.ACTIVATION_TIME_CONSTANT, tau_d: float = mm.DEACTIVATION_TIME_CONSTANT,
                 smoothing: float = mm.ACTIVATION_SMOOTHING,
                 natural_kinematics: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """``natural_kinematics`` (positions, accelerations [K, 8]) replaces the natural coordinates derived
        from the generalized ones; only for experiments (e.g. the measured joint centres, which do not keep
        the thigh length constant, so the two systems then describe different motions)."""
        if coordinates not in ("generalized", "natural"):
            raise ValueError(f"unknown coordinates {coordinates!r}")
        if cost not in COST_UNITS:
            raise ValueError(f"unknown cost {cost!r}")
        self.nodes, self.geometry, self.muscles = nodes, geometry, muscles
        self.coordinates, self.cost, self.activation_dynamics = coordinates, cost, activation_dynamics
        self.tau_a, self.tau_d, self.smoothing = tau_a, tau_d, smoothing
        self.n_nodes, self.n_muscles = nodes.n_nodes, muscles.size
        self.n_extra = 2 if coordinates == "generalized" else 5
        self.block = self.n_extra + self.n_muscles
        self.n_variables = self.n_nodes * self.block
        self.n_equations = self.n_nodes * (5 if coordinates == "generalized" else 8)
        #: The equations, and with activation dynamics one excitation-bound row per muscle and node.
        self.n_constraints = self.n_equations + (self.n_nodes * self.n_muscles if activation_dynamics else 0)
        self.weight = geometry.weight
        duration = float(nodes.time[-1] - nodes.time[0])
        self.objective_scale = 1.0 if cost == "mechanical-energy" else duration / 1e4
        self.max_force = muscles.max_isometric_force.ravel()  # [M], against [K, M] node arrays
        self.state = muscle_state(nodes, muscles)
        self.generalized = GeneralizedModel(geometry)
        self.natural = NaturalModel(geometry) if coordinates == "natural" else None
        self._q_nat = self._qdd_nat = None
        if self.natural is not None:
            self._q_nat, _, self._qdd_nat = self.generalized.natural_coordinates(nodes.q, nodes.qd, nodes.qdd)
            if natural_kinematics is not None:
                self._q_nat, self._qdd_nat = (np.asarray(a, float) for a in natural_kinematics)

    # --- layout ---------------------------------------------------------------------------------

    def decode(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(constraint forces [K, 2 or 5] in N, muscle forces [K, M] in N) from the decision vector."""
        blocks = np.asarray(x, float).reshape(self.n_nodes, self.block)
        return blocks[:, :self.n_extra] * self.weight, blocks[:, self.n_extra:] * self.max_force

    def encode(self, extra: np.ndarray, forces: np.ndarray) -> np.ndarray:
        return np.hstack([extra / self.weight, forces / self.max_force]).ravel()

    # --- physics --------------------------------------------------------------------------------

    def inverse_dynamics(self) -> tuple[np.ndarray, np.ndarray]:
        """(constraint forces [K, n_extra] N, joint torques [K, 3] N*m) of this coordinate system."""
        if self.natural is None:
            return self.generalized.inverse_dynamics(self.nodes.q, self.nodes.qd, self.nodes.qdd)
        return self.natural.inverse_dynamics(self._q_nat, self._qdd_nat)

    def _equations(self, extra: ca.SX, norm_forces: ca.SX, k: int) -> ca.SX:
        """Equation rows of node k divided by W (linear in the node's variables)."""
        torque_map = self.nodes.moment_arms[k] * self.max_force / self.weight  # [3, M], per unit of x_F
        if self.natural is None:
            q, qd, qdd = self.nodes.q[k], self.nodes.qd[k], self.nodes.qdd[k]
            generalized = np.asarray(self.generalized.generalized_forces(q, qd, qdd)).ravel() / self.weight
            joint_rows = generalized[2:] - ca.DM(JOINT_TO_SEGMENT @ torque_map) @ norm_forces
            return ca.vertcat(generalized[:2] - extra, joint_rows)
        q, qdd = self._q_nat[k], self._qdd_nat[k]
        nat = self.natural
        inertial = (nat.mass_matrix @ qdd - nat.gravity_forces) / self.weight
        b, c = nat.torque_jacobian(q), nat.constraint_jacobian(q)
        return inertial - ca.DM(b.T @ torque_map) @ norm_forces + ca.DM(c.T) @ extra

    def activation_rate_bounds(self, activation: np.ndarray | ca.SX, excitation: float) -> np.ndarray | ca.SX:
        return mm.activation_derivative(excitation, activation, self.tau_a, self.tau_d, self.smoothing)

    def build(self) -> tuple[dict, dict]:
        """The CasADi nlp dict and its bounds (lbx, ubx, lbg, ubg)."""
        x = ca.SX.sym("x", self.n_variables)
        blocks = ca.reshape(x, self.block, self.n_nodes)  # column k = node k
        weights = self.nodes.quadrature_weights
        low, high = self.state.force_bounds()
        rows, objective = [], 0
        norm_forces = blocks[self.n_extra:, :]  # [M, K]
        for k in range(self.n_nodes):
            rows.append(self._equations(blocks[:self.n_extra, k], norm_forces[:, k], k))
        act = ca.DM(self.state.slope.T) * norm_forces + ca.DM(self.state.offset.T)  # [M, K]
        if self.cost == "mechanical-energy":
            power = norm_forces * ca.DM((self.max_force * self.nodes.muscle_tendon_velocities).T)
            eps = POWER_SMOOTHING
            objective = ca.sum1(ca.sqrt(power ** 2 + eps ** 2) - eps) @ ca.DM(weights)
        elif self.cost == "activations-squared":
            objective = ca.sum1(act ** 2) @ ca.DM(weights)
        else:
            objective = ca.sum1(norm_forces ** 2) @ ca.DM(weights)
        lbg = [np.zeros(self.n_equations)]
        ubg = [np.zeros(self.n_equations)]
        if self.activation_dynamics:
            rate = act @ ca.DM(derivative_matrix(self.nodes.time).T)  # [M, K]
            g0 = self.activation_rate_bounds(act, 0.0)
            g1 = self.activation_rate_bounds(act, 1.0)
            rows.append(ca.vec((rate - g0) / (g1 - g0)))
            lbg.append(np.zeros(self.n_nodes * self.n_muscles))
            ubg.append(np.ones(self.n_nodes * self.n_muscles))
        lbx = np.hstack([np.full((self.n_nodes, self.n_extra), -np.inf), low]).ravel()
        ubx = np.hstack([np.full((self.n_nodes, self.n_extra), np.inf), high]).ravel()
        nlp = {"x": x, "f": objective / self.objective_scale, "g": ca.vertcat(*rows)}
        return nlp, {"lbx": lbx, "ubx": ubx, "lbg": np.hstack(lbg), "ubg": np.hstack(ubg)}

    def solve(self, x0: np.ndarray, settings: PlanarLegSettings, on_iteration: ProgressCallback | None = None
              ) -> IpoptOutcome:
        """Build and run IPOPT from x0 through the shared door; the cost (J or s) is ``f * objective_scale``."""
        nlp, bounds = self.build()
        return solve_nlp(nlp["x"], nlp["f"], nlp["g"], x0, bounds["lbx"], bounds["ubx"], bounds["lbg"], bounds["ubg"],
                         settings, on_iteration, objective_scale=self.objective_scale, ipopt_extra=IPOPT_EXTRA,
                         name="planar_leg")

    # --- post-processing ------------------------------------------------------------------------

    def activations(self, forces: np.ndarray) -> np.ndarray:
        return self.state.activation(forces / self.max_force)

    def activation_rates(self, activations: np.ndarray) -> np.ndarray:
        return derivative_matrix(self.nodes.time) @ activations

    def excitations(self, activations: np.ndarray) -> np.ndarray:
        return mm.excitation_from_activation(activations, self.activation_rates(activations),
                                             self.tau_a, self.tau_d, self.smoothing)

    def exact_energy(self, forces: np.ndarray) -> float:
        """Unsmoothed integral of sum |F v_MT| dt (J)."""
        return float(self.nodes.quadrature_weights @ np.abs(forces * self.nodes.muscle_tendon_velocities).sum(axis=1))
