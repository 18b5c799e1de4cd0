"""Generic trajectory optimisation: problems in, plans out (no robot, no task).

Small pure functions in the style of trajax/optax, every one jittable and
``vmap``-able over the problem ``data``:

* :mod:`~vlwip_jax.ocp.problem` -- :class:`Problem` (functions and sizes,
  static), options, result types, :class:`Status`;
* :mod:`~vlwip_jax.ocp.box_qp` -- box-constrained QPs (projected Newton,
  closed-form enumeration);
* :mod:`~vlwip_jax.ocp.lqr` -- the Riccati step and recursion, box QP pluggable;
* :mod:`~vlwip_jax.ocp.parallel_lqr` -- the unconstrained LQR pass as an
  associative scan over time (``O(log N)`` levels; for wide devices);
* :mod:`~vlwip_jax.ocp.ilqr` -- box-constrained iLQR (the function
  ``ocp.ilqr.ilqr``; modules are not shadowed by functions);
* :mod:`~vlwip_jax.ocp.augmented_lagrangian` -- :func:`solve`: PHR augmented
  Lagrangian around the iLQR for path and terminal constraints, optionally
  from an infeasible state guess;
* :mod:`~vlwip_jax.ocp.shooting` -- :func:`solve_shooting`: the same
  augmented Lagrangian over state knots and controls (multiple shooting,
  gaps closed by the iterations), from a state guess;
* :mod:`~vlwip_jax.ocp.realtime` -- :func:`rti_solve`: a fixed number of
  augmented-Lagrangian iLQR iterations from a warm start, for MPC;
* :mod:`~vlwip_jax.ocp.continuation`, :mod:`~vlwip_jax.ocp.sensitivity`,
  :mod:`~vlwip_jax.ocp.integrators` -- homotopy in the data, derivatives of
  the optimal cost, fixed-step integrators as combinators.
* :mod:`~vlwip_jax.ocp.compilation` -- the XLA options the solvers are
  jitted with (compiled once per plan: compile time before run time).

Use float64 (``jax.config.update("jax_enable_x64", True)``): in float32 the
augmented-Lagrangian penalties (up to 1e8) swamp the cost and feasible
problems end INFEASIBLE.
"""

from vlwip_jax.ocp import (augmented_lagrangian, box_qp, compilation, continuation, ilqr,
                           integrators, lqr, parallel_lqr, problem, realtime, sensitivity,
                           shooting)
from vlwip_jax.ocp.augmented_lagrangian import constraint_values, max_violation, solve
from vlwip_jax.ocp.ilqr import (backward_pass, forward_pass, linearize, quadratize, rollout,
                                trajectory_cost)
from vlwip_jax.ocp.lqr import BackwardPassResult, LinearModel, QuadraticModel
from vlwip_jax.ocp.problem import (
    ILQROptions, ILQRSolution, Multipliers, Problem, Solution, SolverOptions, Status,
)
from vlwip_jax.ocp.realtime import DEFAULT_ALPHAS, RTIResult, rti_solve
from vlwip_jax.ocp.shooting import ShootingOptions, solve_shooting

__all__ = [
    "Problem", "Status", "ILQROptions", "SolverOptions", "ILQRSolution",
    "Solution", "Multipliers", "solve", "constraint_values", "max_violation",
    "rti_solve", "RTIResult", "DEFAULT_ALPHAS", "solve_shooting", "ShootingOptions",
    "rollout", "trajectory_cost", "linearize", "quadratize", "backward_pass", "forward_pass",
    "LinearModel", "QuadraticModel", "BackwardPassResult",
    "augmented_lagrangian", "box_qp", "compilation", "continuation", "ilqr", "integrators", "lqr",
    "parallel_lqr", "problem",
    "realtime", "sensitivity", "shooting",
]
