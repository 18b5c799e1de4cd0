"""Augmented-Lagrangian (PHR) outer loop around the box-constrained iLQR.

For multipliers ``lambda`` and per-row penalties ``mu`` the inner iLQR
minimises (box limits stay exact constraints of the inner problem)::

    L_A = J + sum_ineq (max(0, lambda + mu c)^2 - lambda^2) / (2 mu)
            + sum_eq   (nu h + mu h^2 / 2)

with the constraint terms quadratised Gauss-Newton style (``Jc^T diag(mu) Jc``
on the active rows, exact Hessians for the cost). After each inner solve
(Powell-Hestenes-Rockafellar):

* ``lambda <- clip(lambda + mu c, 0, lambda_max)``,
  ``nu <- clip(nu + mu h, -lambda_max, lambda_max)`` (:func:`update_multipliers`);
* a row's penalty is multiplied by ``penalty_scale`` (up to ``penalty_max``)
  only if its violation is above ``constraint_tol`` and did not fall below
  ``stall_ratio`` times its previous value.

Infeasible start (``X_init`` given, ALTRO style, Howell et al. 2019): the
controls are augmented with slacks ``s_k`` (n,) entering the dynamics as
``x_{k+1} = f(x_k, u_k) + s_k``, initialised so that the rollout reproduces
``X_init``, and driven to zero by extra equality rows ``s_k = 0`` (plus a
small cost ``slack_weight |s|^2 / 2``). Once the largest defect is below
``constraint_tol`` the slacks are fixed at zero by their box (``[0, 0]``), the
trajectory is re-rolled out through the true dynamics and the solve goes on
(phase 2) until the usual convergence test holds: the returned states are
always a rollout of the returned controls. Both phases are one compiled loop.

The pieces are public for other loops on the same Lagrangian (the real-time
iteration): :func:`augmented_problem`, :func:`constraint_values`,
:func:`violations`, :func:`update_multipliers`.
"""

from __future__ import annotations


from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
from jax import lax

from vlwip_jax.ocp.compilation import planner_jit
from vlwip_jax.ocp.ilqr import ilqr_core, quadratize, trajectory_cost
from vlwip_jax.ocp.lqr import QuadraticModel
from vlwip_jax.ocp.problem import (Multipliers, Problem, SolverOptions, Solution, Status,
                                   control_limits)
from vlwip_jax.ocp.pytree import all_finite, tie, tree_max

__all__ = ["solve", "constraint_values", "violations", "max_violation", "update_multipliers",
           "merit", "AugmentedLagrangian", "augmented_problem"]


def _empty():
    def fn(x, *args):
        return jnp.zeros((0,), x.dtype)
    return fn


class _Funcs(NamedTuple):
    """Problem functions in the (possibly slack-augmented) control space."""

    dynamics: object
    stage_cost: object
    terminal_cost: object
    stage_ineq: object
    stage_eq: object
    terminal_ineq: object
    terminal_eq: object


def _user_funcs(p: Problem) -> _Funcs:
    zero = _empty()
    return _Funcs(
        p.dynamics, p.stage_cost, p.terminal_cost,
        p.stage_ineq or zero, p.stage_eq or zero,
        p.terminal_ineq or zero, p.terminal_eq or zero,
    )


def _slack_funcs(p: Problem, w_slack: float) -> _Funcs:
    """Controls ``[u (m,), s (n,)]``; ``x+ = f(x, u) + s``; rows ``s = 0`` are
    appended to the stage equalities."""
    base = _user_funcs(p)
    m = p.control_dim

    def dynamics(x, v, k, data):
        return base.dynamics(x, v[:m], k, data) + v[m:]

    def stage_cost(x, v, k, data):
        return base.stage_cost(x, v[:m], k, data) + 0.5 * w_slack * v[m:] @ v[m:]

    def stage_ineq(x, v, k, data):
        return base.stage_ineq(x, v[:m], k, data)

    def stage_eq(x, v, k, data):
        return jnp.concatenate([base.stage_eq(x, v[:m], k, data), v[m:]])

    return _Funcs(dynamics, stage_cost, base.terminal_cost, stage_ineq, stage_eq,
                  base.terminal_ineq, base.terminal_eq)


def _stage_values(fns: _Funcs, X, U, data):
    ks = jnp.arange(U.shape[0], dtype=jnp.int32)
    c = jax.vmap(fns.stage_ineq, in_axes=(0, 0, 0, None))(X[:-1], U, ks, data)
    h = jax.vmap(fns.stage_eq, in_axes=(0, 0, 0, None))(X[:-1], U, ks, data)
    return Multipliers(c, h, fns.terminal_ineq(X[-1], data), fns.terminal_eq(X[-1], data))


def constraint_values(problem: Problem, X: jax.Array, U: jax.Array, data) -> Multipliers:
    """Constraint values along ``(X (N+1, n), U (N, m))`` in a
    :class:`Multipliers`-shaped container (absent constraints have 0 rows)."""
    return _stage_values(_user_funcs(problem), X, U, data)


def violations(values: Multipliers) -> Multipliers:
    """Per-row violations of constraint ``values``: ``max(0, c)``, ``|h|``."""
    return Multipliers(jnp.maximum(values.stage_ineq, 0.0), jnp.abs(values.stage_eq),
                       jnp.maximum(values.terminal_ineq, 0.0), jnp.abs(values.terminal_eq))


def max_violation(problem: Problem, X: jax.Array, U: jax.Array, data, *,
                  from_knot: int = 0) -> jax.Array:
    """Largest ``max(0, c)`` / ``|h|`` (a scalar) over the stage rows at knots
    ``k >= from_knot`` (static int) and all terminal rows.

    NaN if any of those constraint values is not finite, so that a broken
    plan never passes a tolerance test. ``from_knot=1`` leaves out the rows
    at the given start state, which no control can change (in an MPC they
    measure the state estimate, not the plan)."""
    vals = constraint_values(problem, X, U, data)
    vals = vals._replace(stage_ineq=vals.stage_ineq[from_knot:],
                         stage_eq=vals.stage_eq[from_knot:])
    return jnp.where(all_finite(vals), tree_max(violations(vals)), jnp.nan)


def update_multipliers(multipliers: Multipliers, penalties: Multipliers, values: Multipliers,
                       multiplier_max: float = float("inf")) -> Multipliers:
    """The Powell-Hestenes-Rockafellar update at constraint ``values``:
    ``lambda <- clip(lambda + mu c, 0, lambda_max)``,
    ``nu <- clip(nu + mu h, -lambda_max, lambda_max)``."""
    lam, mu, cap = multipliers, penalties, multiplier_max
    return Multipliers(
        jnp.clip(lam.stage_ineq + mu.stage_ineq * values.stage_ineq, 0.0, cap),
        jnp.clip(lam.stage_eq + mu.stage_eq * values.stage_eq, -cap, cap),
        jnp.clip(lam.terminal_ineq + mu.terminal_ineq * values.terminal_ineq, 0.0, cap),
        jnp.clip(lam.terminal_eq + mu.terminal_eq * values.terminal_eq, -cap, cap))


def merit(cost: jax.Array, values: Multipliers, multipliers: Multipliers,
          penalties: Multipliers) -> jax.Array:
    """``L_A`` () from a trajectory's objective ``cost`` () and its constraint
    ``values`` (:func:`constraint_values`): the same number as the augmented
    problem's trajectory cost, without evaluating the problem again."""
    return (cost + _ineq_term(values.stage_ineq, multipliers.stage_ineq, penalties.stage_ineq)
            + _eq_term(values.stage_eq, multipliers.stage_eq, penalties.stage_eq)
            + _ineq_term(values.terminal_ineq, multipliers.terminal_ineq,
                         penalties.terminal_ineq)
            + _eq_term(values.terminal_eq, multipliers.terminal_eq, penalties.terminal_eq))


def _ineq_term(c, lam, mu):
    return jnp.sum((jnp.maximum(0.0, lam + mu * c) ** 2 - lam**2) / (2.0 * mu))


def _eq_term(h, nu, mu):
    return jnp.sum(nu * h + 0.5 * mu * h**2)


class AugmentedLagrangian(NamedTuple):
    """The inner problem of the augmented Lagrangian, on the data
    ``adata = (data, multipliers, penalties)``: ``dynamics(x, u, k, adata)``,
    ``stage_cost(x, u, k, adata)`` and ``terminal_cost(x, adata)`` (``L_A``'s
    terms), ``quadratize(X, U, adata) -> QuadraticModel`` (exact cost
    Hessians, Gauss-Newton constraint terms)."""

    dynamics: Callable
    stage_cost: Callable
    terminal_cost: Callable
    quadratize: Callable


def augmented_problem(problem: Problem) -> AugmentedLagrangian:
    """``L_A`` of ``problem`` (module docstring) as an unconstrained (box-only)
    problem for the iLQR."""
    return _augmented(_user_funcs(problem))


def _augmented(fns: _Funcs) -> AugmentedLagrangian:
    """:func:`augmented_problem` of the (possibly slack-augmented) ``fns``."""

    def stage_cost(x, u, k, adata):
        data, lam, mu = adata
        return (fns.stage_cost(x, u, k, data)
                + _ineq_term(fns.stage_ineq(x, u, k, data), lam.stage_ineq[k], mu.stage_ineq[k])
                + _eq_term(fns.stage_eq(x, u, k, data), lam.stage_eq[k], mu.stage_eq[k]))

    def terminal_cost(x, adata):
        data, lam, mu = adata
        return (fns.terminal_cost(x, data)
                + _ineq_term(fns.terminal_ineq(x, data), lam.terminal_ineq, mu.terminal_ineq)
                + _eq_term(fns.terminal_eq(x, data), lam.terminal_eq, mu.terminal_eq))

    def phr(val, lam, mu, ineq):
        """PHR multiplier estimate ``y`` and Gauss-Newton weight ``w`` per row."""
        if ineq:
            active = lam + mu * val > 0
            return jnp.where(active, lam + mu * val, 0.0), jnp.where(active, mu, 0.0)
        return lam + mu * val, mu + 0.0 * val

    def gn_stage(fn, x, u, k, data, lam, mu, ineq):
        y, w = phr(fn(x, u, k, data), lam, mu, ineq)
        cx, cu = jax.jacfwd(fn, argnums=(0, 1))(x, u, k, data)
        return (cx.T @ y, cu.T @ y, cx.T @ (w[:, None] * cx), cu.T @ (w[:, None] * cu),
                cu.T @ (w[:, None] * cx))

    def gn_terminal(fn, x, data, lam, mu, ineq):
        y, w = phr(fn(x, data), lam, mu, ineq)
        cx = jax.jacfwd(fn)(x, data)
        return cx.T @ y, cx.T @ (w[:, None] * cx)

    def quadratize_fn(X, U, adata):
        data, lam, mu = adata
        q = quadratize(fns.stage_cost, fns.terminal_cost, X, U, data)
        ks = jnp.arange(U.shape[0], dtype=jnp.int32)

        def stage(x, u, k):
            a = gn_stage(fns.stage_ineq, x, u, k, data, lam.stage_ineq[k],
                         mu.stage_ineq[k], True)
            b = gn_stage(fns.stage_eq, x, u, k, data, lam.stage_eq[k],
                         mu.stage_eq[k], False)
            return tuple(ai + bi for ai, bi in zip(a, b))

        lx, lu, lxx, luu, lux = jax.vmap(stage)(X[:-1], U, ks)
        tx_i, txx_i = gn_terminal(fns.terminal_ineq, X[-1], data, lam.terminal_ineq,
                                  mu.terminal_ineq, True)
        tx_e, txx_e = gn_terminal(fns.terminal_eq, X[-1], data, lam.terminal_eq,
                                  mu.terminal_eq, False)
        return QuadraticModel(q.lx + lx, q.lu + lu, q.lxx + lxx, q.luu + luu,
                              q.lux + lux, q.vx + tx_i + tx_e, q.vxx + txx_i + txx_e)

    def dynamics(x, u, k, adata):
        return fns.dynamics(x, u, k, adata[0])

    return AugmentedLagrangian(dynamics, stage_cost, terminal_cost, quadratize_fn)


def _start_values(given: Multipliers, default: Multipliers, infeasible_start: bool, n: int,
                 what: str, clip: Callable, pad_value: float) -> Multipliers:
    """``given`` checked against the rows' shapes and clipped row group by row
    group (``clip(field_name, values)``); an infeasible start's defect rows,
    appended to ``stage_eq``, start at ``pad_value``."""
    given = Multipliers(*(jnp.asarray(a, z.dtype) for a, z in zip(given, default)))
    if infeasible_start:
        pad = jnp.full((given.stage_eq.shape[0], n), pad_value, default.stage_eq.dtype)
        given = given._replace(stage_eq=jnp.concatenate([given.stage_eq, pad], axis=-1))
    for name, a, z in zip(Multipliers._fields, given, default):
        if a.shape != z.shape:
            raise ValueError(f"{what}.{name} has shape {a.shape}, the problem's rows "
                             f"{z.shape}")
    return Multipliers(*(clip(name, a) for name, a in zip(Multipliers._fields, given)))


class _Outer(NamedTuple):
    X: jax.Array
    U: jax.Array
    K: jax.Array
    lam: Multipliers
    mu: Multipliers
    prev_viol: Multipliers
    viol: jax.Array
    capped: jax.Array  # every violated row's penalty is at penalty_max
    phase: jax.Array  # 0: slack phase of an infeasible start, 1: feasible
    reg: jax.Array
    outer: jax.Array
    inner: jax.Array
    inner_status: jax.Array
    done: jax.Array
    status: jax.Array


@planner_jit(static_argnames=("problem", "options"))
def solve(problem: Problem, x0: jax.Array, U_init: jax.Array, data=None,
          X_init: Optional[jax.Array] = None,
          options: SolverOptions = SolverOptions(),
          multipliers: Optional[Multipliers] = None,
          penalties: Optional[Multipliers] = None) -> Solution:
    """Solve ``problem`` by augmented Lagrangian + box-constrained iLQR.

    Args:
      problem: :class:`Problem` (static, hashed by identity).
      x0: start state (n,).
      U_init: initial controls (N, m) (clipped into the box).
      data: pytree of problem numbers passed to every problem function.
      X_init: optional state guess (N+1, n) for an infeasible start (its row 0
        is replaced by ``x0``); ``None``: start from the rollout of ``U_init``.
        Whether it is given is static (two compilations).
      options: :class:`SolverOptions` (static).
      multipliers: optional start multipliers (:class:`Multipliers` of the
        problem's rows, e.g. a previous solve's ``Solution.multipliers``),
        clipped into ``[0, multiplier_max]`` (inequalities) and
        ``[-multiplier_max, multiplier_max]`` (equalities); ``None``: zeros.
        Whether they are given is static.
      penalties: optional start penalties (a previous solve's
        ``Solution.penalties``), clipped into ``[penalty_init, penalty_max]``;
        ``None``: ``penalty_init`` on every row.

    Returns:
      :class:`Solution`. ``converged`` is True only if the last inner iLQR
      converged and every violation is ``<= constraint_tol``; otherwise
      ``status`` (a :class:`Status`) says why it stopped. Never raises on
      numerical failure.

    Vectorise over problem instances with ``jax.vmap(lambda x0, d: solve(
    problem, x0, U, d))``: one compilation for the batch (all instances run
    until the slowest has finished).
    """
    o = options
    N, n, m = problem.horizon, problem.state_dim, problem.control_dim
    x0 = jnp.asarray(x0)
    dtype = x0.dtype if jnp.issubdtype(x0.dtype, jnp.floating) else jnp.result_type(float)
    x0 = x0.astype(dtype)
    U_init = jnp.asarray(U_init, dtype)
    if x0.shape != (n,) or U_init.shape != (N, m):
        raise ValueError(f"expected x0 ({n},) and U_init ({N}, {m}), got "
                         f"{x0.shape} and {U_init.shape}")
    ks = jnp.arange(N, dtype=jnp.int32)

    lo, hi = control_limits(problem, data, dtype)

    infeasible_start = X_init is not None
    if infeasible_start:
        X_init = jnp.asarray(X_init, dtype)
        if X_init.shape != (N + 1, n):
            raise ValueError(f"expected X_init ({N + 1}, {n}), got {X_init.shape}")
        fns = _slack_funcs(problem, o.slack_weight)
        X_init = X_init.at[0].set(x0)
        U0c = U_init if lo is None else jnp.clip(U_init, lo, hi)
        f_guess = jax.vmap(problem.dynamics, in_axes=(0, 0, 0, None))(X_init[:-1], U0c, ks, data)
        U0 = jnp.concatenate([U0c, X_init[1:] - f_guess], axis=1)
        inf = jnp.full((N, n), jnp.inf, dtype)
        lo_u = jnp.full((N, m), -jnp.inf, dtype) if lo is None else lo
        hi_u = jnp.full((N, m), jnp.inf, dtype) if hi is None else hi
    else:
        fns = _user_funcs(problem)
        U0 = U_init

    def bounds(phase):
        if not infeasible_start:
            return lo, hi
        open_ = phase == 0
        return (jnp.concatenate([lo_u, jnp.where(open_, -inf, 0.0)], axis=1),
                jnp.concatenate([hi_u, jnp.where(open_, inf, 0.0)], axis=1))

    aug_dynamics, aug_cost, aug_terminal, aug_quad = _augmented(fns)
    X0 = jnp.zeros((N + 1, n), dtype)  # overwritten by the first inner solve
    k0 = jnp.zeros((), jnp.int32)
    rows = [jax.eval_shape(fn, x0, U0[0], k0, data).shape[0]
            for fn in (fns.stage_ineq, fns.stage_eq)]
    rows += [jax.eval_shape(fn, x0, data).shape[0]
             for fn in (fns.terminal_ineq, fns.terminal_eq)]
    shapes = Multipliers(jax.ShapeDtypeStruct((N, rows[0]), dtype),
                         jax.ShapeDtypeStruct((N, rows[1]), dtype),
                         jax.ShapeDtypeStruct((rows[2],), dtype),
                         jax.ShapeDtypeStruct((rows[3],), dtype))
    lam0 = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, dtype), shapes)
    if multipliers is not None:
        cap = o.multiplier_max
        lam0 = _start_values(multipliers, lam0, infeasible_start, n, "multipliers",
                             lambda name, a: jnp.clip(a, 0.0 if "ineq" in name else -cap, cap),
                             0.0)
    mu0 = jax.tree_util.tree_map(lambda a: jnp.full(a.shape, o.penalty_init, dtype), shapes)
    if penalties is not None:
        mu0 = _start_values(penalties, mu0, infeasible_start, n, "penalties",
                            lambda name, a: jnp.clip(a, o.penalty_init, o.penalty_max),
                            o.penalty_init)
    inf_viol = jax.tree_util.tree_map(lambda a: jnp.full(a.shape, jnp.inf, dtype), shapes)
    m_aug = U0.shape[1]

    state = _Outer(
        X=X0, U=U0, K=jnp.zeros((N, m_aug, n), dtype), lam=lam0, mu=mu0,
        prev_viol=inf_viol, viol=jnp.asarray(jnp.inf, dtype), capped=jnp.asarray(False),
        phase=jnp.asarray(0 if infeasible_start else 1, jnp.int32),
        reg=jnp.asarray(o.ilqr.reg_init, dtype), outer=jnp.asarray(0, jnp.int32),
        inner=jnp.asarray(0, jnp.int32),
        inner_status=jnp.asarray(Status.MAX_ITERATIONS, jnp.int32),
        done=jnp.asarray(False), status=jnp.asarray(Status.MAX_ITERATIONS, jnp.int32))

    def body(s: _Outer) -> _Outer:
        lower, upper = bounds(s.phase)
        loose = (s.viol > o.constraint_tol) & ~s.capped
        remaining = jnp.minimum(o.ilqr.max_iterations, o.max_total_iterations - s.inner)
        res = ilqr_core(
            aug_dynamics, aug_cost, aug_terminal, x0, s.U, (data, s.lam, s.mu),
            lower, upper, options=o.ilqr, quadratize_fn=aug_quad, reg=s.reg,
            max_iterations=remaining, gains=s.K,  # kept if no backward pass succeeds
            cost_tol=jnp.where(loose, max(o.intermediate_cost_tol, o.ilqr.cost_tol),
                               o.ilqr.cost_tol),
            step_tol=jnp.where(loose, max(o.intermediate_step_tol, o.ilqr.step_tol),
                               o.ilqr.step_tol))
        X, U = res.states, res.controls
        vals = _stage_values(fns, X, U, data)
        viol = violations(vals)
        max_viol = tree_max(viol)
        tol = o.constraint_tol
        lam = update_multipliers(s.lam, s.mu, vals, o.multiplier_max)
        stalled = jax.tree_util.tree_map(
            lambda v, pv: (v > tol) & (v > o.stall_ratio * pv), viol, s.prev_viol)
        mu = jax.tree_util.tree_map(
            lambda mu_, st: jnp.where(st, jnp.minimum(mu_ * o.penalty_scale, o.penalty_max), mu_),
            s.mu, stalled)
        def all_violated_capped(mu_tree):
            rows = jax.tree_util.tree_map(
                lambda v, mu_: jnp.all(jnp.where(v > tol, mu_ >= o.penalty_max, True)),
                viol, mu_tree)
            return (max_viol > tol) & jnp.all(jnp.stack(jax.tree_util.tree_leaves(rows)))

        # Infeasible: every violated row sat at the penalty cap during this
        # inner solve (which therefore ran at the tight tolerance, s.capped)
        # and the largest violation did not improve by the stall ratio.
        infeasible = (s.capped & all_violated_capped(s.mu)
                      & (max_viol > o.stall_ratio * s.viol))
        capped_next = all_violated_capped(mu)
        if o.verbose:
            jax.debug.print(
                "al outer {o:3d}  cost {c:.6e}  max viol {v:.3e}  inner {i:4d} (status {st})"
                "  max penalty {mu:.1e}  reg {r:.1e}  phase {ph}",
                o=s.outer + 1, c=res.cost, v=max_viol, i=res.iterations, st=res.status,
                mu=tree_max(mu), r=res.reg, ph=s.phase)

        inner_total = s.inner + res.iterations
        non_finite = res.status == Status.NON_FINITE
        feasible = max_viol <= tol
        converged = feasible & (res.status == Status.CONVERGED) & (s.phase == 1)
        outer = s.outer + 1

        # Phase switch of an infeasible start: defects closed -> the slacks'
        # box becomes [0, 0]; the next inner solve clips them to zero and
        # re-rolls out through the true dynamics.
        switch = (s.phase == 0) & feasible & ~non_finite
        phase = jnp.where(switch, 1, s.phase)

        out_of_iterations = ((outer >= o.max_outer_iterations)
                             | (inner_total >= o.max_total_iterations))
        done = converged | non_finite | infeasible | out_of_iterations
        status = jnp.select(
            [converged, non_finite, infeasible,
             res.status == Status.LINE_SEARCH_FAILED],
            [Status.CONVERGED, Status.NON_FINITE, Status.INFEASIBLE,
             Status.LINE_SEARCH_FAILED],
            Status.MAX_ITERATIONS).astype(jnp.int32)
        return _Outer(X=X, U=U, K=res.gains, lam=lam, mu=mu, prev_viol=viol,
                      viol=max_viol, capped=capped_next, phase=phase, reg=res.reg, outer=outer,
                      inner=inner_total, inner_status=res.status, done=done,
                      status=status)

    def cond(s: _Outer):
        return ~s.done

    ref = sum(jnp.sum(jnp.asarray(leaf, dtype)) for leaf in
              jax.tree_util.tree_leaves((x0, U0, data)))
    s = lax.while_loop(cond, body, tie(state, ref))

    X, U = s.X, s.U[:, :m]
    lam, mu = s.lam, s.mu
    if infeasible_start:
        lam = lam._replace(stage_eq=lam.stage_eq[:, :lam.stage_eq.shape[1] - n])
        mu = mu._replace(stage_eq=mu.stage_eq[:, :mu.stage_eq.shape[1] - n])
    cost = trajectory_cost(problem.stage_cost, problem.terminal_cost, X, U, data)
    return Solution(
        states=X, controls=U, gains=s.K[:, :m, :], multipliers=lam, penalties=mu,
        cost=cost, max_violation=s.viol, outer_iterations=s.outer,
        inner_iterations=s.inner, converged=s.status == Status.CONVERGED,
        status=s.status)
