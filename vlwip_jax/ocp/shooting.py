"""Multiple-shooting (gap-closing) AL-iLQR: the state knots are decision variables.

The problem is :class:`~vlwip_jax.ocp.problem.Problem`'s; the unknowns are the
controls ``U`` (N, m) *and* the states ``X`` (N+1, n) (``x_0`` fixed), joined by
the dynamics as equality constraints with defects ``d_k = f(x_k, u_k) - x_{k+1}``
(N, n). Initialised from a state guess (not a rollout), the knots may sit off
the dynamics; the iterations close the gaps while they improve the plan
(Giftthaler et al., "A family of iterative Gauss-Newton shooting methods",
2018 (GNMS); Mastalli et al., "Crocoddyl", ICRA 2020 (FDDP)).

Inner iteration (Gauss-Newton SQP on the augmented Lagrangian ``L_A`` of the
path constraints, dynamics exact in the QP):

1. linearise ``f`` and quadratise ``L_A`` at the knots ``(X, U)`` (the
   functions of :mod:`vlwip_jax.ocp.ilqr` and
   :mod:`vlwip_jax.ocp.augmented_lagrangian`);
2. backward: :func:`vlwip_jax.ocp.lqr.riccati_step` at every knot, on the
   value function shifted by the defect, ``V_x + V_xx d_k`` (the LQ problem
   of ``dx_{k+1} = A dx + B du + d_k``), box QP on the control step;
3. direction: the linear rollout ``du_k = kff_k + K_k dx_k`` (clipped to the
   box, or, ``ShootingOptions.clip_direction=False``, unclipped with the trial
   controls clipped instead), ``dx_{k+1} = A_k dx_k + B_k du_k + d_k``: at the
   full step the linearised gaps are closed;
4. filter line search (Waechter & Biegler 2006, simplified) on the pair
   (``L_A``, ``theta = sum_k |d_k|_1``), trial points ``(X + alpha dX,
   U + alpha dU)``: every trial is one ``vmap`` over the knots, no
   sequential rollout. (An exact-penalty merit ``L_A + nu theta`` stalled
   here: its ``nu`` grew to 1e6 and the steps shrank, the Maratos effect.)

The outer loop is the PHR augmented Lagrangian of
:mod:`vlwip_jax.ocp.augmented_lagrangian` (same multiplier and penalty
updates); the dynamics defects count in the violation. At the end the gaps
(at most ``constraint_tol``) are closed by a rollout of the plan's feedback
policy ``u = u_k + K_k (x - x_k)``: the returned states are a rollout of the
returned controls, and the violation is measured on that rollout.
"""

from __future__ import annotations

import functools
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
from jax import lax

from vlwip_jax.ocp.augmented_lagrangian import (augmented_problem, update_multipliers,
                                                violations)
from vlwip_jax.ocp.box_qp import box_qp, unconstrained_qp
from vlwip_jax.ocp.compilation import planner_jit
# the iLQR's regularisation schedule and forward pass, shared
from vlwip_jax.ocp.ilqr import _decrease, _increase, forward_pass, linearize
from vlwip_jax.ocp.lqr import BackwardPassResult, ValueFunction, riccati_step
from vlwip_jax.ocp.problem import (ILQROptions, Multipliers, Problem, Solution, SolverOptions,
                                   Status, control_limits)
from vlwip_jax.ocp.pytree import all_finite, tie, tree_max

__all__ = ["ShootingOptions", "defects", "shooting_backward_pass", "linear_direction",
           "feedback_rollout", "gap_closing_rollout", "solve_shooting"]


class ShootingOptions(NamedTuple):
    """Settings of :func:`solve_shooting` (static).

    Attributes:
      solver: the augmented-Lagrangian and inner settings (:class:`SolverOptions`;
        ``solver.ilqr`` gives the regularisation schedule, line-search steps,
        Armijo constant, tolerances and box-QP settings of the inner loop).
      forward: ``"linear"`` -- trial points ``(X + alpha dX, U + alpha dU)``
        (the default); ``"nonlinear"`` -- FDDP's gap-closing rollout
        (:func:`gap_closing_rollout`; on T3 from the naive knots it failed
        where the linear step converges: docs/planning.md).
      filter_margin: ``gamma`` of the filter: a step must cut the gaps
        ``theta = sum_k |d_k|_1`` to ``(1 - gamma) theta`` or ``L_A`` by
        ``gamma theta`` (against the current point and every filter entry).
      switching: an objective (Armijo) step where ``-alpha g^T delta >
        switching * theta``.
      filter_size: entries kept (a ring buffer per inner solve).
      theta_max_factor: trial points with ``theta > theta_max_factor *
        max(1, theta_0)`` (``theta_0`` at the initial knots) are rejected.
      clip_direction: ``True`` (the default) -- the linear direction clips
        ``du_k`` into the box as it goes (:func:`linear_direction`);
        ``False`` -- it is the unclipped LQ rollout (``du_k = kff_k + K_k
        dx_k``) and only the trial controls ``U + alpha dU`` are clipped. On an
        unstable system with gaps the clipped rows run open loop in the
        linear rollout and its states diverge (T2 from the naive knots:
        ``|dX|`` 1e8-1e26, every trial rejected); unclipped, the Riccati
        gains keep ``dX`` where the LQ model put it (docs/planning.md).
    """

    solver: SolverOptions = SolverOptions()
    forward: str = "linear"
    filter_margin: float = 1e-5
    switching: float = 10.0
    filter_size: int = 16
    theta_max_factor: float = 10.0
    clip_direction: bool = True


def defects(dynamics, X: jax.Array, U: jax.Array, data) -> jax.Array:
    """``d_k = f(x_k, u_k, k, data) - x_{k+1}``, (N, n), one ``vmap`` over the knots."""
    ks = jnp.arange(U.shape[0], dtype=jnp.int32)
    return jax.vmap(dynamics, in_axes=(0, 0, 0, None))(X[:-1], U, ks, data) - X[1:]


def shooting_backward_pass(lin, quad, D, U, lower, upper, reg, k_warm,
                           options: ILQROptions = ILQROptions()) -> BackwardPassResult:
    """The Riccati recursion with defects ``D`` (N, n): at every knot
    :func:`~vlwip_jax.ocp.lqr.riccati_step` on ``(V_x + V_xx d_k, V_xx)``.
    ``lower``, ``upper`` (N, m): the box (``None``: unbounded); the QP bounds
    are the box minus ``U``. Returns the control law and, as in
    :func:`vlwip_jax.ocp.ilqr.backward_pass`, ``ok`` and ``hess_scale``
    (``dv1``, ``dv2`` are the zero-defect terms, not used here)."""
    if lower is None:
        inf = jnp.full_like(U, jnp.inf)
        lo, hi, qp = -inf, inf, unconstrained_qp
    else:
        lo, hi = lower - U, upper - U
        qp = functools.partial(box_qp, max_iterations=options.qp_max_iterations,
                               min_grad=options.qp_min_grad,
                               min_rel_improve=options.qp_min_rel_improve)

    def step(carry, inp):
        value, ok = carry
        A, B, lx, lu, lxx, luu, lux, d, lo_k, hi_k, kw = inp
        shifted = ValueFunction(value.vx + value.vxx @ d, value.vxx)
        value, knot = riccati_step(shifted, A, B, lx, lu, lxx, luu, lux, lo_k, hi_k, kw, reg, qp)
        return (value, ok & knot.ok), knot

    # Levenberg-Marquardt on the knots too: reg on every state's curvature.
    eye = reg * jnp.eye(quad.vxx.shape[0], dtype=quad.vxx.dtype)
    inputs = (lin.A, lin.B, quad.lx, quad.lu, quad.lxx + eye, quad.luu, quad.lux, D, lo, hi,
              k_warm)
    (_, ok), knots = lax.scan(step, (ValueFunction(quad.vx, quad.vxx + eye), jnp.asarray(True)),
                              inputs, reverse=True)
    return BackwardPassResult(knots.K, knots.kff, jnp.sum(knots.dv1), jnp.sum(knots.dv2), ok,
                              jnp.mean(knots.hess_scale))


def linear_direction(lin, K, kff, D, U, lower, upper):
    """The full step ``(dX (N+1, n), dU (N, m))`` of the LQ model:
    ``dx_0 = 0``, ``du_k = clip(kff_k + K_k dx_k)`` into ``[lower - u_k,
    upper - u_k]``, ``dx_{k+1} = A_k dx_k + B_k du_k + d_k``."""
    bounded = lower is not None
    lo = lower - U if bounded else U
    hi = upper - U if bounded else U

    def step(dx, inp):
        A, B, Kk, kk, d, lo_k, hi_k = inp
        du = kk + Kk @ dx
        if bounded:
            du = jnp.clip(du, lo_k, hi_k)
        dx_next = A @ dx + B @ du + d
        return dx_next, (dx_next, du)

    dx0 = jnp.zeros(D.shape[1], D.dtype)
    _, (dxs, dus) = lax.scan(step, dx0, (lin.A, lin.B, K, kff, D, lo, hi))
    return jnp.concatenate([dx0[None], dxs]), dus


def feedback_rollout(dynamics, x0, X, U, K, lower, upper, data):
    """Close the gaps: roll out ``u = clip(u_k + K_k (x - x_k))`` from ``x0``
    (the iLQR's :func:`~vlwip_jax.ocp.ilqr.forward_pass` with no feed-forward
    step). Returns ``(X (N+1, n), U (N, m))``, a rollout of its controls."""
    return forward_pass(dynamics, x0, X, U, K, jnp.zeros_like(U), 0.0, lower, upper, data)


def gap_closing_rollout(dynamics, x0, X, U, K, kff, D, alpha, lower, upper, data):
    """The nonlinear trial of FDDP (Mastalli et al. 2020): ``u_k = clip(u_k +
    alpha kff_k + K_k (x^_k - x_k))``, ``x^_{k+1} = f(x^_k, u_k) - (1 - alpha)
    d_k``: the gaps of the trial are ``(1 - alpha) d_k``, and the feedback
    keeps an unstable system on its knots. Returns ``(X^, U^)``."""
    bounded = lower is not None
    lo = lower if bounded else U
    hi = upper if bounded else U

    def step(x, inp):
        xr, ur, Kk, kk, d, lo_k, hi_k, k = inp
        u = ur + alpha * kk + Kk @ (x - xr)
        if bounded:
            u = jnp.clip(u, lo_k, hi_k)
        x_next = dynamics(x, u, k, data) - (1.0 - alpha) * d
        return x_next, (x_next, u)

    ks = jnp.arange(U.shape[0], dtype=jnp.int32)
    _, (xs, us) = lax.scan(step, x0, (X[:-1], U, K, kff, D, lo, hi, ks))
    return jnp.concatenate([x0[None], xs]), us


def _directional_derivative(quad, dX, dU):
    """``g^T delta``: the derivative of the quadratised ``L_A`` along the step
    ``(dX, dU)`` (``dX[0] = 0``)."""
    return (jnp.sum(quad.lx * dX[:-1]) + jnp.sum(quad.lu * dU) + quad.vx @ dX[-1])


class _Point(NamedTuple):
    """What one pass over the knots gives: defects ``D`` (N, n), constraint
    ``values`` (:class:`Multipliers`-shaped) and the objective ``cost``."""

    D: jax.Array
    values: Multipliers
    cost: jax.Array


def _evaluate(problem: Problem, X, U, data, with_defects: bool = True) -> _Point:
    """Defects, constraint rows and cost at the knots, one ``vmap`` (each of
    the problem's functions appears once here, however often it is called).
    ``with_defects=False``: zeros instead (a rollout's; the dynamics are then
    not traced, which saves compile time)."""
    def zero(x, *args):
        return jnp.zeros((0,), x.dtype)

    f_ineq, f_eq = problem.stage_ineq or zero, problem.stage_eq or zero
    t_ineq, t_eq = problem.terminal_ineq or zero, problem.terminal_eq or zero

    def knot(x, u, x_next, k):
        d = problem.dynamics(x, u, k, data) - x_next if with_defects else jnp.zeros_like(x)
        return (d, f_ineq(x, u, k, data),
                f_eq(x, u, k, data), problem.stage_cost(x, u, k, data))

    ks = jnp.arange(U.shape[0], dtype=jnp.int32)
    D, c, h, l = jax.vmap(knot)(X[:-1], U, X[1:], ks)
    xN = X[-1]
    values = Multipliers(c, h, t_ineq(xN, data), t_eq(xN, data))
    return _Point(D, values, jnp.sum(l) + problem.terminal_cost(xN, data))


def _augmented_value(point: _Point, lam: Multipliers, mu: Multipliers):
    """``L_A`` (the PHR terms of :mod:`~vlwip_jax.ocp.augmented_lagrangian`)
    at an evaluated point."""
    v = point.values

    def ineq(c, lam_, mu_):
        return jnp.sum((jnp.maximum(0.0, lam_ + mu_ * c) ** 2 - lam_**2) / (2.0 * mu_))

    def eq(h, nu_, mu_):
        return jnp.sum(nu_ * h + 0.5 * mu_ * h**2)

    return (point.cost + ineq(v.stage_ineq, lam.stage_ineq, mu.stage_ineq)
            + eq(v.stage_eq, lam.stage_eq, mu.stage_eq)
            + ineq(v.terminal_ineq, lam.terminal_ineq, mu.terminal_ineq)
            + eq(v.terminal_eq, lam.terminal_eq, mu.terminal_eq))


class _Inner(NamedTuple):
    X: jax.Array
    U: jax.Array
    point: _Point
    L: jax.Array  # L_A at (X, U)
    filter_theta: jax.Array  # (F,) filter entries: sum |d| ...
    filter_L: jax.Array  # (F,) ... and L_A
    K: jax.Array
    kff: jax.Array
    reg: jax.Array
    delta: jax.Array
    it: jax.Array
    done: jax.Array
    status: jax.Array




def _inner_solve(problem, aug, X, U, point, K, lam, mu, data, lower, upper, reg, theta_max, *,
                 options: ShootingOptions, max_iterations, cost_tol, step_tol,
                 defect_tol) -> _Inner:
    """Multiple-shooting Gauss-Newton iterations on ``L_A`` from the knots
    ``(X, U)`` (evaluated: ``point``) until stationary with the gaps below
    ``defect_tol``."""
    o = options.solver.ilqr
    dtype = X.dtype
    alphas = jnp.asarray(o.line_search_steps, dtype)
    adata = (data, lam, mu)
    gamma = options.filter_margin
    F = options.filter_size

    L = _augmented_value(point, lam, mu)
    finite = jnp.isfinite(L) & all_finite((X, point.D))
    s0 = _Inner(X=X, U=U, point=point, L=L, filter_theta=jnp.full((F,), jnp.inf, dtype),
                filter_L=jnp.full((F,), jnp.inf, dtype), K=K, kff=jnp.zeros_like(U),
                reg=jnp.asarray(reg, dtype), delta=jnp.asarray(1.0, dtype),
                it=jnp.asarray(0, jnp.int32), done=~finite,
                status=jnp.where(finite, Status.MAX_ITERATIONS,
                                 Status.NON_FINITE).astype(jnp.int32))

    def body(s: _Inner) -> _Inner:
        D = s.point.D
        lin = linearize(aug.dynamics, s.X, s.U, adata)
        quad = aug.quadratize(s.X, s.U, adata)
        finite = all_finite((lin, quad))

        def bp_cond(c):
            reg, _, bp = c
            return (~bp.ok) & (reg <= o.reg_max)

        def bp_body(c):
            reg, delta, _ = c
            bp = shooting_backward_pass(lin, quad, D, s.U, lower, upper, reg, s.kff, o)
            reg_up, delta_up = _increase(reg, delta, o)
            return jnp.where(bp.ok, reg, reg_up), jnp.where(bp.ok, delta, delta_up), bp

        dummy = BackwardPassResult(s.K, s.kff, jnp.zeros((), dtype), jnp.zeros((), dtype),
                                   jnp.asarray(False), jnp.zeros((), dtype))
        reg, delta, bp = lax.while_loop(bp_cond, bp_body, tie((s.reg, s.delta, dummy), s.L))
        clip = options.clip_direction and lower is not None
        dX, dU = linear_direction(lin, bp.K, bp.kff, D, s.U, *((lower, upper) if clip
                                                               else (None, None)))
        g = _directional_derivative(quad, dX, dU)
        theta = jnp.sum(jnp.abs(D))
        gap_max = jnp.max(jnp.abs(D), initial=0.0)

        tol = cost_tol * (1.0 + jnp.abs(s.L))
        inflate = 1.0 + reg / (bp.hess_scale + jnp.finfo(dtype).tiny)
        small_step = inflate * jnp.max(jnp.abs(dU), initial=0.0) <= step_tol * (
            1.0 + jnp.max(jnp.abs(s.U), initial=0.0))
        predicted = inflate * jnp.abs(g)  # an uphill model step is no stationary point
        stationary = (finite & bp.ok & (gap_max <= defect_tol) & (predicted < tol)
                      & small_step)
        skip = stationary | ~bp.ok | ~finite

        def trial(alpha):
            """Filter test (Waechter & Biegler 2006, simplified): an objective
            step (Armijo on L_A) where the model's decrease dominates the
            gaps, otherwise enough progress in gaps or L_A against the
            current point; never into the filter's region."""
            if options.forward == "nonlinear":
                Xn, Un = gap_closing_rollout(problem.dynamics, X[0], s.X, s.U, bp.K, bp.kff, D,
                                             alpha, lower, upper, data)
            else:
                Xn, Un = s.X + alpha * dX, s.U + alpha * dU
                if lower is not None and not clip:
                    Un = jnp.clip(Un, lower, upper)  # the box on the trial, not the LQ path
            pt = _evaluate(problem, Xn, Un, data)
            Ln = _augmented_value(pt, lam, mu)
            theta_n = jnp.sum(jnp.abs(pt.D))
            objective_step = (g < 0) & (-alpha * g > options.switching * theta)
            armijo = Ln <= s.L + o.armijo * alpha * g
            progress = (theta_n <= (1.0 - gamma) * theta) | (Ln <= s.L - gamma * theta)
            not_dominated = jnp.all((theta_n < (1.0 - gamma) * s.filter_theta)
                                    | (Ln < s.filter_L - gamma * s.filter_theta))
            ok = ((theta_n <= theta_max) & not_dominated
                  & jnp.where(objective_step, armijo, progress)
                  & jnp.isfinite(Ln) & all_finite(pt))
            return Xn, Un, pt, Ln, objective_step, ok

        def ls_cond(c):
            i, *_, ok = c
            return (~ok) & (i < alphas.shape[0])

        def ls_body(c):
            return (c[0] + 1, *trial(alphas[c[0]]))

        first = jnp.where(skip, alphas.shape[0], 0)
        _, Xn, Un, pt, Ln, f_type, accepted = lax.while_loop(
            ls_cond, ls_body, tie((first, s.X, s.U, s.point, s.L, jnp.asarray(False),
                                   jnp.asarray(False)), s.L))
        accepted = accepted & ~skip
        floor = (finite & bp.ok & ~stationary & ~accepted & (predicted < tol)
                 & (gap_max <= defect_tol))
        stationary = stationary | floor
        # A gap-reducing step enters the current point into the filter.
        add = accepted & ~f_type
        slot = s.it % F
        filter_theta = jnp.where(add, s.filter_theta.at[slot].set(theta), s.filter_theta)
        filter_L = jnp.where(add, s.filter_L.at[slot].set(s.L), s.filter_L)

        reg_dn, delta_dn = _decrease(reg, delta, o)
        reg_up, delta_up = _increase(reg, delta, o)
        reg_new = jnp.where(accepted, reg_dn, jnp.where(stationary, reg, reg_up))
        delta_new = jnp.where(accepted, delta_dn, jnp.where(stationary, delta, delta_up))
        failed = ~stationary & ~accepted & (reg_new > o.reg_max)
        it = s.it + 1
        status = jnp.select(
            [~finite, stationary, failed, it >= max_iterations],
            [Status.NON_FINITE, Status.CONVERGED, Status.LINE_SEARCH_FAILED,
             Status.MAX_ITERATIONS], Status.MAX_ITERATIONS).astype(jnp.int32)
        keep = functools.partial(jnp.where, accepted)
        return _Inner(
            X=keep(Xn, s.X), U=keep(Un, s.U),
            point=jax.tree_util.tree_map(keep, pt, s.point), L=keep(Ln, s.L),
            filter_theta=filter_theta, filter_L=filter_L,
            K=jnp.where(bp.ok, bp.K, s.K), kff=jnp.where(bp.ok, bp.kff, s.kff),
            reg=reg_new, delta=delta_new, it=it, done=~finite | stationary | failed,
            status=status)

    def cond(s: _Inner):
        return (~s.done) & (s.it < max_iterations)

    return lax.while_loop(cond, body, tie(s0, L))


class _Outer(NamedTuple):
    X: jax.Array
    U: jax.Array
    point: _Point
    K: jax.Array
    lam: Multipliers
    mu: Multipliers
    prev_viol: Multipliers
    viol: jax.Array
    capped: jax.Array
    reg: jax.Array
    outer: jax.Array
    inner: jax.Array
    done: jax.Array
    status: jax.Array


@planner_jit(static_argnames=("problem", "options"))
def solve_shooting(problem: Problem, x0: jax.Array, U_init: jax.Array, data=None,
                   X_init: Optional[jax.Array] = None,
                   options: ShootingOptions = ShootingOptions(),
                   multipliers: Optional[Multipliers] = None,
                   penalties: Optional[Multipliers] = None) -> Solution:
    """Solve ``problem`` by multiple-shooting AL-iLQR.

    Args:
      problem: :class:`Problem` (static, hashed by identity).
      x0: start state (n,).
      U_init: initial controls (N, m) (clipped into the box).
      data: pytree of problem numbers.
      X_init: initial state knots (N+1, n) (row 0 replaced by ``x0``);
        ``None``: the rollout of ``U_init``. Whether it is given is static.
      options: :class:`ShootingOptions` (static).
      multipliers, penalties: a warm start of the PHR multipliers and
        penalties (:class:`Multipliers`-shaped, e.g. a neighbouring
        problem's ``Solution.multipliers`` / ``.penalties``); ``None``: zeros
        and ``solver.penalty_init``. From a converged neighbour's plan with
        zero multipliers the first inner solve minimises the cost plus a
        quadratic penalty, whose minimiser is not that plan, and walks away
        from it; with its multipliers it starts near a KKT point (on T3: 2-30
        iterations instead of 46-156). Whether each is given is static.

    Returns:
      :class:`Solution` (the fields of :func:`vlwip_jax.ocp.solve`):
      ``states`` a rollout of ``controls`` (the gaps closed by the feedback
      policy), ``cost`` and ``max_violation`` of the constraint rows on that
      rollout; ``converged`` only if the last inner solve was stationary
      with gaps and violations ``<= constraint_tol`` and the rollout's
      violation is too. ``inner_iterations`` counts Gauss-Newton iterations.
      Never raises on numerical failure.
    """
    if options.forward not in ("linear", "nonlinear"):
        raise ValueError(f"ShootingOptions.forward must be 'linear' or 'nonlinear', got "
                         f"{options.forward!r}")
    so = options.solver
    N, n, m = problem.horizon, problem.state_dim, problem.control_dim
    x0 = jnp.asarray(x0)
    dtype = x0.dtype if jnp.issubdtype(x0.dtype, jnp.floating) else jnp.result_type(float)
    x0 = x0.astype(dtype)
    U_init = jnp.asarray(U_init, dtype)
    if x0.shape != (n,) or U_init.shape != (N, m):
        raise ValueError(f"expected x0 ({n},) and U_init ({N}, {m}), got "
                         f"{x0.shape} and {U_init.shape}")
    lo, hi = control_limits(problem, data, dtype)
    U0 = U_init if lo is None else jnp.clip(U_init, lo, hi)
    if X_init is None:
        X0 = feedback_rollout(problem.dynamics, x0, jnp.zeros((N + 1, n), dtype), U0,
                              jnp.zeros((N, m, n), dtype), lo, hi, data)[0]
    else:
        X0 = jnp.asarray(X_init, dtype)
        if X0.shape != (N + 1, n):
            raise ValueError(f"expected X_init ({N + 1}, {n}), got {X0.shape}")
        X0 = X0.at[0].set(x0)

    aug = augmented_problem(problem)
    point0 = _evaluate(problem, X0, U0, data)
    lam0 = (jax.tree_util.tree_map(jnp.zeros_like, point0.values) if multipliers is None
            else jax.tree_util.tree_map(lambda a, b: jnp.asarray(b, a.dtype).reshape(a.shape),
                                        point0.values, multipliers))
    mu0 = (jax.tree_util.tree_map(lambda a: jnp.full_like(a, so.penalty_init), point0.values)
           if penalties is None else
           jax.tree_util.tree_map(lambda a, b: jnp.asarray(b, a.dtype).reshape(a.shape),
                                  point0.values, penalties))
    inf_viol = jax.tree_util.tree_map(lambda a: jnp.full_like(a, jnp.inf), point0.values)
    tol = so.constraint_tol
    theta_max = options.theta_max_factor * jnp.maximum(1.0, jnp.sum(jnp.abs(point0.D)))

    state = _Outer(
        X=X0, U=U0, point=point0, K=jnp.zeros((N, m, n), dtype), lam=lam0, mu=mu0,
        prev_viol=inf_viol, viol=jnp.asarray(jnp.inf, dtype), capped=jnp.asarray(False),
        reg=jnp.asarray(so.ilqr.reg_init, dtype), outer=jnp.asarray(0, jnp.int32),
        inner=jnp.asarray(0, jnp.int32), done=jnp.asarray(False),
        status=jnp.asarray(Status.MAX_ITERATIONS, jnp.int32))

    def body(s: _Outer) -> _Outer:
        loose = (s.viol > tol) & ~s.capped
        remaining = jnp.minimum(so.ilqr.max_iterations, so.max_total_iterations - s.inner)
        res = _inner_solve(
            problem, aug, s.X, s.U, s.point, s.K, s.lam, s.mu, data, lo, hi, s.reg, theta_max,
            options=options, max_iterations=remaining,
            cost_tol=jnp.where(loose, max(so.intermediate_cost_tol, so.ilqr.cost_tol),
                               so.ilqr.cost_tol),
            step_tol=jnp.where(loose, max(so.intermediate_step_tol, so.ilqr.step_tol),
                               so.ilqr.step_tol),
            defect_tol=jnp.where(loose & jnp.isfinite(s.viol), jnp.maximum(tol, 0.1 * s.viol),
                                 tol))
        vals = res.point.values
        viol = violations(vals)
        gap = jnp.max(jnp.abs(res.point.D), initial=0.0)
        max_viol = jnp.maximum(tree_max(viol), gap)
        lam = update_multipliers(s.lam, s.mu, vals, so.multiplier_max)
        # A failed inner solve (no step found, the regularisation at its cap)
        # says nothing about the penalties: keep them, and restart its
        # regularisation.
        failed = res.status == Status.LINE_SEARCH_FAILED
        stalled = jax.tree_util.tree_map(
            lambda v, pv: (v > tol) & (v > so.stall_ratio * pv) & ~failed, viol, s.prev_viol)
        mu = jax.tree_util.tree_map(
            lambda mu_, st: jnp.where(st, jnp.minimum(mu_ * so.penalty_scale, so.penalty_max),
                                      mu_), s.mu, stalled)

        def all_violated_capped(mu_tree):
            rows = jax.tree_util.tree_map(
                lambda v, mu_: jnp.all(jnp.where(v > tol, mu_ >= so.penalty_max, True)),
                viol, mu_tree)
            return (tree_max(viol) > tol) & jnp.all(jnp.stack(jax.tree_util.tree_leaves(rows)))

        infeasible = (s.capped & all_violated_capped(s.mu)
                      & (max_viol > so.stall_ratio * s.viol))
        if so.verbose:
            jax.debug.print(
                "shooting outer {o:3d}  L_A {c:.6e}  max viol {v:.3e}  gap {g:.1e}  inner {i:4d}"
                " (status {st})  max penalty {mu:.1e}  reg {r:.1e}",
                o=s.outer + 1, c=res.L, v=max_viol, g=gap, i=res.it, st=res.status,
                mu=tree_max(mu), r=res.reg)
        inner_total = s.inner + res.it
        non_finite = res.status == Status.NON_FINITE
        converged = (max_viol <= tol) & (res.status == Status.CONVERGED)
        outer = s.outer + 1
        out_of_iterations = ((outer >= so.max_outer_iterations)
                             | (inner_total >= so.max_total_iterations))
        done = converged | non_finite | infeasible | out_of_iterations
        status = jnp.select(
            [converged, non_finite, infeasible, res.status == Status.LINE_SEARCH_FAILED],
            [Status.CONVERGED, Status.NON_FINITE, Status.INFEASIBLE,
             Status.LINE_SEARCH_FAILED], Status.MAX_ITERATIONS).astype(jnp.int32)
        return _Outer(X=res.X, U=res.U, point=res.point, K=res.K, lam=lam, mu=mu,
                      prev_viol=viol, viol=max_viol, capped=all_violated_capped(mu),
                      reg=jnp.where(failed, so.ilqr.reg_init, res.reg), outer=outer,
                      inner=inner_total, done=done, status=status)

    ref = sum(jnp.sum(jnp.asarray(leaf, dtype)) for leaf in
              jax.tree_util.tree_leaves((x0, U0, X0, data)))
    s = lax.while_loop(lambda s: ~s.done, body, tie(state, ref))

    X, U = feedback_rollout(problem.dynamics, x0, s.X, s.U, s.K, lo, hi, data)
    point = _evaluate(problem, X, U, data, with_defects=False)
    viol = jnp.where(all_finite(point.values), tree_max(violations(point.values)), jnp.nan)
    converged = (s.status == Status.CONVERGED) & (viol <= tol)
    status = jnp.where((s.status == Status.CONVERGED) & ~converged, Status.MAX_ITERATIONS,
                       s.status).astype(jnp.int32)
    return Solution(states=X, controls=U, gains=s.K, multipliers=s.lam, penalties=s.mu,
                    cost=point.cost, max_violation=viol, outer_iterations=s.outer,
                    inner_iterations=s.inner, converged=converged, status=status)
