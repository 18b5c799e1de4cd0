"""Real-time iteration (RTI) of the augmented-Lagrangian iLQR, for MPC.

An MPC that replans at every control step from a warm start shifted by one
step is already close to the new optimum, so instead of iterating to
convergence from scratch (:func:`vlwip_jax.ocp.augmented_lagrangian.solve`)
:func:`rti_solve` runs a few iterations per step:

1. iLQR iterations on the augmented Lagrangian ``L_A(X, U; lambda, mu)``
   with the given (warm) multipliers and penalties: rollout, Jacobians,
   Gauss-Newton quadratisation, the Riccati recursion (:mod:`vlwip_jax.ocp.lqr`)
   with the box QP in closed form (:func:`~vlwip_jax.ocp.box_qp.box_qp_enumerate`),
   and a line search over a fixed set of step sizes evaluated in parallel
   (the best decrease of ``L_A`` wins; ``alpha = 0``, keeping the warm start,
   is always a candidate);
2. Powell-Hestenes-Rockafellar multiplier updates, the penalties kept (an
   MPC warm-starts them too, from a converged initial solve).

Either a *fixed* number of iterations and one update at the end (Diehl et
al. 2005: a fixed cost per step, no data-dependent loop), or iterations until
the plan is feasible to a tolerance, within a budget, with an update after
each (a plan is only applied once it is known to be feasible; the step's cost
is bounded by the budget).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.ocp import augmented_lagrangian as al
from vlwip_jax.ocp.box_qp import box_qp_enumerate
from vlwip_jax.ocp.ilqr import forward_pass, linearize, rollout, trajectory_cost
from vlwip_jax.ocp.lqr import riccati_recursion
from vlwip_jax.ocp.problem import Multipliers, Problem, control_limits
from vlwip_jax.ocp.pytree import all_finite, discardable, tree_max

__all__ = ["RTIResult", "rti_solve", "RTISettings", "with_rti", "DEFAULT_ALPHAS", "STARTS",
           "MULTIPLIER_UPDATES"]

STARTS = ("best", "feedback")
DEFAULT_ALPHAS = (1.0, 0.5, 0.25, 0.1)  # line-search step sizes tried in parallel
MULTIPLIER_UPDATES = ("always", "gated", "never")
REG_STEP, REG_GROWTH = 1e-2, 10.0  # tolerance mode: damping added after a failed step, x mean |diag Q_uu|


@dataclasses.dataclass(frozen=True)
class RTISettings:
    """Settings of a real-time MPC built on :func:`rti_solve` (static:
    changing them recompiles). A task's MPC settings hold one as their
    ``rti`` field (change it with :func:`with_rti`).

    Attributes:
      iterations: AL-iLQR iterations per control step (with ``tolerance``:
        their budget).
      tolerance: ``None``: exactly ``iterations`` per step; a violation
        ``eps``: iterate until the fresh plan is within ``eps`` of
        feasibility (a multiplier update after every iteration), at most
        ``iterations`` times, and fall back if it is not.
      stationarity: with ``tolerance``, the predicted decrease of the
        augmented Lagrangian below which an iteration has solved the inner
        problem and the multipliers are updated (units of the cost).
      alphas: line-search step sizes tried in parallel.
      full_step_first: try ``alphas[0]`` alone first and take it if it
        decreases the merit; the others only if it does not.
      reg: constant regularisation of ``Q_uu``.
      penalty_min: floor on every penalty of the first plan.
      multiplier_update: ``"always"`` (one PHR update per step), ``"gated"``
        (only when the fresh plan's violation is ``<= multiplier_gate``) or
        ``"never"`` (the first plan's multipliers, re-sampled in time).
      multiplier_gate: the violation threshold of ``"gated"``.
      multiplier_bound: clip the multipliers to ``[-bound, bound]`` after an
        update (``inf``: no clip).
      fallback_violation: a fresh plan violating a constraint by more than
        this falls back (``inf``: only non-finite plans do).
      converged_violation: ``StepInfo.converged`` threshold on the violation.
      violation_from_knot: 1: the violation leaves out knot 0's stage rows
        (at the observed start they measure the reading's noise, not the
        plan); 0: every row, as ``rti_solve`` reports it.
      anchor_start: the warm plan's first knot is moved to the estimated
        start, so its feedback rollout applies no feedback on the first
        interval (and the fallback is the warm control itself).
      start: the trajectory each step's first iteration starts from
        (:func:`~vlwip_jax.ocp.realtime.rti_solve`): ``"best"``, the better
        of the warm plan's feedback rollout from the estimate and the warm
        controls' open-loop rollout; ``"feedback"``, the feedback rollout
        (the open-loop one only where it is not finite).
    """

    iterations: int = 1
    tolerance: float | None = None
    stationarity: float = 1e-6
    alphas: tuple[float, ...] = DEFAULT_ALPHAS
    reg: float = 0.0
    penalty_min: float = 1.0
    multiplier_update: str = "never"
    multiplier_gate: float = 1e-2
    multiplier_bound: float = np.inf
    fallback_violation: float = np.inf
    converged_violation: float = 1e-2
    violation_from_knot: int = 1
    anchor_start: bool = False
    start: str = "best"
    full_step_first: bool = False

    def validate(self) -> "RTISettings":
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise ValueError(f"iterations must be an int >= 1, got {self.iterations!r}")
        if self.tolerance is not None and not (isinstance(self.tolerance, (int, float))
                                               and self.tolerance > 0):
            raise ValueError(f"tolerance must be None or a positive violation, "
                             f"got {self.tolerance!r}")
        if not self.alphas or any(not 0 < a <= 1 for a in self.alphas):
            raise ValueError(f"alphas must be step sizes in (0, 1], got {self.alphas!r}")
        if self.multiplier_update not in MULTIPLIER_UPDATES:
            raise ValueError(f"multiplier_update must be one of {MULTIPLIER_UPDATES}, got "
                             f"{self.multiplier_update!r}")
        if not (np.isfinite(self.stationarity) and self.stationarity >= 0):
            raise ValueError(f"stationarity must be >= 0, got {self.stationarity!r}")
        if not (np.isfinite(self.reg) and self.reg >= 0):
            raise ValueError(f"reg must be >= 0, got {self.reg!r}")
        if not self.multiplier_gate > 0:
            raise ValueError(f"multiplier_gate must be positive, got {self.multiplier_gate!r}")
        if not self.multiplier_bound > 0:
            raise ValueError(f"multiplier_bound must be positive, got {self.multiplier_bound!r}")
        if not (np.isfinite(self.penalty_min) and self.penalty_min > 0):
            raise ValueError(f"penalty_min must be positive, got {self.penalty_min!r}")
        if not self.fallback_violation > 0:
            raise ValueError(f"fallback_violation must be positive, "
                             f"got {self.fallback_violation!r}")
        if not (np.isfinite(self.converged_violation) and self.converged_violation > 0):
            raise ValueError(f"converged_violation must be positive and finite, "
                             f"got {self.converged_violation!r}")
        if self.start not in STARTS:
            raise ValueError(f"start must be one of {STARTS}, got {self.start!r}")
        if self.violation_from_knot not in (0, 1):
            raise ValueError(f"violation_from_knot must be 0 or 1, "
                             f"got {self.violation_from_knot!r}")
        return self


def with_rti(settings, **changes):
    """``settings`` (a frozen dataclass with an ``rti`` :class:`RTISettings`
    field) with those fields of its ``rti`` changed, e.g.
    ``with_rti(settings, iterations=2)``."""
    return dataclasses.replace(settings, rti=dataclasses.replace(settings.rti, **changes))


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
      max_violation: ``()`` largest constraint violation of the returned plan
        (from knot ``violation_from_knot``; ``inf`` if not finite).
      expected_decrease: ``()`` model-predicted decrease of the last
        iteration's full step (a stationarity measure, ``>= 0``).
      accepted: ``()`` bool, the last iteration took a step (``alpha > 0``).
      iterations: ``()`` int32 iterations done.
      converged: ``()`` bool, the plan is within ``tolerance`` (with
        ``tolerance=None``: its violation is finite) and ``finite``.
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
    iterations: jax.Array
    converged: jax.Array
    finite: jax.Array


def rti_solve(problem: Problem, x0: jax.Array, U: jax.Array, multipliers: Multipliers,
              penalties: Multipliers, data, *, X_warm=None, K_warm=None, **options) -> RTIResult:
    """AL-iLQR iterations from a warm start (pure, not jitted: call it inside a
    jitted MPC step; ``problem`` and the options are static): see
    :func:`rti_iterations` for the arguments and the two schemes.

    The result is a candidate its caller may discard (an MPC falls back when
    it is not ``finite`` or too far from feasibility): it is
    :func:`~vlwip_jax.ocp.pytree.discardable`, so a discarded solve whose
    rollouts diverged gives zero cotangents, not NaN, under ``jax.grad``
    (so do the rejected candidates inside it)."""

    def solve_from(x0, U, multipliers, penalties, data, X_warm, K_warm):
        return rti_iterations(problem, x0, U, multipliers, penalties, data, X_warm=X_warm,
                              K_warm=K_warm, **options)

    return discardable(solve_from)(x0, U, multipliers, penalties, data, X_warm, K_warm)


def rti_iterations(problem: Problem, x0: jax.Array, U: jax.Array, multipliers: Multipliers,
              penalties: Multipliers, data, *, iterations: int = 1,
              tolerance: float | None = None, stationarity: float = 1e-6,
              alphas: tuple[float, ...] = DEFAULT_ALPHAS, reg: float = 0.0,
              update_multipliers: bool = True, multiplier_gate: float = float("inf"),
              multiplier_max: float = float("inf"), violation_from_knot: int = 0,
              X_warm=None, K_warm=None, start: str = "best",
              full_step_first: bool = False) -> RTIResult:
    """AL-iLQR iterations from a warm start (pure, not jitted: call it inside a
    jitted MPC step; ``problem``, ``iterations``, ``tolerance``, ``alphas``
    are static).

    Two schemes:

    * ``tolerance=None`` (real-time iteration): exactly ``iterations``
      iterations, then one PHR multiplier update;
    * ``tolerance=eps`` (iterate to a tolerance with a budget): up to
      ``iterations`` iterations, stopping at the first whose plan violates no
      constraint by more than ``eps``; a PHR update follows every iteration
      that solved the inner problem (model-predicted decrease at most
      ``stationarity``, or no decrease found); ``RTIResult.converged`` says
      whether it got there within the budget.

    Args:
      problem: :class:`Problem` (the box ``control_bounds`` is required).
      x0: start state (n,).
      U: warm-start controls (N, m) (clipped into the box).
      multipliers, penalties: warm :class:`Multipliers` (rows as
        :func:`~vlwip_jax.ocp.augmented_lagrangian.constraint_values`), e.g.
        from a converged :func:`~vlwip_jax.ocp.augmented_lagrangian.solve` shifted in time.
      data: problem data pytree.
      iterations: iLQR iterations, or their budget (static int >= 1).
      tolerance: see above (static; ``None`` or a positive float).
      stationarity: with ``tolerance``, the predicted decrease of ``L_A``
        below which an iteration counts as having solved the inner problem
        (units of the cost).
      alphas: line-search step sizes, all tried (``alpha = 0`` is implied).
      full_step_first: try ``alphas[0]`` alone first and take it if it
        decreases ``L_A``; the other step sizes only if it does not (static;
        ``False``: all in parallel, the best taken).
      reg: constant regularisation added to ``Q_uu``.
      update_multipliers: apply the PHR updates (else the multipliers are kept).
      multiplier_gate: update only from a plan whose violation is at most this
        (far from feasibility an update inflates the multipliers).
      multiplier_max: bound on ``|lambda|`` in an update (default: none).
      violation_from_knot: the violation leaves out the stage rows of the
        knots before this one (static int; 1: knot 0's rows, which measure the
        given start, not the plan).
      X_warm, K_warm: optional warm-start states (N+1, n) and gains (N, m, n)
        (give both or neither): the first rollout then follows the warm plan
        with its feedback, ``u_k = clip(U_k + K_k (x_k - X_warm_k))``, instead
        of open loop -- from a perturbed start an open-loop rollout of an
        unstable system's plan diverges over a long horizon. The open-loop
        rollout is computed too and is the start instead where the feedback
        rollout is non-finite or has the higher merit (saturated feedback on
        a noisy start can make it diverge).
      start: with ``X_warm``, the trajectory the first iteration starts
        from (static): ``"best"``, the better (lower merit) of the warm
        plan's feedback rollout from ``x0`` and the warm controls' open-loop
        one; ``"feedback"``, the feedback rollout (the open-loop one only
        where it is not finite: one rollout fewer per step).

    Returns:
      :class:`RTIResult`. Never raises on numerical failure: ``finite`` says
      whether to trust it.
    """
    if problem.control_bounds is None:
        raise ValueError("rti_solve needs a problem with control_bounds")
    if not (isinstance(iterations, int) and iterations >= 1):
        raise ValueError(f"iterations must be an int >= 1, got {iterations!r}")
    if tolerance is not None and not (isinstance(tolerance, (int, float)) and tolerance > 0):
        raise ValueError(f"tolerance must be None or a positive number, got {tolerance!r}")
    if violation_from_knot not in (0, 1):
        raise ValueError(f"violation_from_knot must be 0 or 1, got {violation_from_knot!r}")
    if start not in STARTS:
        raise ValueError(f"start must be one of {STARTS}, got {start!r}")
    N, n, m = problem.horizon, problem.state_dim, problem.control_dim
    if x0.shape != (n,) or U.shape != (N, m):
        raise ValueError(f"expected x0 ({n},) and U ({N}, {m}), got {x0.shape} and {U.shape}")
    dtype = x0.dtype
    aug_dynamics, _, _, aug_quad = al.augmented_problem(problem)
    lo, hi = control_limits(problem, data, dtype)
    U = jnp.clip(U, lo, hi)
    a = jnp.asarray((0.0,) + tuple(alphas), dtype)

    def evaluate(X, U):
        """The objective and the constraint values of a trajectory: every merit
        and violation below is computed from them, not by a new evaluation."""
        cost = trajectory_cost(problem.stage_cost, problem.terminal_cost, X, U, data)
        return cost, al.constraint_values(problem, X, U, data)

    def merit_of(cost, vals, lam, X):
        J = al.merit(cost, vals, lam, penalties)
        return jnp.where(jnp.isfinite(J) & all_finite(X), J, jnp.inf)

    def violation_of(vals):
        kept = vals._replace(stage_ineq=vals.stage_ineq[violation_from_knot:],
                             stage_eq=vals.stage_eq[violation_from_knot:])
        return jnp.where(all_finite(kept), tree_max(al.violations(kept)), jnp.inf)

    def update(lam, vals, violation):
        if not update_multipliers:
            return lam
        fresh = al.update_multipliers(lam, penalties, vals, multiplier_max)
        return _where(violation <= multiplier_gate, fresh, lam)

    if (X_warm is None) != (K_warm is None):
        raise ValueError("give both X_warm and K_warm, or neither")
    adata = (data, multipliers, penalties)

    # every candidate trajectory below (the two starts, the line search's
    # trials) is `discardable`: one that diverged and was not selected must
    # not turn the reverse pass NaN (0 cotangent x inf Jacobian)
    @discardable
    def open_loop_from(U):
        X = rollout(aug_dynamics, x0, U, adata)
        cost, vals = evaluate(X, U)
        return X, U, cost, vals, merit_of(cost, vals, multipliers, X)

    def open_loop(_):
        return open_loop_from(U)

    if X_warm is None:
        X, U, cost, vals, J = open_loop(None)
    else:
        # the feedback rollout usually stays near the warm plan; where it does
        # not (non-finite, or -- "best" -- a higher merit than the open-loop
        # rollout: e.g. saturated feedback on a noisy start), the open-loop
        # rollout is the start instead
        @discardable
        def feedback_rollout(X_warm, U, K_warm):
            Xf, Uf = forward_pass(aug_dynamics, x0, X_warm, U, K_warm, jnp.zeros_like(U), 0.0,
                                  lo, hi, adata)
            cf, vf = evaluate(Xf, Uf)
            return Xf, Uf, cf, vf, merit_of(cf, vf, multipliers, Xf)

        feedback = feedback_rollout(X_warm, U, K_warm)
        if start == "best":
            opened = open_loop(None)
            use_f = jnp.isfinite(feedback[-1]) & ~(feedback[-1] > opened[-1])
            X, U, cost, vals, J = _where(use_f, feedback, opened)
        else:
            X, U, cost, vals, J = jax.lax.cond(jnp.isfinite(feedback[-1]),
                                               lambda _: feedback, open_loop, None)

    def iteration(carry, reg_k):
        """One Gauss-Newton iLQR step on L_A with a parallel line search
        (and the curvature scale of its ``Q_uu``)."""
        X, U, cost, vals, J, lam, _, _, _, ok = carry
        ad = (data, lam, penalties)
        lin = linearize(aug_dynamics, X, U, ad)
        quad = aug_quad(X, U, ad)
        K, kff, dv1, dv2, bp_ok, scale = riccati_recursion(lin, quad, lo - U, hi - U, reg_k,
                                                           box_qp_enumerate)

        @discardable
        def trial(alpha):
            Xn, Un = forward_pass(aug_dynamics, x0, X, U, K, kff, alpha, lo, hi, ad)
            cn, vn = evaluate(Xn, Un)
            return Xn, Un, cn, vn, merit_of(cn, vn, lam, Xn)

        def parallel(alphas):
            """The best of keeping ``(X, U)`` and every step size in ``alphas``."""
            trials = jax.vmap(trial)(alphas)
            Js = jnp.concatenate([J[None], trials[-1]])
            i = jnp.argmin(jnp.where(bp_ok, Js, jnp.inf).at[0].set(J))
            best = jax.tree_util.tree_map(lambda v: v[jnp.maximum(i - 1, 0)], trials)
            return _where(i > 0, best, (X, U, cost, vals, J)), i > 0

        if full_step_first:
            # near the optimum the first step size almost always decreases L_A:
            # the others are rolled out only when it does not
            full = trial(a[1])
            (Xn, Un, cn, vn, Jn), take = jax.lax.cond(
                bp_ok & (full[-1] < J), lambda _: (full, jnp.asarray(True)),
                lambda _: parallel(a[2:]) if a.shape[0] > 2 else
                ((X, U, cost, vals, J), jnp.asarray(False)), None)
        else:
            (Xn, Un, cn, vn, Jn), take = parallel(a[1:])
        ok = ok & bp_ok & all_finite((lin, quad, K, kff))
        return (Xn, Un, cn, vn, Jn, lam, K, -(dv1 + dv2), take, ok), scale

    zero = jnp.zeros((), dtype)
    ok0 = all_finite((X, J))
    first = (X, U, cost, vals, J, multipliers, jnp.zeros((N, m, n), dtype), zero,
             jnp.asarray(False), ok0)
    if tolerance is None:
        X, U, cost, vals, merit, _, K, expected, accepted, ok = jax.lax.fori_loop(
            0, iterations, lambda _, c: iteration(c, jnp.asarray(reg, dtype))[0], first)
        violation = violation_of(vals)
        lam = update(multipliers, vals, violation)
        done = jnp.asarray(iterations, jnp.int32)
        converged = jnp.isfinite(violation)
    else:
        def body(carry):
            inner, count, _, rho, scale = carry
            (X, U, cost, vals, J, lam, K, expected, accepted, ok), scale = iteration(
                inner, jnp.asarray(reg, dtype) + rho * scale)
            # Levenberg-Marquardt: damp the next step if no step size decreased
            # L_A (the model was wrong), relax it again after a step
            rho = jnp.where(accepted, jnp.where(rho > REG_STEP, rho / REG_GROWTH, 0.0),
                            jnp.maximum(rho * REG_GROWTH, REG_STEP))
            violation = violation_of(vals)
            # an outer (PHR) step once the inner problem is solved: the iteration
            # was near-stationary or could not decrease L_A any more
            stationary = (expected <= stationarity) | ~accepted
            lam = _where(stationary, update(lam, vals, violation), lam)
            J = merit_of(cost, vals, lam, X)  # the next line search baseline, new multipliers
            return ((X, U, cost, vals, J, lam, K, expected, accepted, ok), count + 1,
                    violation, rho, scale)

        def more(carry):
            inner, count, violation, _, _ = carry
            return (count < iterations) & ~(violation <= tolerance) & inner[-1]

        init = (first, jnp.zeros((), jnp.int32), jnp.asarray(jnp.inf, dtype), zero, zero)
        inner, done, violation, _, _ = jax.lax.while_loop(more, body, init)
        X, U, cost, vals, merit, lam, K, expected, accepted, ok = inner
        converged = violation <= tolerance
    finite = ok & all_finite((X, U, K, lam, cost, merit))
    return RTIResult(states=X, controls=U, gains=K, multipliers=lam, penalties=penalties,
                     cost=cost, merit=merit, max_violation=violation,
                     expected_decrease=expected, accepted=accepted, iterations=done,
                     converged=converged & finite, finite=finite)


def _where(c, a, b):
    return jax.tree_util.tree_map(lambda x, y: jnp.where(c, x, y), a, b)
