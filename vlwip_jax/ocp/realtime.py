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

:func:`fast_drive_problem` is T1 (:func:`vlwip_jax.ocp.tasks.drive_problem`,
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

from vlwip_jax.ocp import tasks as _tasks
from vlwip_jax.ocp.augmented_lagrangian import _augmented, _stage_values, _user_funcs, _violations
from vlwip_jax.ocp.ilqr import QuadraticModel, forward_pass, linearize, rollout, trajectory_cost
from vlwip_jax.ocp.problem import Multipliers, Problem
from vlwip_jax.params import VLWIPParams
from vlwip_jax.sim.integrators import rk4_step

__all__ = ["reduced_ground_dynamics", "flight_accelerations", "ground_accelerations10",
           "touchdown_impact",
           "fast_drive_problem", "fast_jump_schedule_problem", "RTIResult", "rti_solve",
           "box_qp_enumerate", "FAST_DRIVE_PROBLEMS", "DEFAULT_ALPHAS"]

DEFAULT_ALPHAS = (1.0, 0.5, 0.25, 0.1)  # line-search step sizes tried in parallel


# -- closed-form reduced ground dynamics (T1) -----------------------------------------

def reduced_ground_dynamics(params: VLWIPParams, y: jax.Array, u: jax.Array):
    """Accelerations and contact force on flat ground, no slip, closed form.

    Args:
      params: robot parameters.
      y: reduced state ``[x, l, theta, xd, ld, thetad]`` (6,) [m, m, rad, m/s, m/s, rad/s].
      u: ``[tau, f]`` (2,) [N m, N].

    Returns:
      ``(acc (3,) = [xdd, ldd, thetadd], lam (2,) = [lambda_x, lambda_z] [N])``,
      the same as :func:`vlwip_jax.dynamics.ground_dynamics` at the lifted
      state (``phi = x / R_w``, ``z = R_w``, ``zd = 0``).

    With ``qd = T [xd, ld, thetad]`` the reduced mass matrix ``T^T M T`` is
    ``[[m_t + I_w/R^2, m_b s, m_b l c], [m_b s, m_b, 0], [m_b l c, 0, m_b l^2]]``;
    eliminating ``ldd`` and ``thetadd`` leaves ``xdd (m_w + I_w / R^2) = r_0 -
    s r_1 - c r_2 / l``.
    """
    l, th, ld, thd = y[1], y[2], y[4], y[5]
    tau, f = u[0], u[1]
    p = params
    mb, R = p.m_b, p.R_w
    s, c = jnp.sin(th), jnp.cos(th)
    # T^T (S^T u - C qd - G)
    r0 = tau / R - (2.0 * mb * c * thd * ld - mb * l * s * thd**2)
    r1 = f - (-mb * l * thd**2 + p.g * mb * c)
    r2 = -tau - (2.0 * mb * l * thd * ld - p.g * mb * l * s)
    xdd = (r0 - s * r1 - c * r2 / l) / (p.m_w + p.I_w / R**2)
    ldd = (r1 - mb * s * xdd) / mb
    thdd = (r2 - mb * l * c * xdd) / (mb * l**2)
    # rows phi and z of M qdd + C qd + G - S^T u = J^T lam
    lam_x = (tau - p.I_w * xdd / R) / R
    lam_z = (mb * c * ldd - mb * l * s * thdd
             - 2.0 * mb * s * thd * ld - mb * l * c * thd**2 + p.g * p.m_t)
    return jnp.stack([xdd, ldd, thdd]), jnp.stack([lam_x, lam_z])


def flight_accelerations(params: VLWIPParams, s: jax.Array, u: jax.Array) -> jax.Array:
    """``qdd`` (5,) in flight, closed form (equal to
    :func:`vlwip_jax.dynamics.flight_dynamics` to rounding).

    In flight the centre of mass falls freely, ``(xdd_c, zdd_c) = (0, -g)``,
    and the body moves relative to the wheel as one particle of the reduced
    mass ``mu = m_b m_w / m_t`` in polar coordinates ``(l, theta)``:
    ``mu (ldd - l thetad^2) = f`` and ``mu (l^2 thetadd + 2 l ld thetad) =
    -tau`` (the motor's reaction on the leg); the wheel spins as
    ``I_w phidd = tau``. The wheel centre is the centre of mass minus
    ``(m_b / m_t) l (sin theta, cos theta)``.
    """
    p = params
    l, th, ld, thd = s[3], s[4], s[8], s[9]
    tau, f = u[0], u[1]
    mu = p.m_b * p.m_w / p.m_t
    ldd = f / mu + l * thd**2
    thdd = (-tau / mu - 2.0 * l * ld * thd) / l**2
    sn, cs = jnp.sin(th), jnp.cos(th)
    a_sin = ldd * sn + 2.0 * ld * thd * cs + l * thdd * cs - l * thd**2 * sn
    a_cos = ldd * cs - 2.0 * ld * thd * sn - l * thdd * sn - l * thd**2 * cs
    r = p.m_b / p.m_t
    return jnp.stack([-r * a_sin, -p.g - r * a_cos, tau / p.I_w, ldd, thdd])


def ground_accelerations10(params: VLWIPParams, s: jax.Array, u: jax.Array):
    """``(qdd (5,), lambda (2,))`` on flat ground without slip, for the full
    state ``s = [q, qd]`` (10,), from :func:`reduced_ground_dynamics`
    (``zdd = 0``, ``phidd = xdd / R_w``)."""
    y = s[_tasks._REDUCED]
    acc, lam = reduced_ground_dynamics(params, _guard(params, y), u)
    zero = jnp.zeros_like(acc[0])
    return jnp.stack([acc[0], zero, acc[0] / params.R_w, acc[1], acc[2]]), lam


def touchdown_impact(params: VLWIPParams, s: jax.Array):
    """The plastic touchdown of :func:`vlwip_jax.dynamics.touchdown_impact`
    in closed form: ``(s+ (10,), P (2,) [N s])``.

    The template is two point masses joined by a massless leg, so an impulse
    ``P`` at the wheel changes only the wheel's velocity (``P / m_w``) and its
    spin (``-R_w P_x / I_w``), not the body's: ``P_z = -m_w zd`` stops the
    wheel's fall, ``P_x = -(xd - R_w phid) / (1/m_w + R_w^2 / I_w)`` its slip,
    and ``ld``, ``thetad`` follow from the body's unchanged velocity.
    """
    p = params
    th, l = s[4], s[3]
    xd, zd, phid, ld, thd = s[5], s[6], s[7], s[8], s[9]
    Pz = -p.m_w * zd
    Px = -(xd - p.R_w * phid) / (1.0 / p.m_w + p.R_w**2 / p.I_w)
    sn, cs = jnp.sin(th), jnp.cos(th)
    qd = jnp.stack([xd + Px / p.m_w, zd + Pz / p.m_w, phid - p.R_w * Px / p.I_w,
                    ld - (Px * sn + Pz * cs) / p.m_w,
                    thd - (Px * cs - Pz * sn) / (p.m_w * l)])
    return jnp.concatenate([s[:5], qd]), jnp.stack([Px, Pz])


def _flight_step10(params, s, u, dt):
    def ode(s_, u_):
        return jnp.concatenate([s_[5:], flight_accelerations(params, _guard10(params, s_), u_)])
    return rk4_step(ode, s, u, dt)


def _ground_step10(params, s, u, dt):
    def ode(s_, u_):
        return jnp.concatenate([s_[5:], ground_accelerations10(params, s_, u_)[0]])
    return rk4_step(ode, s, u, dt)


def _ground_force10(params, s, u):
    return ground_accelerations10(params, s, u)[1]


FAST_JUMP_SCHEDULE_PROBLEMS: dict[int, Problem] = {}


def fast_jump_schedule_problem(intervals: int) -> Problem:
    """:func:`vlwip_jax.ocp.tasks.jump_schedule_problem` with the ground and
    flight dynamics in closed form (same rows, same
    :class:`~vlwip_jax.ocp.tasks.JumpScheduleData`; cached per ``intervals``):
    the jump MPC's problem."""
    if not (isinstance(intervals, int) and intervals >= 1):
        raise ValueError(f"intervals must be an int >= 1, got {intervals!r}")
    if intervals not in FAST_JUMP_SCHEDULE_PROBLEMS:
        FAST_JUMP_SCHEDULE_PROBLEMS[intervals] = _tasks._phased_jump_fns(
            intervals, lambda k, d: d.phase[k], lambda k, d: d.dt[k],
            ground_step=_ground_step10, flight_step=_flight_step10,
            ground_force=_ground_force10, impact=touchdown_impact)
    return FAST_JUMP_SCHEDULE_PROBLEMS[intervals]


L_FLOOR_FRACTION = 0.5  # the planner's dynamics see ``l >= L_FLOOR_FRACTION * l_min``


def _guard(params, y):
    """``y`` with the length seen by the dynamics floored at
    ``L_FLOOR_FRACTION * l_min`` [m]: the reduced model is singular at ``l =
    0`` (``1 / l`` terms), and a rollout from a noisy start (T4) can undershoot
    the prismatic bound and diverge to inf/NaN in a few knots. Inside the
    bounds ``l >= l_min`` (every feasible plan) this changes nothing; below the
    floor the accelerations are those at the floor (finite), and the bound's
    penalty pulls the plan back."""
    return y.at[1].set(jnp.maximum(y[1], L_FLOOR_FRACTION * params.l_min))


def _guard10(params, s):
    """:func:`_guard` for the full state (10,): ``l`` floored."""
    return s.at[3].set(jnp.maximum(s[3], L_FLOOR_FRACTION * params.l_min))


def _fast_ode(params, y, u):
    acc, _ = reduced_ground_dynamics(params, _guard(params, y), u)
    return jnp.concatenate([y[3:], acc])


def _fast_dynamics(y, u, k, d):
    return rk4_step(functools.partial(_fast_ode, d.params), y, u, d.dt)


def _fast_stage_ineq(y, u, k, d):
    p = d.params
    limits = jnp.where(k > 0, _tasks._state_limits(y, p), -1.0)
    _, lam = reduced_ground_dynamics(p, _guard(p, y), u)
    return jnp.concatenate([limits, _tasks._friction_cone_rows(p, lam)])


FAST_DRIVE_PROBLEMS: dict[int, Problem] = {}


def fast_drive_problem(intervals: int) -> Problem:
    """T1 with ``N = intervals`` and the closed-form dynamics (cached per ``N``).

    Same rows, order and data (:class:`vlwip_jax.ocp.tasks.DriveData`) as
    :func:`vlwip_jax.ocp.tasks.drive_problem`; usable with the full
    :func:`~vlwip_jax.ocp.augmented_lagrangian.solve` and with :func:`rti_solve`.
    """
    if not (isinstance(intervals, int) and intervals >= 1):
        raise ValueError(f"intervals must be an int >= 1, got {intervals!r}")
    if intervals not in FAST_DRIVE_PROBLEMS:
        FAST_DRIVE_PROBLEMS[intervals] = Problem(
            dynamics=_fast_dynamics, stage_cost=_tasks._stage_cost,
            terminal_cost=_tasks._terminal_cost, horizon=intervals, state_dim=6,
            control_dim=2, stage_ineq=_fast_stage_ineq, terminal_ineq=_tasks._terminal_ineq,
            terminal_eq=_tasks._terminal_eq, control_bounds=_tasks._control_bounds)
    return FAST_DRIVE_PROBLEMS[intervals]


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
