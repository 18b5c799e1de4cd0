"""Derivatives of the optimal cost with respect to the problem data.

At a converged solution ``(U*, lambda*, nu*)`` of ``J*(theta) = min_U J(X(U,
theta), U, theta)`` s.t. ``c <= 0``, ``h = 0`` and a box on ``U`` that does
not depend on ``theta`` (``X(U, theta)`` the rollout), the envelope theorem
gives::

    dJ*/dtheta = d/dtheta [ J + lambda*^T c + nu*^T h ] (X(U*, theta), U*, theta)

with ``U*`` and the multipliers held fixed. :func:`value_gradient` evaluates
it by one reverse-mode pass through a rollout, for every leaf of ``data`` and
the start state at once.

The rollout follows the solution's *feedback policy* ``u_k = U*_k + K_k (x_k
- X*_k)``, not the open-loop ``U*``: both give the same derivative at an exact
KKT point, but the open-loop sensitivities of an unstable system are so large
that the Lagrangian's terms cancel to within the multipliers' accuracy and
the open-loop derivative is useless (a measured case: ``docs/planning.md``,
"Timing by gradient").
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from vlwip_jax.ocp.augmented_lagrangian import constraint_values
from vlwip_jax.ocp.ilqr import forward_pass, rollout, trajectory_cost
from vlwip_jax.ocp.problem import Multipliers, Problem, Solution

__all__ = ["lagrangian", "value_gradient"]


def lagrangian(problem: Problem, x0: jax.Array, U: jax.Array, data,
               multipliers: Multipliers, X_ref: jax.Array | None = None,
               gains: jax.Array | None = None) -> jax.Array:
    """``J + sum lambda^T c + sum nu^T h`` of a rollout from ``x0`` (n,) on
    ``data``, a scalar: open loop under ``U`` (N, m), or, with ``X_ref``
    (N+1, n) and ``gains`` (N, m, n), under the policy
    ``u_k = U_k + K_k (x_k - X_ref_k)``."""
    if gains is None:
        X = rollout(problem.dynamics, x0, U, data)
    else:
        X, U = forward_pass(problem.dynamics, x0, X_ref, U, gains, jnp.zeros_like(U), 0.0,
                            None, None, data)
    value = trajectory_cost(problem.stage_cost, problem.terminal_cost, X, U, data)
    rows = constraint_values(problem, X, U, data)
    for lam, c in zip(multipliers, rows):
        value += jnp.sum(lam * c)
    return value


def value_gradient(problem: Problem, x0: jax.Array, solution: Solution, data):
    """``(dJ*/dx0 (n,), dJ*/ddata)`` (the latter a pytree like ``data``) at a
    converged ``solution`` of ``problem`` from ``x0`` on ``data``, by the
    envelope theorem (module docstring). Meaningless for a solution that did
    not converge; check ``solution.converged``."""
    U, X, K, mult = jax.lax.stop_gradient(
        (solution.controls, solution.states, solution.gains, solution.multipliers))
    return jax.grad(lambda x, d: lagrangian(problem, x, U, d, mult, X, K),
                    argnums=(0, 1))(x0, data)
