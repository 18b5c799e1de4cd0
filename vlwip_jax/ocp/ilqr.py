"""Iterative LQR with exact box control limits, as a few pure functions.

Notation (shapes for horizon ``N``, state size ``n``, control size ``m``):
``X`` (N+1, n) states, ``U`` (N, m) controls, ``k`` the knot index, ``data`` a
pytree of problem numbers. Dynamics ``f(x, u, k, data) -> (n,)``, stage cost
``l(x, u, k, data) -> ()``, terminal cost ``l_f(x, data) -> ()``.

One iteration (Tassa, Erez & Todorov, IROS 2012; Tassa, Mansard & Todorov,
ICRA 2014 for the box):

1. :func:`linearize` the dynamics (``A_k = df/dx``, ``B_k = df/du``, ``jacfwd``
   vmapped over time) and :func:`quadratize` the cost (``jax.hessian``
   vmapped over time) along ``(X, U)`` -- iLQR, i.e. no dynamics Hessians;
2. :func:`backward_pass`: the Riccati recursion (:mod:`vlwip_jax.ocp.lqr`);
   at every knot the control step solves the box QP
   ``min_du 0.5 du^T (Q_uu + rho I) du + Q_u^T du, lower - u_k <= du <= upper - u_k``
   by projected Newton (:func:`vlwip_jax.ocp.box_qp.box_qp`); the feedback
   gain acts on the free controls only. A failed factorisation raises the
   Levenberg-Marquardt regularisation ``rho`` and repeats the pass;
3. :func:`forward_pass` with a line search on ``alpha``:
   ``u = clip(u_k + alpha kff_k + K_k (x - x_k), lower, upper)``; the first
   ``alpha`` whose actual decrease is at least ``armijo`` times the expected
   decrease ``-(alpha dV_1 + alpha^2 dV_2)`` is accepted and ``rho`` is
   lowered; if none is, ``rho`` is raised.

Everything runs inside ``jax.jit`` (``lax.while_loop`` over iterations,
``lax.scan`` over time) and can be ``vmap``-ed over ``x0``, ``U`` and ``data``.
"""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
from jax import lax

from vlwip_jax.ocp.box_qp import box_qp, unconstrained_qp
from vlwip_jax.ocp.compilation import planner_jit
from vlwip_jax.ocp.lqr import BackwardPassResult, LinearModel, QuadraticModel, riccati_recursion
from vlwip_jax.ocp.problem import ILQROptions, ILQRSolution, Status
from vlwip_jax.ocp.pytree import all_finite, tie

__all__ = ["rollout", "trajectory_cost", "linearize", "quadratize", "backward_pass",
           "forward_pass", "ilqr", "ilqr_core"]


def _knots(U: jax.Array) -> jax.Array:
    return jnp.arange(U.shape[0], dtype=jnp.int32)


def rollout(dynamics: Callable, x0: jax.Array, U: jax.Array, data) -> jax.Array:
    """States ``X`` (N+1, n) from ``x0`` (n,) under open-loop ``U`` (N, m)."""

    def step(x, inp):
        u, k = inp
        x_next = dynamics(x, u, k, data)
        return x_next, x_next

    _, xs = lax.scan(step, x0, (U, _knots(U)))
    return jnp.concatenate([x0[None], xs])


def trajectory_cost(stage_cost: Callable, terminal_cost: Callable, X: jax.Array,
                    U: jax.Array, data) -> jax.Array:
    """``sum_k l(x_k, u_k, k, data) + l_f(x_N, data)``, a scalar."""
    stage = jax.vmap(stage_cost, in_axes=(0, 0, 0, None))(X[:-1], U, _knots(U), data)
    return jnp.sum(stage) + terminal_cost(X[-1], data)


def linearize(dynamics: Callable, X: jax.Array, U: jax.Array, data) -> LinearModel:
    """Jacobians ``A_k = df/dx``, ``B_k = df/du`` at ``(x_k, u_k)``, ``k < N``."""
    jac = jax.jacfwd(dynamics, argnums=(0, 1))
    A, B = jax.vmap(jac, in_axes=(0, 0, 0, None))(X[:-1], U, _knots(U), data)
    return LinearModel(A, B)


def quadratize(stage_cost: Callable, terminal_cost: Callable, X: jax.Array,
               U: jax.Array, data) -> QuadraticModel:
    """Exact gradients and Hessians of the costs (``jax.hessian``, vmapped)."""

    def stage(x, u, k):
        lx, lu = jax.grad(stage_cost, argnums=(0, 1))(x, u, k, data)
        (lxx, _), (lux, luu) = jax.hessian(stage_cost, argnums=(0, 1))(x, u, k, data)
        return lx, lu, lxx, luu, lux

    lx, lu, lxx, luu, lux = jax.vmap(stage)(X[:-1], U, _knots(U))
    vx = jax.grad(terminal_cost)(X[-1], data)
    vxx = jax.hessian(terminal_cost)(X[-1], data)
    return QuadraticModel(lx, lu, lxx, luu, lux, vx, vxx)


def backward_pass(lin: LinearModel, quad: QuadraticModel, U: jax.Array,
                  lower: Optional[jax.Array], upper: Optional[jax.Array],
                  reg: jax.Array, k_warm: jax.Array,
                  options: ILQROptions = ILQROptions()) -> BackwardPassResult:
    """The Riccati recursion (:func:`vlwip_jax.ocp.lqr.riccati_recursion`) with
    the projected-Newton box QP on the step bounds ``lower - U``, ``upper - U``
    (``None``: unbounded, plain Cholesky), warm-started from ``k_warm`` (N, m).
    ``ok`` is False if any ``Q_uu + reg I`` (free block) is not positive definite."""
    if lower is None:
        inf = jnp.full_like(U, jnp.inf)
        return riccati_recursion(lin, quad, -inf, inf, reg, unconstrained_qp, k_warm)
    qp = functools.partial(box_qp, max_iterations=options.qp_max_iterations,
                           min_grad=options.qp_min_grad,
                           min_rel_improve=options.qp_min_rel_improve)
    return riccati_recursion(lin, quad, lower - U, upper - U, reg, qp, k_warm)


def forward_pass(dynamics: Callable, x0: jax.Array, X: jax.Array, U: jax.Array,
                 K: jax.Array, kff: jax.Array, alpha, lower: Optional[jax.Array],
                 upper: Optional[jax.Array], data) -> tuple[jax.Array, jax.Array]:
    """Closed-loop rollout ``u = clip(u_k + alpha kff_k + K_k (x - x_k))``.

    Returns the new ``(X (N+1, n), U (N, m))``; ``U`` is inside the box."""
    bounded = lower is not None
    if not bounded:
        lower = upper = U

    def step(x, inp):
        xr, ur, Kk, kk, lo, hi, k = inp
        u = ur + alpha * kk + Kk @ (x - xr)
        if bounded:
            u = jnp.clip(u, lo, hi)
        x_next = dynamics(x, u, k, data)
        return x_next, (x_next, u)

    _, (xs, us) = lax.scan(step, x0, (X[:-1], U, K, kff, lower, upper, _knots(U)))
    return jnp.concatenate([x0[None], xs]), us


class _State(NamedTuple):
    X: jax.Array
    U: jax.Array
    J: jax.Array
    lin: LinearModel
    quad: QuadraticModel
    K: jax.Array
    kff: jax.Array
    reg: jax.Array
    delta: jax.Array
    it: jax.Array
    fresh: jax.Array  # lin/quad belong to (X, U)
    done: jax.Array
    status: jax.Array


def _increase(reg, delta, o: ILQROptions):
    delta = jnp.maximum(o.reg_factor, delta * o.reg_factor)
    return jnp.maximum(o.reg_min, reg * delta), delta


def _decrease(reg, delta, o: ILQROptions):
    delta = jnp.minimum(1.0 / o.reg_factor, delta / o.reg_factor)
    reg = reg * delta
    return jnp.where(reg > o.reg_min, reg, 0.0), delta


def ilqr_core(dynamics, stage_cost, terminal_cost, x0, U, data, lower, upper, *,
          options: ILQROptions, quadratize_fn=None, reg=None,
          max_iterations=None, cost_tol=None, step_tol=None, gains=None) -> ILQRSolution:
    """:func:`ilqr` without the ``jit`` and the argument checks, for use inside
    other jitted solvers; ``max_iterations``, ``cost_tol`` and ``step_tol``
    (traced) override ``options``. ``gains`` (N, m, n): returned if no
    backward pass succeeds (default zeros; an outer loop passes its last)."""
    o = options
    max_it = o.max_iterations if max_iterations is None else max_iterations
    cost_tol = o.cost_tol if cost_tol is None else cost_tol
    step_tol = o.step_tol if step_tol is None else step_tol
    dtype = x0.dtype
    if quadratize_fn is None:
        quadratize_fn = functools.partial(quadratize, stage_cost, terminal_cost)
    bounded = lower is not None
    if bounded:
        U = jnp.clip(U, lower, upper)
    N, m = U.shape
    n = x0.shape[0]
    alphas = jnp.asarray(o.line_search_steps, dtype)

    def cost_of(X, U):
        return trajectory_cost(stage_cost, terminal_cost, X, U, data)

    def derivatives(X, U):
        return linearize(dynamics, X, U, data), quadratize_fn(X, U, data)

    X = rollout(dynamics, x0, U, data)
    J = cost_of(X, U)
    z = functools.partial(jnp.zeros, dtype=dtype)  # placeholders; computed in the loop
    lin = LinearModel(z((N, n, n)), z((N, n, m)))
    quad = QuadraticModel(z((N, n)), z((N, m)), z((N, n, n)), z((N, m, m)), z((N, m, n)),
                          z((n,)), z((n, n)))
    finite = jnp.isfinite(J) & all_finite(X)
    reg0 = jnp.asarray(o.reg_init if reg is None else reg, dtype)
    state = _State(
        X=X, U=U, J=J, lin=lin, quad=quad,
        K=jnp.zeros((N, m, n), dtype) if gains is None else jnp.asarray(gains, dtype),
        kff=jnp.zeros((N, m), dtype), reg=reg0, delta=jnp.asarray(1.0, dtype), it=jnp.asarray(0, jnp.int32),
        fresh=jnp.asarray(False),
        done=~finite,
        status=jnp.where(finite, Status.MAX_ITERATIONS, Status.NON_FINITE).astype(jnp.int32),
    )

    def regularised_backward(s: _State):
        """Backward pass, raising ``reg`` until every Cholesky succeeds."""
        dummy = BackwardPassResult(s.K, s.kff, jnp.zeros((), dtype),
                                   jnp.zeros((), dtype), jnp.asarray(False),
                                   jnp.zeros((), dtype))

        def cond(c):
            reg, _, bp = c
            return (~bp.ok) & (reg <= o.reg_max)

        def body(c):
            reg, delta, _ = c
            bp = backward_pass(s.lin, s.quad, s.U, lower, upper, reg, s.kff, o)
            reg_up, delta_up = _increase(reg, delta, o)
            return (jnp.where(bp.ok, reg, reg_up), jnp.where(bp.ok, delta, delta_up), bp)

        return lax.while_loop(cond, body, tie((s.reg, s.delta, dummy), s.J))

    def line_search(s: _State, bp: BackwardPassResult, skip):
        """First ``alpha`` with sufficient decrease: ``(X, U, J, accepted)``;
        ``skip`` (traced bool) tries none (sequential variant)."""
        def trial(alpha):
            Xn, Un = forward_pass(dynamics, x0, s.X, s.U, bp.K, bp.kff, alpha,
                                  lower, upper, data)
            Jn = cost_of(Xn, Un)
            expected = -(alpha * bp.dv1 + alpha**2 * bp.dv2)
            ok = (jnp.isfinite(Jn) & all_finite(Xn) & (expected > 0)
                  & (s.J - Jn >= o.armijo * expected))
            return Xn, Un, Jn, ok

        if o.parallel_line_search:
            Xs, Us, Js, oks = jax.vmap(trial)(alphas)
            i = jnp.argmax(oks)
            return Xs[i], Us[i], Js[i], jnp.any(oks)

        def cond(c):
            i, _, _, _, ok = c
            return (~ok) & (i < alphas.shape[0])

        def body(c):
            i = c[0]
            Xn, Un, Jn, ok = trial(alphas[i])
            return i + 1, Xn, Un, Jn, ok

        first = jnp.where(skip, alphas.shape[0], 0)
        _, Xn, Un, Jn, ok = lax.while_loop(
            cond, body, tie((first, s.X, s.U, s.J, jnp.asarray(False)), s.J))
        return Xn, Un, Jn, ok

    def body(s: _State) -> _State:
        lin, quad = lax.cond(s.fresh, lambda: (s.lin, s.quad), lambda: derivatives(s.X, s.U))
        s = s._replace(lin=lin, quad=quad)
        finite = all_finite((lin, quad))
        reg, delta, bp = regularised_backward(s)
        tol = cost_tol * (1.0 + jnp.abs(s.J))
        expected = -(bp.dv1 + bp.dv2)
        # A large regularisation shrinks step and predicted decrease (~1/reg):
        # judge stationarity by estimates of the unregularised ones.
        inflate = 1.0 + reg / (bp.hess_scale + jnp.finfo(dtype).tiny)
        expected_unreg = inflate * expected
        small_step = inflate * jnp.max(jnp.abs(bp.kff), initial=0.0) <= step_tol * (
            1.0 + jnp.max(jnp.abs(s.U), initial=0.0))
        # Converged: nothing to gain by the model and (almost) no step to take.
        stationary = finite & bp.ok & (expected_unreg < tol) & small_step
        Xn, Un, Jn, accepted = line_search(s, bp, stationary | ~bp.ok | ~finite)
        accepted = accepted & bp.ok & ~stationary & finite
        small_change = accepted & (s.J - Jn < tol) & small_step
        # Noise floor: the model predicts a negligible decrease and no step
        # size achieves even that.
        floor = finite & bp.ok & ~stationary & ~accepted & (expected_unreg < tol)
        stationary = stationary | floor

        reg_dn, delta_dn = _decrease(reg, delta, o)
        reg_up, delta_up = _increase(reg, delta, o)
        reg_new = jnp.where(accepted, reg_dn, jnp.where(stationary, reg, reg_up))
        delta_new = jnp.where(accepted, delta_dn, jnp.where(stationary, delta, delta_up))
        failed = ~stationary & ~accepted & (reg_new > o.reg_max)

        X = jnp.where(accepted, Xn, s.X)
        U = jnp.where(accepted, Un, s.U)
        J = jnp.where(accepted, Jn, s.J)
        it = s.it + 1
        converged = stationary | small_change
        status = jnp.select(
            [~finite, converged, failed, it >= max_it],
            [Status.NON_FINITE, Status.CONVERGED, Status.LINE_SEARCH_FAILED,
             Status.MAX_ITERATIONS],
            Status.MAX_ITERATIONS).astype(jnp.int32)
        done = ~finite | converged | failed
        K = jnp.where(bp.ok, bp.K, s.K)
        kff = jnp.where(bp.ok, bp.kff, s.kff)
        return _State(X, U, J, lin, quad, K, kff, reg_new, delta_new, it, ~accepted,
                      done, status)

    def cond(s: _State):
        return (~s.done) & (s.it < max_it)

    s = lax.while_loop(cond, body, tie(state, J))
    return ILQRSolution(
        states=s.X, controls=s.U, gains=s.K, cost=s.J, iterations=s.it,
        converged=s.status == Status.CONVERGED, status=s.status, reg=s.reg)


@planner_jit(static_argnames=(
    "dynamics", "stage_cost", "terminal_cost", "options", "quadratize_fn"))
def ilqr(dynamics: Callable, stage_cost: Callable, terminal_cost: Callable,
         x0: jax.Array, U: jax.Array, data=None, lower: Optional[jax.Array] = None,
         upper: Optional[jax.Array] = None, *, options: ILQROptions = ILQROptions(),
         quadratize_fn: Optional[Callable] = None, reg=None) -> ILQRSolution:
    """Box-constrained iLQR from the open-loop guess ``U`` (N, m).

    Args:
      dynamics: ``f(x, u, k, data) -> (n,)`` (static, hashed by identity).
      stage_cost: ``l(x, u, k, data) -> ()`` (static).
      terminal_cost: ``l_f(x, data) -> ()`` (static).
      x0: start state (n,).
      U: initial controls (N, m); clipped into the box.
      data: pytree of problem numbers passed to every function.
      lower, upper: box limits (N, m) or ``None`` (both ``None``: unbounded).
      options: :class:`ILQROptions` (static).
      quadratize_fn: optional ``(X, U, data) -> QuadraticModel`` replacing the
        exact :func:`quadratize` (e.g. Gauss-Newton terms; static).
      reg: initial regularisation (traced), default ``options.reg_init``.

    Returns:
      :class:`ILQRSolution`; ``status`` per :class:`Status`.
    """
    if (lower is None) != (upper is None):
        raise ValueError("give both lower and upper, or neither")
    if lower is not None:
        lower = jnp.broadcast_to(jnp.asarray(lower, x0.dtype), U.shape)
        upper = jnp.broadcast_to(jnp.asarray(upper, x0.dtype), U.shape)
    return ilqr_core(dynamics, stage_cost, terminal_cost, x0, U, data, lower, upper,
                 options=options, quadratize_fn=quadratize_fn, reg=reg)
