"""Optimal-control problems and solvers (see the planning issue).

Functional trajectory optimisation in the style of trajax/optax:

* :mod:`vlwip_jax.ocp.problem` -- :class:`Problem` (the functions and sizes,
  static), :class:`SolverOptions`/:class:`ILQROptions`, the result types
  :class:`Solution`/:class:`ILQRSolution`/:class:`Multipliers` and
  :class:`Status`;
* :mod:`vlwip_jax.ocp.ilqr` -- iLQR with exact box control limits
  (projected-Newton box QP in the backward pass, Levenberg-Marquardt
  regularisation, Armijo line search), and its building blocks;
* :mod:`vlwip_jax.ocp.augmented_lagrangian` -- :func:`solve`: PHR augmented
  Lagrangian around the iLQR for general path/terminal constraints, with an
  optional infeasible (state-guess) start.

Problem builders for the paper's tasks on the VL-WIP are in
:mod:`vlwip_jax.tasks` (not imported here, so that the solver core does
not depend on the robot model): T1 drive so far.

The unconstrained (box-only) solver is the function ``ocp.ilqr.ilqr`` (the
module ``ocp.ilqr`` is deliberately not shadowed by it); :func:`solve` handles
every problem, constrained or not.

Everything is jittable and ``vmap``-able over the problem ``data``. Use
float64 (``jax.config.update("jax_enable_x64", True)``): in float32 the
augmented-Lagrangian penalties (up to 1e8) swamp the cost and feasible
problems end INFEASIBLE.
"""

from vlwip_jax.ocp import augmented_lagrangian, ilqr, problem
from vlwip_jax.ocp.augmented_lagrangian import constraint_values, max_violation, solve
from vlwip_jax.ocp.ilqr import (
    BackwardPassResult, BoxQPResult, LinearModel, QuadraticModel, backward_pass,
    box_qp, forward_pass, linearize, quadratize, rollout, trajectory_cost,
)
from vlwip_jax.ocp.problem import (
    ILQROptions, ILQRSolution, Multipliers, Problem, Solution, SolverOptions, Status,
)

__all__ = [
    "Problem", "Status", "ILQROptions", "SolverOptions", "ILQRSolution",
    "Solution", "Multipliers", "solve", "constraint_values", "max_violation",
    "ilqr", "augmented_lagrangian", "problem", "rollout", "trajectory_cost",
    "linearize", "quadratize", "box_qp", "backward_pass", "forward_pass",
    "LinearModel", "QuadraticModel", "BoxQPResult", "BackwardPassResult",
]
