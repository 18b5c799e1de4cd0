"""T1 (paper V-B): drive 1 m upright and stop, on rigid, non-slipping flat ground.

The planner's state is the reduced ground state ``y = [x, l, theta, xd, ld,
thetad]`` (6,) (:mod:`vlwip_jax.model.state`), controls ``[tau, f]``, one RK4
step per interval of ``dt = T / N`` with the controls held. Constraints: the
control box (exact, in the iLQR); ``l`` and ``theta`` within their limits at
knots ``k >= 1``; the friction cone of the ground force at every knot (rows
scaled by ``1 / (m_t g)``); terminal ``x = x_goal``, ``theta = 0``, ``xd = ld =
thetad = 0``. Cost ``sum_k dt u_k^T W u_k``. All numbers are in ``data``
(:class:`DriveData`), so one compiled solver serves any robot, goal or ``T``.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.model import reduced
from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import Y, reduce_ground_state, upright_at_rest
from vlwip_jax.ocp.integrators import rk4
from vlwip_jax.ocp.problem import Problem
from vlwip_jax.ocp.riccati import dare
from vlwip_jax.tasks.common import (CostWeights, as_data_params, control_box, friction_cone_rows,
                                    hold_control, interval_length, state_limit_rows)

__all__ = ["DriveTask", "DriveMPC", "DriveData", "drive_problem", "fast_drive_problem",
           "drive_data", "drive_initial_guess", "state_limits", "zero_terminal_cost",
           "reduced_step", "linearize", "lqr_cost_to_go", "TrackingCost", "tracking_cost",
           "tracking_cost_of"]


@dataclasses.dataclass(frozen=True)
class DriveTask:
    """T1 (paper V-B): drive 1 m upright and stop. Ground phase throughout.

    Goal at ``t = T``: ``x = x_goal``, ``theta = 0``, ``xd = zd = ld = thetad = 0``."""

    x_goal: float = 1.0  # m
    horizon: float = 3.0  # s
    intervals: int = 50

    def start_state(self, params: VLWIPParams) -> np.ndarray:
        return upright_at_rest(params)


@dataclasses.dataclass(frozen=True)
class DriveMPC:
    """T1's MPC: ``intervals`` knots, graded by ``grading`` (denser at the
    start), over the shrinking horizon ``max(T - t, horizon_min)``; per
    control step, iterations until the plan is within ``tolerance`` of
    feasibility, at most ``iterations``, with a multiplier update after each
    solved inner problem (``multiplier_update``). The T4 and T5 MPCs use
    ``receding_intervals`` uniform knots on their 1 s receding horizons and
    a fixed number of iterations.

    Why these numbers (measurements: ``docs/control.md``): the first knots
    must resolve the pendulum (``sqrt(l/g) ~ 0.2 s``) to catch a 150 N push
    (issue 14): 40 graded knots start at 20-45 ms, finer than the 60
    uniform ones they replace (25-50 ms), at two thirds of the cost; 30
    graded knots let pushes of 150 N at 0.5 and 1 s topple the robot. A
    1.5 s floor on the horizon leaves a goal the robot can reach in time
    after a late push. Multipliers updated, not frozen: the initial solve's
    terminal multipliers, kept while the horizon recedes, held the robot 3.8
    cm short of the goal and its plans 2e-2 from feasibility."""

    intervals: int = 40
    grading: float = 0.4
    horizon_min: float = 1.5  # s
    tolerance: float = 1e-3
    iterations: int = 6  # the budget per control step (4: two fallbacks noise-free)
    multiplier_update: str = "always"
    receding_intervals: int = 20  # T4, T5: 20 knots of 50 ms on 1 s


class DriveData(NamedTuple):
    """Problem data of T1 (a pytree; every leaf may carry a batch axis).

    Attributes:
      params: robot parameters.
      dt: interval length [s]: ``T / N`` (), or one per interval (N,)
        (non-uniform knots, e.g. an MPC's graded grid).
      x_goal: goal wheel position [m].
      W: (2, 2) cost weight [1/(N m)^2, 1/N^2].
      cost: the cost data of a problem built on T1's (a :class:`TrackingCost`
        for the T4/T5 MPCs' tracking problems); ``None`` for T1 itself.
    """

    params: VLWIPParams
    dt: jax.Array
    x_goal: jax.Array
    W: jax.Array
    cost: Any = None


class TrackingCost(NamedTuple):
    """The weights of a quadratic tracking cost on the reduced state, as
    data (:func:`tracking_cost`): ``q`` (6,) the diagonal of ``Q`` over
    ``[x, l, theta, xd, ld, thetad]``, ``P`` (6, 6) the LQR cost-to-go of that
    stage cost (the terminal cost)."""

    q: jax.Array
    P: jax.Array


_rk4_kkt = jax.jit(rk4(reduced.ground_ode))  # traced once, shared by every call site
_kkt_force = jax.jit(reduced.ground_force)


def _dynamics(y, u, k, d: DriveData):
    return _rk4_kkt(d.params, y, u, interval_length(d.dt, k))


def _stage_cost(y, u, k, d: DriveData):
    return interval_length(d.dt, k) * u @ d.W @ u


def zero_terminal_cost(y, d):
    """No terminal cost (the goal is a constraint)."""
    return 0.0 * y[0]


def state_limits(y, p: VLWIPParams):
    """The prismatic and pitch limits on a reduced state as ``<= 0`` rows (4,)."""
    return state_limit_rows(p, y[Y.l], y[Y.theta])


def _stage_ineq(y, u, k, d: DriveData):
    p = d.params
    # y_0 is the given start state: its limits are not decision variables.
    limits = jnp.where(k > 0, state_limits(y, p), -1.0)
    return jnp.concatenate([limits, friction_cone_rows(p, _kkt_force(p, y, u))])


def _terminal_ineq(y, d: DriveData):
    return state_limits(y, d.params)


def _terminal_eq(y, d: DriveData):
    return jnp.stack([y[Y.x] - d.x_goal, y[Y.theta], y[Y.xd], y[Y.ld], y[Y.thetad]])


def _control_bounds(k, d: DriveData):
    return control_box(d.params, d.dt.dtype)


def drive_problem(intervals: int = DriveTask().intervals) -> Problem:
    """The T1 :class:`Problem` with ``N = intervals`` on the KKT ground model
    (the same object for the same ``N``: the solver compiles once)."""
    return _drive_problem(_check_intervals(intervals), False)


def drive_data(params: VLWIPParams | None = None, task: DriveTask = DriveTask(),
               weights: CostWeights = CostWeights()) -> DriveData:
    """``DriveData`` from the task definitions (float64 if x64 is enabled)."""
    params = as_data_params(params)
    dtype = jnp.result_type(float)
    return DriveData(params=params, dt=jnp.asarray(task.horizon / task.intervals, dtype),
                     x_goal=jnp.asarray(task.x_goal, dtype),
                     W=jnp.asarray(weights.matrix(), dtype))


def drive_initial_guess(params: VLWIPParams | None = None, task: DriveTask = DriveTask()):
    """``(y0 (6,), U (N, 2))``: the start state (upright at rest) and the
    initial controls ``u = [0, m_b g]`` held (the leg carries the body)."""
    params = default_params() if params is None else params
    dtype = jnp.result_type(float)
    y0 = jnp.asarray(reduce_ground_state(task.start_state(params)), dtype)
    u = jnp.asarray(hold_control(params), dtype)
    return y0, jnp.tile(u, (task.intervals, 1))


reduced_step = rk4(reduced.reduced_ode)
"""``reduced_step(params, y (6,), u (2,), dt) -> y+``: one RK4 step of the
planner's closed-form ground model, controls held (the MPC's model)."""


def _fast_dynamics(y, u, k, d):
    return reduced_step(d.params, y, u, interval_length(d.dt, k))


def linearize(params: VLWIPParams, y_ref, u_ref, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(A (6, 6), B (6, 2))``: the Jacobians of :data:`reduced_step` at
    ``(y_ref, u_ref)`` for the step ``dt`` [s], in float64 (NumPy)."""
    # constants, also when called while a controller is built under a trace
    with jax.enable_x64(True), jax.ensure_compile_time_eval():
        p64 = jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64), params)
        f = lambda y, u: reduced_step(p64, y, u, jnp.asarray(dt, jnp.float64))  # noqa: E731
        y0 = jnp.asarray(y_ref, jnp.float64)
        u0 = jnp.asarray(u_ref, jnp.float64)
        return np.asarray(jax.jacfwd(f, 0)(y0, u0)), np.asarray(jax.jacfwd(f, 1)(y0, u0))


def lqr_cost_to_go(params: VLWIPParams, y_ref, u_ref, dt: float, Q, W,
                   iterations: int = 20000, tol: float = 1e-11) -> np.ndarray:
    """``P`` (6, 6) of the discrete algebraic Riccati equation of
    :data:`reduced_step` (``dt`` [s]) linearised at ``(y_ref, u_ref)``, stage
    cost ``dt (dy^T Q dy + du^T W du)`` (NumPy, value iteration; an unweighted
    ``x``, which does not enter the dynamics, keeps a zero row and column)."""
    A, B = linearize(params, y_ref, u_ref, dt)
    Qd, Rd = dt * np.asarray(Q, float), dt * np.asarray(W, float)
    P = Qd.copy()
    for _ in range(iterations):
        K = np.linalg.solve(Rd + B.T @ P @ B, B.T @ P @ A)
        P_new = Qd + A.T @ P @ (A - B @ K)
        P_new = 0.5 * (P_new + P_new.T)
        done = np.max(np.abs(P_new - P)) <= tol * max(1.0, np.max(np.abs(P_new)))
        P = P_new
        if done:
            break
    if not np.all(np.isfinite(P)):
        raise RuntimeError("the LQR terminal cost did not converge")
    return P


def tracking_cost(params: VLWIPParams, y_ref, u_ref, dt: float, q, W) -> TrackingCost:
    """The :class:`TrackingCost` of the stage cost ``dt (dy^T diag(q) dy + du^T
    W du)`` at ``(y_ref, u_ref)`` (NumPy, static: the linearisation point) for
    the knot step ``dt`` [s]. ``q`` (6,) may be traced (the weights as data,
    e.g. under ``jax.grad``): ``P`` is then :func:`vlwip_jax.ocp.riccati.dare`
    of :func:`linearize`, differentiable in ``q``; concrete weights get
    :func:`lqr_cost_to_go` (the same ``P`` to its 1e-11 tolerance, and bit
    for bit the terminal cost the MPCs had before their weights were data:
    the closed loops on rough terrain are chaotic enough to turn a 1e-11
    change into another fall at H = 0.4 m)."""
    dtype = jnp.result_type(float)
    if isinstance(q, jax.core.Tracer):
        A, B = linearize(params, y_ref, u_ref, dt)
        q = jnp.asarray(q).astype(dtype)
        P = dare(jnp.asarray(A, dtype), jnp.asarray(B, dtype), dt * jnp.diag(q),
                 jnp.asarray(dt * np.asarray(W, float), dtype))
        return TrackingCost(q=q, P=P)
    q = np.asarray(q, float)
    P = lqr_cost_to_go(params, y_ref, u_ref, dt, np.diag(q), W)
    return TrackingCost(q=jnp.asarray(q, dtype), P=jnp.asarray(P, dtype))


def tracking_cost_of(d: DriveData) -> TrackingCost:
    """``d.cost``, checked: a tracking problem reads its weights from its data."""
    if not isinstance(d.cost, TrackingCost):
        raise ValueError("a tracking problem reads its weights from its data: set DriveData.cost "
                         f"(speed_cost / goal_cost), got {d.cost!r}")
    return d.cost


def _fast_stage_ineq(y, u, k, d):
    p = d.params
    limits = jnp.where(k > 0, state_limits(y, p), -1.0)
    _, lam = reduced.reduced_ground_dynamics(p, reduced.guard_length(p, y), u)
    return jnp.concatenate([limits, friction_cone_rows(p, lam)])


def fast_drive_problem(intervals: int) -> Problem:
    """T1 with ``N = intervals`` and the closed-form dynamics
    (:func:`vlwip_jax.model.reduced.reduced_ode`): the same rows, order and
    :class:`DriveData` as :func:`drive_problem`; the MPC's model."""
    return _drive_problem(_check_intervals(intervals), True)


def _check_intervals(intervals) -> int:
    if not (isinstance(intervals, (int, np.integer)) and intervals >= 1):
        raise ValueError(f"intervals must be an int >= 1, got {intervals!r}")
    return int(intervals)


@functools.cache  # a Problem compares by identity: one object per shape, one compile
def _drive_problem(intervals: int, closed_form: bool) -> Problem:
    return Problem(
        dynamics=_fast_dynamics if closed_form else _dynamics, stage_cost=_stage_cost,
        terminal_cost=zero_terminal_cost, horizon=intervals, state_dim=len(Y), control_dim=2,
        stage_ineq=_fast_stage_ineq if closed_form else _stage_ineq,
        terminal_ineq=_terminal_ineq, terminal_eq=_terminal_eq, control_bounds=_control_bounds)
