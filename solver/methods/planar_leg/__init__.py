"""Inverse-dynamics parameter optimization of a planar leg in generalized and natural coordinates.

The method of "Optimization solutions depend on the choice of coordinate system": the muscle
forces at K nodes spread uniformly over the motion are the design variables, and the equations
of motion at each node, written with the measured kinematics, are linear equality constraints
(one block per node). Two coordinate systems describe the same rigid leg (thigh, shank, foot;
the knee fixed in the thigh frame):

- ``generalized``: q = (x_H, y_H, phi1, phi2, phi3); per node the two hip reaction forces and the
  M muscle forces (2 + M variables) and 5 equations. 61 nodes, 9 muscles: 671 / 305.
- ``natural``: x, y of hip, knee, ankle and MTP; per node 5 multipliers and M forces (5 + M) and
  8 equations. 61 nodes, 9 muscles: 854 / 488.

Bounds ``0 <= a <= 1`` on activations from the inverted rigid-tendon contraction dynamics, or
with ``activation_dynamics`` also ``0 <= e <= 1`` on the excitations of the seed activation
dynamics. Costs: ``mechanical-energy`` (integral of sum |F v_MT| dt in J, |P| smoothed as
sqrt(P^2 + eps^2) - eps with eps = 1e-3 W, see :mod:`solver.planar_leg.nlp`),
``activations-squared`` and ``forces-squared`` (integrals of sum a^2 and sum (F/Fmax)^2, in s).

Public surface: :func:`check`, :func:`solve` and :func:`study` (the paper's table). Modules:
model (generalized), natural (natural coordinates), data (checks and nodes), nlp (layout,
constraints, costs), guess (initial guesses), optima (how unique the energy minimizer is),
optimize (the entry points).
"""

from .data import check
from .optimize import solve, study

__all__ = ["check", "solve", "study"]
