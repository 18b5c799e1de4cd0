"""Real-time iteration (RTI) of the augmented-Lagrangian iLQR, for MPC.

The full solver (:func:`vlwip_jax.ocp.augmented_lagrangian.solve`) iterates
to convergence (T1: 6 outer / 51 inner iterations, ~0.4 s). An MPC that
replans at every control step from a warm start shifted by one step is
already close to the new optimum, so it runs a *fixed* small number of
iterations per step instead (Diehl et al. 2005, "real-time iteration"):

1. :func:`rti_solve` does ``iterations`` iLQR iterations on the augmented
   Lagrangian ``L_A(X, U; lambda, mu)`` with the given (warm) multipliers and
   penalties: rollout, Jacobians (``jacfwd`` vmapped over time), Gauss-Newton
   quadratisation, a backward pass whose box QP is solved *in closed form* by
   enumerating the ``3^m`` faces of the box (no ``while_loop``; exact for a
   positive-definite ``Q_uu``), and a line search over a fixed set of step
   sizes evaluated in parallel (the best decrease of ``L_A`` wins; ``alpha =
   0``, i.e. keeping the warm start, is always a candidate);
2. one Powell-Hestenes-Rockafellar multiplier update
   (``lambda <- max(0, lambda + mu c)``, ``nu <- nu + mu h``), the penalties
   kept (MPC warm-starts them too, from the converged initial solve).

There is no data-dependent loop: the cost of a step is fixed, which is what
real time needs, and ``vmap`` over many closed loops costs no padding.

:func:`fast_drive_problem` is T1 (:func:`vlwip_jax.tasks.drive_problem`,
same constraints, same ``DriveData``) with the reduced ground dynamics in
closed form (:func:`reduced_ground_dynamics`) instead of the generic 7 x 7
KKT solve: a 3 x 3 mass matrix whose Schur complement is the constant
``m_w + I_w / R_w^2``, so ``xdd``, ``ldd``, ``thetadd`` and the contact force
are a few multiplications (equal to the KKT solve to rounding, see
``tests/control/test_mpc.py``).

Where the time goes (N = 20, one loaded CPU core, medians, jitted pieces):
generic T1 problem and :mod:`~vlwip_jax.ocp.ilqr` building blocks -- rollout
510 us, Jacobians 880 us, AL quadratisation 500 us, backward pass (projected-
Newton ``while_loop`` per knot) 1330 us, one forward pass 720 us; this module
-- rollout 40 us, Jacobians 90-120 us, quadratisation 110-170 us, backward
pass 190-220 us (closed-form box QP, 2 x 2 inverses written out and the small
products as broadcast-and-sum instead of LAPACK/dot calls, which dominate at
these sizes on a CPU), forward pass 50-60 us. A whole MPC step (shift,
feedback rollout, one iteration with 4 step sizes, multiplier update) takes
~0.8 ms (``docs/benchmarks.md``). Unrolling the scans made it slower.
"""

from __future__ import annotations

import functools
import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.ocp.augmented_lagrangian import _augmented, _stage_values, _user_funcs, _violations
from vlwip_jax.ocp.ilqr import QuadraticModel, forward_pass, linearize, rollout, trajectory_cost
from vlwip_jax.ocp.problem import Multipliers, Problem

__all__ = ["RTIResult", "rti_solve", "box_qp_enumerate", "DEFAULT_ALPHAS"]

DEFAULT_ALPHAS = (1.0, 0.5, 0.25, 0.1)  # line-search step sizes tried in parallel


# -- closed-form box QP ---------------------------------------------------------------

def _solve_small(A: jax.Array, b: jax.Array) -> jax.Array:
    """``A^-1 b`` for a small square ``A`` (m, m) and ``b`` (m,) or (m, k):
    explicit inverse for ``m <= 2`` (no LAPACK call: on a CPU a call costs more
    than the arithmetic), ``jnp.linalg.solve`` otherwise."""
    m = A.shape[0]
    if m == 1:
        return b / A[0, 0]
    if m == 2:
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        inv = jnp.stack([jnp.stack([A[1, 1], -A[0, 1]]), jnp.stack([-A[1, 0], A[0, 0]])]) / det
        return inv @ b
    return jnp.linalg.solve(A, b)


def box_qp_enumerate(H: jax.Array, g: jax.Array, lower: jax.Array, upper: jax.Array):
    """``min_x 0.5 x^T H x + g^T x`` s.t. ``lower <= x <= upper`` (m,), exactly,
    for a positive-definite ``H`` (m, m) and small ``m``.

    Every face of the box (each component free, at ``lower`` or at ``upper``:
    ``3^m`` faces) has a restricted minimiser in closed form; the best feasible
    one is the solution (every candidate is a feasible point, and the true
    minimiser is the restricted minimiser of its own face). No loops.

    Returns ``(x (m,), free (m,) bool, ok () bool)``; ``ok`` is False if ``H``
    is not positive definite or the result is not finite.
    """
    m = g.shape[0]
    codes = jnp.asarray(np.array(list(itertools.product((0, 1, 2), repeat=m))))  # (3^m, m)
    eye = jnp.eye(m, dtype=H.dtype)
    lo = jnp.where(jnp.isfinite(lower), lower, -1e300)
    hi = jnp.where(jnp.isfinite(upper), upper, 1e300)

    def candidate(code):
        free = code == 0
        xc = jnp.where(code == 1, lo, jnp.where(code == 2, hi, 0.0))
        Hm = jnp.where(free[:, None] & free[None, :], H, eye)
        rhs = jnp.where(free, -(g + H @ xc), xc)
        x = _solve_small(Hm, rhs)
        feasible = jnp.all((x >= lo - 1e-12 * (1 + jnp.abs(lo)))
                           & (x <= hi + 1e-12 * (1 + jnp.abs(hi))))
        # a clamped component at an infinite bound is no candidate
        feasible = feasible & jnp.all(jnp.where(code == 1, jnp.isfinite(lower), True)) \
            & jnp.all(jnp.where(code == 2, jnp.isfinite(upper), True))
        x = jnp.clip(x, lo, hi)
        value = g @ x + 0.5 * x @ (H @ x)
        return x, free, jnp.where(feasible & jnp.isfinite(value), value, jnp.inf)

    xs, frees, values = jax.vmap(candidate)(codes)
    i = jnp.argmin(values)
    pd = jnp.all(jnp.linalg.eigvalsh(H) > 0) if m > 2 else \
        (H[0, 0] > 0) & (H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0] > 0) if m == 2 else H[0, 0] > 0
    return xs[i], frees[i], pd & jnp.isfinite(values[i])


def _mm(a, b):
    """``a @ b`` for small matrices as a broadcast-and-sum."""
    return jnp.sum(a[:, :, None] * b[None, :, :], axis=1)


def _mv(a, v):
    """``a @ v`` for a small matrix and vector as a broadcast-and-sum."""
    return jnp.sum(a * v[None, :], axis=1)


def _backward(lin, quad: QuadraticModel, U, lower, upper, reg, unroll=1):
    """Riccati recursion with the closed-form box QP; ``(K (N,m,n), kff (N,m),
    dv1, dv2, ok)`` as :func:`vlwip_jax.ocp.ilqr.backward_pass`."""
    m = U.shape[1]
    eye_m = jnp.eye(m, dtype=U.dtype)

    def step(carry, inp):
        vx, vxx, ok = carry
        A, B, lx, lu, lxx, luu, lux, u, lo, hi = inp
        # small products as broadcast-and-sum (fused loops; a CPU dot call
        # per tiny product costs more than its arithmetic)
        qx = lx + _mv(A.T, vx)
        qu = lu + _mv(B.T, vx)
        vxx_a = _mm(vxx, A)
        qxx = lxx + _mm(A.T, vxx_a)
        quu = luu + _mm(B.T, _mm(vxx, B))
        qux = lux + _mm(B.T, vxx_a)
        quu = 0.5 * (quu + quu.T)
        h = quu + reg * eye_m
        kff, free, qp_ok = box_qp_enumerate(h, qu, lo - u, hi - u)
        Hf = jnp.where(free[:, None] & free[None, :], h, eye_m)
        K = -_solve_small(Hf, jnp.where(free[:, None], qux, 0.0))
        K = jnp.where(free[:, None], K, 0.0)
        quu_k = _mm(quu, K)
        vx_new = qx + _mv(K.T, _mv(quu, kff)) + _mv(K.T, qu) + _mv(qux.T, kff)
        vxx_new = qxx + _mm(K.T, quu_k) + _mm(K.T, qux) + _mm(qux.T, K)
        vxx_new = 0.5 * (vxx_new + vxx_new.T)
        return (vx_new, vxx_new, ok & qp_ok), (K, kff, kff @ qu, 0.5 * kff @ _mv(quu, kff))

    inputs = (lin.A, lin.B, quad.lx, quad.lu, quad.lxx, quad.luu, quad.lux, U, lower, upper)
    (_, _, ok), (K, kff, dv1, dv2) = jax.lax.scan(
        step, (quad.vx, quad.vxx, jnp.asarray(True)), inputs, reverse=True, unroll=unroll)
    return K, kff, jnp.sum(dv1), jnp.sum(dv2), ok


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


def _all_finite(tree):
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)]))


def rti_solve(problem: Problem, x0: jax.Array, U: jax.Array, multipliers: Multipliers,
              penalties: Multipliers, data, *, iterations: int = 1,
              alphas: tuple[float, ...] = DEFAULT_ALPHAS, reg: float = 0.0,
              update_multipliers: bool = True, X_warm=None, K_warm=None) -> RTIResult:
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
    fns = _user_funcs(problem)
    aug_dynamics, aug_cost, aug_terminal, aug_quad = _augmented(fns)
    ks = jnp.arange(N, dtype=jnp.int32)
    lo, hi = jax.vmap(problem.control_bounds, in_axes=(0, None))(ks, data)
    lo = jnp.broadcast_to(jnp.asarray(lo, dtype), (N, m))
    hi = jnp.broadcast_to(jnp.asarray(hi, dtype), (N, m))
    U = jnp.clip(U, lo, hi)
    adata = (data, multipliers, penalties)
    a = jnp.asarray((0.0,) + tuple(alphas), dtype)

    def merit_of(X, U):
        return trajectory_cost(aug_cost, aug_terminal, X, U, adata)

    if (X_warm is None) != (K_warm is None):
        raise ValueError("give both X_warm and K_warm, or neither")
    X = rollout(aug_dynamics, x0, U, adata)
    J = merit_of(X, U)
    J = jnp.where(jnp.isfinite(J) & _all_finite(X), J, jnp.inf)
    if X_warm is not None:
        # the feedback rollout usually stays near the warm plan; where it does
        # not (non-finite, or a higher merit: e.g. saturated feedback on a
        # noisy start), the open-loop rollout is the start instead
        Xf, Uf = forward_pass(aug_dynamics, x0, X_warm, U, K_warm, jnp.zeros_like(U), 0.0,
                              lo, hi, adata)
        Jf = merit_of(Xf, Uf)
        use_f = jnp.isfinite(Jf) & _all_finite(Xf) & ~(Jf > J)
        X = jnp.where(use_f, Xf, X)
        U = jnp.where(use_f, Uf, U)
        J = jnp.where(use_f, Jf, J)
    zero = jnp.zeros((), dtype)
    init = (X, U, J, jnp.zeros((N, m, n), dtype), zero, jnp.asarray(False),
            _all_finite((X, J)))

    def iteration(_, carry):
        X, U, J, _, _, _, ok = carry
        lin = linearize(aug_dynamics, X, U, adata)
        quad = aug_quad(X, U, adata)
        K, kff, dv1, dv2, bp_ok = _backward(lin, quad, U, lo, hi, jnp.asarray(reg, dtype))

        def trial(alpha):
            Xn, Un = forward_pass(aug_dynamics, x0, X, U, K, kff, alpha, lo, hi, adata)
            Jn = merit_of(Xn, Un)
            return Xn, Un, jnp.where(jnp.isfinite(Jn) & _all_finite(Xn), Jn, jnp.inf)

        Xs, Us, Js = jax.vmap(trial)(a[1:])
        Js = jnp.concatenate([J[None], Js])
        i = jnp.argmin(jnp.where(bp_ok, Js, jnp.inf).at[0].set(J))
        take = i > 0
        Xn = jnp.where(take, Xs[jnp.maximum(i - 1, 0)], X)
        Un = jnp.where(take, Us[jnp.maximum(i - 1, 0)], U)
        ok = ok & bp_ok & _all_finite((lin, quad, K, kff))
        return Xn, Un, Js[i], K, -(dv1 + dv2), take, ok

    X, U, merit, K, expected, accepted, ok = jax.lax.fori_loop(0, iterations, iteration, init)
    vals = _stage_values(fns, X, U, data)
    viol = jax.tree_util.tree_leaves(_violations(vals))
    max_viol = jnp.max(jnp.stack([jnp.max(v, initial=0.0) for v in viol]))
    lam, mu = multipliers, penalties
    if update_multipliers:
        lam = Multipliers(
            jnp.maximum(lam.stage_ineq + mu.stage_ineq * vals.stage_ineq, 0.0),
            lam.stage_eq + mu.stage_eq * vals.stage_eq,
            jnp.maximum(lam.terminal_ineq + mu.terminal_ineq * vals.terminal_ineq, 0.0),
            lam.terminal_eq + mu.terminal_eq * vals.terminal_eq)
    cost = trajectory_cost(problem.stage_cost, problem.terminal_cost, X, U, data)
    finite = ok & _all_finite((X, U, K, lam, cost, merit))
    return RTIResult(states=X, controls=U, gains=K, multipliers=lam, penalties=mu, cost=cost,
                     merit=merit, max_violation=max_viol, expected_decrease=expected,
                     accepted=accepted, finite=finite)
