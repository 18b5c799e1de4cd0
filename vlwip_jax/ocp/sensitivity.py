"""Derivatives of the optimal cost with respect to the problem data.

At a converged solution ``(U*, lambda*, nu*)`` of ``J*(theta) = min_U J(X(U,
theta), U, theta)`` s.t. ``c <= 0``, ``h = 0`` and a box on ``U`` that does
not depend on ``theta`` (``X(U, theta)`` the rollout), the envelope theorem
gives::

    dJ*/dtheta = d/dtheta [ J + lambda*^T c + nu*^T h ] (X(U*, theta), U*, theta)

with ``U*`` and the multipliers held fixed. Where the solver stopped short of
a KKT point (the PHR estimates ``nu + mu h`` inflated by a large penalty
``mu`` at a stalled outer loop), :func:`least_squares_multipliers` gives the
equality multipliers that best satisfy stationarity at ``U*`` instead. :func:`value_gradient` evaluates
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
from vlwip_jax.ocp.problem import Multipliers, Problem, Solution, control_limits

__all__ = ["lagrangian", "value_gradient", "least_squares_multipliers"]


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


def least_squares_multipliers(problem: Problem, x0: jax.Array, solution: Solution, data,
                              bound_tol: float = 1e-9) -> Multipliers:
    """``solution.multipliers`` with the equality rows' (stage and terminal)
    replaced by the least-squares solution of stationarity in the policy's
    feedforward ``U`` (the rollout of :func:`lagrangian`):
    ``min_nu |P (dL0/dU + dh/dU^T nu)|``, ``L0`` the Lagrangian with the
    equality multipliers at zero, ``P`` the controls more than ``bound_tol``
    inside the box (a clamped control need not be stationary). At a KKT
    point these are the KKT multipliers; at an inexact solution, the ones
    that :func:`value_gradient` should use (it takes a ``solution`` with
    them: ``solution._replace(multipliers=...)``)."""
    U, X, K, mult = jax.lax.stop_gradient(
        (solution.controls, solution.states, solution.gains, solution.multipliers))
    no_eq = mult._replace(stage_eq=jnp.zeros_like(mult.stage_eq),
                          terminal_eq=jnp.zeros_like(mult.terminal_eq))

    def eq_rows(Uf):
        Xr, Ur = forward_pass(problem.dynamics, x0, X, Uf, K, jnp.zeros_like(Uf), 0.0,
                              None, None, data)
        rows = constraint_values(problem, Xr, Ur, data)
        return jnp.concatenate([rows.stage_eq.ravel(), rows.terminal_eq.ravel()])

    g = jax.grad(lambda Uf: lagrangian(problem, x0, Uf, data, no_eq, X, K))(U).ravel()
    H = jax.jacrev(eq_rows)(U).reshape(-1, U.size)
    lo, hi = control_limits(problem, data, U.dtype)
    free = (jnp.ones(U.size, bool) if lo is None else
            ((U > lo + bound_tol) & (U < hi - bound_tol)).ravel())
    Hf, gf = jnp.where(free[None, :], H, 0.0), jnp.where(free, g, 0.0)
    nu = jnp.linalg.lstsq(Hf.T, -gf)[0]
    n_stage = mult.stage_eq.size
    return mult._replace(stage_eq=nu[:n_stage].reshape(mult.stage_eq.shape),
                         terminal_eq=nu[n_stage:].reshape(mult.terminal_eq.shape))
