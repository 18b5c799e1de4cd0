"""Homotopy (continuation) in the problem data, with warm starts by policy.

A problem too far from any naive guess may belong to a family ``data(s)``,
``s in [0, 1]``, whose start ``data(0)`` is easy and whose solutions move
continuously with ``s``. :func:`solve_continuation` walks it from 0 to 1:

* ``data(s)`` interpolates every leaf linearly between ``data_start`` and
  ``data_end`` (pytrees of the same structure);
* each solve after the first is warm-started by :func:`warm_start`, the
  previous solution's *feedback policy* ``u = u_k + K_k (x - x_k)`` rolled out
  on the new data (an open-loop replay of the controls diverges on an
  unstable system);
* the step grows after a converged solve and shrinks after a failed one,
  keeping the last converged solution.

One ``lax.while_loop``, jit- and vmap-able over the two data pytrees (a batch
walks in lock-step, each member with its own step).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from vlwip_jax.ocp.augmented_lagrangian import max_violation, solve
from vlwip_jax.ocp.compilation import planner_jit
from vlwip_jax.ocp.ilqr import forward_pass
from vlwip_jax.ocp.problem import Problem, Solution, SolverOptions, Status, control_limits
from vlwip_jax.ocp.pytree import all_finite

__all__ = ["ContinuationOptions", "ContinuationSolution", "interpolate_data", "warm_start",
           "solve_continuation"]


class ContinuationOptions(NamedTuple):
    """Step control of :func:`solve_continuation` (static).

    Attributes:
      initial_step: first increment of ``s`` after the solve at ``s = 0``.
      max_step, min_step: bounds on the increment; the walk gives up when a
        failure would shrink it below ``min_step``.
      grow, shrink: step factors after a converged / failed solve.
      max_solves: cap on the number of solves (including the first).
    """

    initial_step: float = 0.1
    max_step: float = 0.25
    min_step: float = 1e-3
    grow: float = 1.5
    shrink: float = 0.5
    max_solves: int = 40


class ContinuationSolution(NamedTuple):
    """Result of :func:`solve_continuation`.

    Attributes:
      solution: the last converged :class:`Solution` (at ``s = reached``);
        its ``converged``/``status`` refer to the *target* problem
        ``data_end``: CONVERGED only if ``reached == 1``, and
        ``max_violation`` is re-evaluated against ``data_end``.
      reached: () the largest ``s`` solved to convergence (``-1``: not even
        the start).
      solves: () int, solves performed; failures: () int, of which failed.
      inner_iterations: () int, iLQR iterations over all solves.
    """

    solution: Solution
    reached: jax.Array
    solves: jax.Array
    failures: jax.Array
    inner_iterations: jax.Array


def interpolate_data(data_start, data_end, s):
    """``(1 - s) data_start + s data_end`` leaf by leaf (same tree structure)."""
    return jax.tree_util.tree_map(lambda a, b: a + s * (b - a), data_start, data_end)


def warm_start(problem: Problem, x0: jax.Array, previous: Solution, data) -> jax.Array:
    """Controls ``(N, m)`` for a solve on ``data``: the rollout of
    ``previous``'s feedback policy ``u_k + K_k (x - x_k)`` (clipped into the
    box of ``data``); where that goes non-finite, ``previous.controls``."""
    lo, hi = control_limits(problem, data, previous.controls.dtype)
    X, U = forward_pass(problem.dynamics, x0, previous.states, previous.controls,
                        previous.gains, jnp.zeros_like(previous.controls), 0.0, lo, hi, data)
    return jnp.where(all_finite((X, U)), U, previous.controls)


class _Walk(NamedTuple):
    best: Solution
    reached: jax.Array
    step: jax.Array
    solves: jax.Array
    failures: jax.Array
    inner: jax.Array
    last_status: jax.Array
    done: jax.Array


@planner_jit(static_argnames=("problem", "options", "continuation"))
def solve_continuation(problem: Problem, x0: jax.Array, U_init: jax.Array, data_start,
                       data_end, options: SolverOptions = SolverOptions(),
                       continuation: ContinuationOptions = ContinuationOptions()
                       ) -> ContinuationSolution:
    """Solve ``problem`` on ``data_end`` by continuation from ``data_start``.

    Args:
      problem: :class:`Problem` (static).
      x0: start state (n,).
      U_init: controls (N, m) for the first solve, at ``s = 0``.
      data_start, data_end: problem data at ``s = 0`` and ``s = 1``.
      options: :class:`SolverOptions` of every solve (static).
      continuation: :class:`ContinuationOptions` (static).

    Returns:
      :class:`ContinuationSolution`.
    """
    c = continuation
    x0 = jnp.asarray(x0)
    dtype = x0.dtype
    U_init = jnp.asarray(U_init, dtype)
    N, n = problem.horizon, problem.state_dim

    def solve_at(s, U):
        return solve(problem, x0, U, interpolate_data(data_start, data_end, s), options=options)

    # Placeholder "previous solution": zero gains and states, so the first
    # warm start is the open-loop rollout of U_init.
    template = jax.eval_shape(solve_at, jnp.zeros((), dtype), U_init)
    best = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), template)
    best = best._replace(controls=U_init, states=jnp.zeros((N + 1, n), dtype))
    walk = _Walk(best=best, reached=jnp.asarray(-1.0, dtype),
                 step=jnp.asarray(c.initial_step, dtype), solves=jnp.asarray(0, jnp.int32),
                 failures=jnp.asarray(0, jnp.int32), inner=jnp.asarray(0, jnp.int32),
                 last_status=jnp.asarray(Status.MAX_ITERATIONS, jnp.int32),
                 done=jnp.asarray(False))

    def body(w: _Walk) -> _Walk:
        first = w.reached < 0
        s_try = jnp.where(first, 0.0, jnp.minimum(1.0, w.reached + w.step))
        data = interpolate_data(data_start, data_end, s_try)
        U0 = jnp.where(first, U_init, warm_start(problem, x0, w.best, data))
        sol = solve(problem, x0, U0, data, options=options)
        ok = sol.converged
        # keep the last converged solution (the first solve's in any case, so
        # that a failed start still reports the solve it made)
        best = jax.tree_util.tree_map(lambda a, b: jnp.where(ok | first, a, b), sol, w.best)
        reached = jnp.where(ok, s_try, w.reached)
        step = jnp.where(ok, jnp.minimum(w.step * c.grow, c.max_step), w.step * c.shrink)
        solves = w.solves + 1
        done = ((reached >= 1.0) | (first & ~ok) | (step < c.min_step)
                | (solves >= c.max_solves))
        return _Walk(best=best, reached=reached, step=jnp.where(first & ok, w.step, step),
                     solves=solves, failures=w.failures + (~ok).astype(jnp.int32),
                     inner=w.inner + sol.inner_iterations, last_status=sol.status, done=done)

    w = lax.while_loop(lambda w: ~w.done, body, walk)
    finished = w.reached >= 1.0
    viol = max_violation(problem, w.best.states, w.best.controls, data_end)
    status = jnp.where(finished, Status.CONVERGED,
                       jnp.where(w.last_status == Status.CONVERGED, Status.MAX_ITERATIONS,
                                 w.last_status)).astype(jnp.int32)
    sol = w.best._replace(converged=finished, status=status,
                          max_violation=jnp.where(finished, w.best.max_violation, viol),
                          inner_iterations=w.inner)
    return ContinuationSolution(solution=sol, reached=w.reached, solves=w.solves,
                                failures=w.failures, inner_iterations=w.inner)
