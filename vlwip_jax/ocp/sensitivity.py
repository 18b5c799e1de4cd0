"""Derivatives of the optimal cost with respect to the problem data.

At a converged solution ``(U*, lambda*, nu*)`` of

    J*(theta) = min_U  J(X(U, theta), U, theta)
                s.t.   c(X, U, theta) <= 0,  h(X, U, theta) = 0,  box on U

(``X(U, theta)`` the rollout of ``U`` through the dynamics, i.e. the dynamics
eliminated by shooting), the envelope theorem gives

    dJ*/dtheta = d/dtheta [ J + lambda*^T c + nu*^T h ] (X(U*, theta), U*, theta)

with ``U*`` and the multipliers held fixed: the Lagrangian is stationary in
``U`` (the box bounds do not depend on ``theta``, so their multipliers add
nothing). :func:`value_gradient` evaluates it with one reverse-mode pass
through a rollout; ``theta`` is any leaf of the problem's ``data`` pytree
(the jump's phase durations, the goal, the gap edges, the robot parameters)
or the start state.

The rollout is the solution's *feedback policy* ``u_k = U*_k + K_k (x_k -
X*_k)``, not the open-loop ``U*``. Both give the same derivative at an exact
KKT point (the policy is a reparametrisation of the controls around
``U*``), but the open-loop sensitivities of an unstable system are huge (the
pendulum amplifies a change of the first control by about ``e^{T/0.2 s}``,
``1e5`` over the jump): the Lagrangian's terms then cancel to within the
multipliers' accuracy and the open-loop derivative is useless (measured on
T3: ``dJ*/dT_pre = -1064`` open loop, ``-0.1916`` through the policy,
``-0.1916`` by finite differences of re-solves).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from vlwip_jax.ocp.ilqr import forward_pass, rollout, trajectory_cost
from vlwip_jax.ocp.problem import Multipliers, Problem, Solution

__all__ = ["lagrangian", "value_gradient"]


def _rows(fn, X, U, data):
    if fn is None:
        return jnp.zeros((U.shape[0], 0), X.dtype)
    ks = jnp.arange(U.shape[0], dtype=jnp.int32)
    return jax.vmap(fn, in_axes=(0, 0, 0, None))(X[:-1], U, ks, data)


def _terminal(fn, x, data):
    return jnp.zeros((0,), x.dtype) if fn is None else fn(x, data)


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
    value += jnp.sum(multipliers.stage_ineq * _rows(problem.stage_ineq, X, U, data))
    value += jnp.sum(multipliers.stage_eq * _rows(problem.stage_eq, X, U, data))
    value += jnp.sum(multipliers.terminal_ineq * _terminal(problem.terminal_ineq, X[-1], data))
    value += jnp.sum(multipliers.terminal_eq * _terminal(problem.terminal_eq, X[-1], data))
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
