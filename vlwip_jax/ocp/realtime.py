"""Real-time iteration (RTI) of the augmented-Lagrangian iLQR, for MPC.

An MPC that replans at every control step from a warm start shifted by one
step is already close to the new optimum, so instead of iterating to
convergence (:func:`vlwip_jax.ocp.augmented_lagrangian.solve`) it runs a
*fixed* small number of iterations per step (Diehl et al. 2005):

1. :func:`rti_solve` does ``iterations`` iLQR iterations on the augmented
   Lagrangian ``L_A(X, U; lambda, mu)`` with the given (warm) multipliers and
   penalties: rollout, Jacobians, Gauss-Newton quadratisation, the Riccati
   recursion (:mod:`vlwip_jax.ocp.lqr`) with the box QP in closed form
   (:func:`~vlwip_jax.ocp.box_qp.box_qp_enumerate`: no ``while_loop``), and a
   line search over a fixed set of step sizes evaluated in parallel (the best
   decrease of ``L_A`` wins; ``alpha = 0``, keeping the warm start, is always
   a candidate);
2. one Powell-Hestenes-Rockafellar multiplier update, the penalties kept
   (an MPC warm-starts them too, from a converged initial solve).

There is no data-dependent loop: the cost of a step is fixed, which is what
real time needs, and ``vmap`` over many closed loops costs no padding.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from vlwip_jax.ocp import augmented_lagrangian as al
from vlwip_jax.ocp.box_qp import box_qp_enumerate
from vlwip_jax.ocp.ilqr import forward_pass, linearize, rollout, trajectory_cost
from vlwip_jax.ocp.lqr import riccati_recursion
from vlwip_jax.ocp.problem import Multipliers, Problem, control_limits
from vlwip_jax.ocp.pytree import all_finite, tree_max

__all__ = ["RTIResult", "rti_solve", "DEFAULT_ALPHAS"]

DEFAULT_ALPHAS = (1.0, 0.5, 0.25, 0.1)  # line-search step sizes tried in parallel


class RTIResult(NamedTuple):
    """Result of :func:`rti_solve`.

    Attributes:
      states: ``(N+1, n)`` rollout of ``controls`` from ``x0``.
      controls: ``(N, m)`` inside the box.
      gains: ``(N, m, n)`` feedback gains of the last backward pass.
      multipliers, penalties: :class:`Multipliers` after the PHR update.
      cost: objective ``()`` (no augmented-Lagrangian terms).
      merit: augmented Lagrangian ``()`` at the returned trajectory (with the
        multipliers it was minimised for).
      max_violation: ``()`` largest constraint violation of the returned plan.
      expected_decrease: ``()`` model-predicted decrease of the last
        iteration's full step (a stationarity measure, ``>= 0``).
      accepted: ``()`` bool, the last iteration took a step (``alpha > 0``).
      finite: ``()`` bool, everything returned is finite and every backward
        pass was well posed.
    """

    states: jax.Array
    controls: jax.Array
    gains: jax.Array
    multipliers: Multipliers
    penalties: Multipliers
    cost: jax.Array
    merit: jax.Array
    max_violation: jax.Array
    expected_decrease: jax.Array
    accepted: jax.Array
    finite: jax.Array


def rti_solve(problem: Problem, x0: jax.Array, U: jax.Array, multipliers: Multipliers,
              penalties: Multipliers, data, *, iterations: int = 1,
              alphas: tuple[float, ...] = DEFAULT_ALPHAS, reg: float = 0.0,
              update_multipliers: bool = True, multiplier_max: float = float("inf"),
              X_warm=None, K_warm=None) -> RTIResult:
    """A fixed number of AL-iLQR iterations from a warm start (pure, not jitted:
    call it inside a jitted MPC step; ``problem``, ``iterations``, ``alphas``
    are static).

    Args:
      problem: :class:`Problem` (the box ``control_bounds`` is required).
      x0: start state (n,).
      U: warm-start controls (N, m) (clipped into the box).
      multipliers, penalties: warm :class:`Multipliers` (rows as
        :func:`~vlwip_jax.ocp.augmented_lagrangian.constraint_values`), e.g.
        from a converged :func:`~vlwip_jax.ocp.augmented_lagrangian.solve` shifted in time.
      data: problem data pytree.
      iterations: iLQR iterations (static int >= 1).
      alphas: line-search step sizes, all tried (``alpha = 0`` is implied).
      reg: constant regularisation added to ``Q_uu``.
      update_multipliers: apply one PHR multiplier update at the end.
      multiplier_max: bound on ``|lambda|`` in that update (default: none).
      X_warm, K_warm: optional warm-start states (N+1, n) and gains (N, m, n)
        (give both or neither): the first rollout then follows the warm plan
        with its feedback, ``u_k = clip(U_k + K_k (x_k - X_warm_k))``, instead
        of open loop -- from a perturbed start an open-loop rollout of an
        unstable system's plan diverges over a long horizon. The open-loop
        rollout is computed too and is the start instead where the feedback
        rollout is non-finite or has the higher merit (saturated feedback on
        a noisy start can make it diverge).

    Returns:
      :class:`RTIResult`. Never raises on numerical failure: ``finite`` says
      whether to trust it.
    """
    if problem.control_bounds is None:
        raise ValueError("rti_solve needs a problem with control_bounds")
    if not (isinstance(iterations, int) and iterations >= 1):
        raise ValueError(f"iterations must be an int >= 1, got {iterations!r}")
    N, n, m = problem.horizon, problem.state_dim, problem.control_dim
    if x0.shape != (n,) or U.shape != (N, m):
        raise ValueError(f"expected x0 ({n},) and U ({N}, {m}), got {x0.shape} and {U.shape}")
    dtype = x0.dtype
    aug_dynamics, aug_cost, aug_terminal, aug_quad = al.augmented_problem(problem)
    lo, hi = control_limits(problem, data, dtype)
    U = jnp.clip(U, lo, hi)
    adata = (data, multipliers, penalties)
    a = jnp.asarray((0.0,) + tuple(alphas), dtype)

    def merit_of(X, U):
        return trajectory_cost(aug_cost, aug_terminal, X, U, adata)

    if (X_warm is None) != (K_warm is None):
        raise ValueError("give both X_warm and K_warm, or neither")
    X = rollout(aug_dynamics, x0, U, adata)
    J = merit_of(X, U)
    J = jnp.where(jnp.isfinite(J) & all_finite(X), J, jnp.inf)
    if X_warm is not None:
        # the feedback rollout usually stays near the warm plan; where it does
        # not (non-finite, or a higher merit: e.g. saturated feedback on a
        # noisy start), the open-loop rollout is the start instead
        Xf, Uf = forward_pass(aug_dynamics, x0, X_warm, U, K_warm, jnp.zeros_like(U), 0.0,
                              lo, hi, adata)
        Jf = merit_of(Xf, Uf)
        use_f = jnp.isfinite(Jf) & all_finite(Xf) & ~(Jf > J)
        X = jnp.where(use_f, Xf, X)
        U = jnp.where(use_f, Uf, U)
        J = jnp.where(use_f, Jf, J)
    zero = jnp.zeros((), dtype)
    init = (X, U, J, jnp.zeros((N, m, n), dtype), zero, jnp.asarray(False),
            all_finite((X, J)))

    def iteration(_, carry):
        X, U, J, _, _, _, ok = carry
        lin = linearize(aug_dynamics, X, U, adata)
        quad = aug_quad(X, U, adata)
        K, kff, dv1, dv2, bp_ok, _ = riccati_recursion(lin, quad, lo - U, hi - U,
                                                       jnp.asarray(reg, dtype), box_qp_enumerate)

        def trial(alpha):
            Xn, Un = forward_pass(aug_dynamics, x0, X, U, K, kff, alpha, lo, hi, adata)
            Jn = merit_of(Xn, Un)
            return Xn, Un, jnp.where(jnp.isfinite(Jn) & all_finite(Xn), Jn, jnp.inf)

        Xs, Us, Js = jax.vmap(trial)(a[1:])
        Js = jnp.concatenate([J[None], Js])
        i = jnp.argmin(jnp.where(bp_ok, Js, jnp.inf).at[0].set(J))
        take = i > 0
        Xn = jnp.where(take, Xs[jnp.maximum(i - 1, 0)], X)
        Un = jnp.where(take, Us[jnp.maximum(i - 1, 0)], U)
        ok = ok & bp_ok & all_finite((lin, quad, K, kff))
        return Xn, Un, Js[i], K, -(dv1 + dv2), take, ok

    X, U, merit, K, expected, accepted, ok = jax.lax.fori_loop(0, iterations, iteration, init)
    vals = al.constraint_values(problem, X, U, data)
    max_viol = tree_max(al.violations(vals))
    lam, mu = multipliers, penalties
    if update_multipliers:
        lam = al.update_multipliers(lam, mu, vals, multiplier_max)
    cost = trajectory_cost(problem.stage_cost, problem.terminal_cost, X, U, data)
    finite = ok & all_finite((X, U, K, lam, cost, merit))
    return RTIResult(states=X, controls=U, gains=K, multipliers=lam, penalties=mu, cost=cost,
                     merit=merit, max_violation=max_viol, expected_decrease=expected,
                     accepted=accepted, finite=finite)
