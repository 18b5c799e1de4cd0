"""T2 (paper V-A): from driving on four wheels to balancing on two.

The robot starts lying on its support wheels (on the leg's fixed outer tube,
``params.support_distance`` from the axle), tilted at ``theta0``, driving at
``speed``. Two phases on the reduced ground state ``y = [x, l, theta, xd, ld,
thetad]`` (:mod:`vlwip_jax.model.state`), controls ``[tau, f]``:

* lying, intervals ``0 .. N_lie-1`` over ``t_liftoff``: ``theta = theta0``,
  ``thetad = 0`` held by the unilateral support force
  (:func:`vlwip_jax.model.reduced.lying_dynamics`), ``lambda_s >= 0`` at both
  ends of every interval;
* free, intervals ``N_lie .. N-1`` over ``T - t_liftoff``: the wheel on the
  ground (:func:`vlwip_jax.model.reduced.reduced_ode`), ``theta >= theta0``
  at every knot, and at the lift-off knot ``thetadd >= 0`` (the body leaves
  the support; it does not fall back on it).

Lift-off happens at a knot, so no interval mixes the two modes: a body
cannot leave the support mid-interval. The phase durations are data
(:class:`SwingUpData`), so ``dJ*/dt_liftoff`` comes from the envelope theorem
(:func:`liftoff_gradient`) and the lift-off time is optimised by projected
gradient descent inside its window (:func:`optimize_liftoff`). Goal at ``T``:
``theta = 0``, ``thetad = xd = ld = 0``; ``x`` and ``l`` free within bounds.
Cost: the paper's effort ``sum dt u^T W u``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from vlwip_jax.model import reduced
from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import S, Y, reduce_ground_state, upright_at_rest
from vlwip_jax.ocp.augmented_lagrangian import solve
from vlwip_jax.ocp.compilation import planner_jit
from vlwip_jax.ocp.continuation import (ContinuationOptions, ContinuationSolution,
                                        solve_continuation, warm_start)
from vlwip_jax.ocp.integrators import rk4, rk4_scan
from vlwip_jax.ocp.problem import Problem, Solution, SolverOptions
from vlwip_jax.ocp.realtime import RTISettings
from vlwip_jax.ocp.sensitivity import value_gradient
from vlwip_jax.ocp.shooting import ShootingOptions, solve_shooting
from vlwip_jax.tasks.common import (CostWeights, PDGains, as_data_params, control_box,
                                    friction_cone_rows, state_limit_rows)
from vlwip_jax.tasks.drive import zero_terminal_cost
from vlwip_jax.tasks.jump import JUMP_SHOOTING_OPTIONS

__all__ = ["SwingUpTask", "SwingUpData", "swingup_problem", "swingup_data",
           "swingup_initial_guess", "guess_policy", "solve_swingup", "SWINGUP_CONTINUATION",
           "solve_swingup_shooting", "SWINGUP_SHOOTING_OPTIONS", "SWINGUP_METHODS", "liftoff_gradient", "optimize_liftoff",
           "LiftoffRecord", "swingup_phase_labels", "swingup_interval_dts", "support_forces",
           "LIFTOFF_PHASE", "SUPPORT_PHASE", "SWINGUP_SOLVER_OPTIONS",
           "SwingUpScheduleData", "swingup_schedule_problem", "swingup_schedule_data",
           "swingup_schedule", "SwingUpMPCSettings", "UPRIGHT_TOL", "STILL_TOL",
           "SETTLE_AFTER", "EPISODE", "SETTLE_START"]

SUPPORT_PHASE = 3  # phase label of an interval lying on the support (0: ground, free)
LIFTOFF_PHASE = 0

# The closed loop's success (issue 11): upright and still within SETTLE_AFTER of T
UPRIGHT_TOL = 0.05  # rad: |theta| below this is upright
STILL_TOL = 0.05  # m/s: |xd| below this is still
SETTLE_AFTER = 1.0  # s: upright and still from T + SETTLE_AFTER to the end of the episode
EPISODE = 7.0  # s: a closed-loop episode (T + SETTLE_AFTER and one more second of holding)
SETTLE_START = 0.3  # s: the robot left at rest on its support before it gets its speed


@dataclasses.dataclass(frozen=True)
class SwingUpTask:
    """T2's numbers.

    Attributes:
      speed: initial forward speed ``xd`` [m/s] (``phid = speed / R_w``).
      theta0: pitch lying on the support [rad] (``-pi/2 + 0.4``: the leg 23 deg
        above the horizontal; ``-pi/2`` is infeasible, :func:`liftoff_capability`).
      horizon: ``T`` [s].
      intervals: ``N`` in all; ``intervals_lying`` of them on the support.
      liftoff_window: ``[t_min, t_max]`` [s] of the lift-off time.
      liftoff_time: the lift-off time of a fixed-time plan [s]; ``None``: the
        middle of the window is the first guess and the time is optimised.
    """

    speed: float = 3.0  # m/s
    theta0: float = -math.pi / 2 + 0.4  # rad
    horizon: float = 5.0  # s
    intervals: int = 100
    intervals_lying: int = 20
    liftoff_window: tuple[float, float] = (0.0, 0.5)  # s
    liftoff_time: float | None = None  # s

    def start_state(self, params: VLWIPParams) -> np.ndarray:
        s = upright_at_rest(params, theta=self.theta0)
        s[S.xd] = self.speed
        s[S.phid] = self.speed / float(params.R_w)
        return s

    @property
    def intervals_free(self) -> int:
        return self.intervals - self.intervals_lying

    def validate(self, params: VLWIPParams | None = None) -> "SwingUpTask":
        params = default_params() if params is None else params
        lo, hi = self.liftoff_window
        if not (0 < self.intervals_lying < self.intervals):
            raise ValueError(f"intervals_lying must lie in (0, intervals = {self.intervals}), "
                             f"got {self.intervals_lying!r}")
        if not (np.isfinite(self.horizon) and self.horizon > 0):
            raise ValueError(f"horizon must be a positive number of seconds, got {self.horizon!r}")
        if not (0 <= lo <= hi < self.horizon):
            raise ValueError(f"liftoff_window must satisfy 0 <= start <= end < T = "
                             f"{self.horizon:g} s, got {self.liftoff_window!r}")
        if self.liftoff_time is not None and not lo <= self.liftoff_time <= hi:
            raise ValueError(f"liftoff_time {self.liftoff_time!r} s lies outside the window "
                             f"{self.liftoff_window!r}")
        if not float(params.theta_min) <= self.theta0 < 0:
            raise ValueError(f"theta0 must lie in [theta_min = {float(params.theta_min):.4f}, 0) "
                             f"rad, got {self.theta0!r}")
        return self

    def first_liftoff_time(self) -> float:
        lo, hi = self.liftoff_window
        return float(self.liftoff_time) if self.liftoff_time is not None else 0.5 * (lo + hi)


class SwingUpData(NamedTuple):
    """Problem data of T2 (a pytree).

    Attributes:
      params: robot parameters.
      durations: (2,) ``[t_liftoff, T - t_liftoff]`` [s]; each phase has a
        uniform step.
      theta0: () pitch on the support [rad].
      W: (2, 2) cost weight.
    """

    params: VLWIPParams
    durations: jax.Array
    theta0: jax.Array
    W: jax.Array


def swingup_data(params: VLWIPParams | None = None, task: SwingUpTask = SwingUpTask(),
                 liftoff_time: float | None = None,
                 weights: CostWeights = CostWeights()) -> SwingUpData:
    """:class:`SwingUpData` with the lift-off at ``liftoff_time`` [s] (default
    :meth:`SwingUpTask.first_liftoff_time`)."""
    params = as_data_params(params)
    dtype = jnp.result_type(float)
    t_lo = task.first_liftoff_time() if liftoff_time is None else float(liftoff_time)
    return SwingUpData(params=params,
                       durations=jnp.asarray([t_lo, task.horizon - t_lo], dtype),
                       theta0=jnp.asarray(task.theta0, dtype),
                       W=jnp.asarray(weights.matrix(), dtype))


# (lying, free) steps. The planner's: the RK4 stages in a scan, so that each
# model appears once in the solve's program (XLA compile 9.9 -> 7.2 s on T2's
# one solve); the MPC keeps the unrolled steps its rates were measured with.
_PLANNER_STEPS = (rk4_scan(reduced.lying_ode), rk4_scan(reduced.reduced_ode))
_MPC_STEPS = (rk4(reduced.lying_ode), rk4(reduced.reduced_ode))


def _weight_fraction(p, force):
    """``force / (m_t g)``: a support force as a fraction of the weight."""
    return force / (p.m_t * p.g)


def _scaled_support(p, y, u):
    """``lambda_s / (m_t g)`` (): the support force as a fraction of the weight."""
    return _weight_fraction(p, reduced.lying_dynamics(p, y, u)[2])


def _build_problem(horizon: int, lying: Callable, dt_of: Callable,
                   steps: tuple[Callable, Callable]) -> Problem:
    """T2's rows and dynamics on ``horizon`` intervals; ``lying(k, d)`` (bool)
    says whether interval ``k`` lies on the support, ``dt_of(k, d)`` its step
    [s]; ``steps``: the lying and free models' discrete steps ``(p, y, u, dt)
    -> y+``. The lift-off knot is the first free one after a lying interval."""
    lying_step, free_step = steps

    def liftoff(k, d):
        return (k > 0) & lying(jnp.maximum(k - 1, 0), d) & ~lying(k, d)

    def on_support(y, k, d):
        # the lying model divides by sin(theta): evaluate it at theta0 where it
        # is not selected, so that no inf reaches a derivative through a select
        return jnp.where(lying(k, d), y, y.at[Y.theta].set(d.theta0))

    def dynamics(y, u, k, d):
        dt = dt_of(k, d)
        return jax.lax.cond(lying(k, d),
                            lambda y: lying_step(d.params, on_support(y, k, d), u, dt),
                            lambda y: free_step(d.params, y, u, dt), y)

    def stage_cost(y, u, k, d):
        return dt_of(k, d) * u @ d.W @ u

    def stage_ineq(y, u, k, d):
        p, off = d.params, -1.0
        is_lying = lying(k, d)
        y_s = on_support(y, k, d)
        _, lam_lying, support_start = reduced.lying_dynamics(p, y_s, u)  # once: rows and cone
        lam_start = _weight_fraction(p, support_start)
        lam_end = _scaled_support(p, lying_step(p, y_s, u, dt_of(k, d)), u)
        support = jnp.where(is_lying, -jnp.stack([lam_start, lam_end]), off)
        acc_free, lam_free = reduced.reduced_ground_dynamics(p, reduced.guard_length(p, y), u)
        cone = friction_cone_rows(p, jnp.where(is_lying, lam_lying, lam_free))
        # the first free interval starts at the lift-off: the body must rise (the
        # free robot's thetadd >= 0 there, else it falls back on the support)
        at_liftoff = liftoff(k, d)
        rise = jnp.where(at_liftoff, -acc_free[2] / (p.g / p.l_nominal), off)  # thetadd
        # state rows at knots k >= 1 (knot 0 is the given start)
        limits = jnp.where(k > 0, state_limit_rows(p, y[Y.l], y[Y.theta]), off)
        above = jnp.where(~is_lying & ~at_liftoff & (k > 0), d.theta0 - y[Y.theta], off)
        return jnp.concatenate([support, cone, rise[None], limits, above[None]])

    def terminal_ineq(y, d):
        p = d.params
        return jnp.concatenate([state_limit_rows(p, y[Y.l], y[Y.theta]),
                                (d.theta0 - y[Y.theta])[None]])

    def terminal_eq(y, d):
        return jnp.stack([y[Y.theta], y[Y.xd], y[Y.ld], y[Y.thetad]])

    def control_bounds(k, d):
        return control_box(d.params, d.W.dtype)

    return Problem(dynamics=dynamics, stage_cost=stage_cost, terminal_cost=zero_terminal_cost,
                   horizon=horizon, state_dim=len(Y), control_dim=2,
                   stage_ineq=stage_ineq, terminal_ineq=terminal_ineq, terminal_eq=terminal_eq,
                   control_bounds=control_bounds)


@functools.cache  # one Problem object per split: one compilation
def _problem(n_lying: int, n_free: int) -> Problem:
    counts = (n_lying, n_free)

    def lying(k, d):
        return k < n_lying

    def dt_of(k, d):
        dts = d.durations / jnp.asarray(counts, d.durations.dtype)
        return jnp.where(lying(k, d), dts[0], dts[1])

    return _build_problem(n_lying + n_free, lying, dt_of, _PLANNER_STEPS)


def swingup_problem(task: SwingUpTask = SwingUpTask()) -> Problem:
    """T2's :class:`Problem` for the task's split of intervals (cached)."""
    return _problem(int(task.intervals_lying), int(task.intervals_free))


class SwingUpScheduleData(NamedTuple):
    """Data of T2's MPC problem (:func:`swingup_schedule_problem`): the
    schedule is data, so one compiled problem serves every control step.

    Attributes:
      params, theta0, W: as :class:`SwingUpData`.
      lying: (N,) bool, interval ``k`` lies on the support.
      dt: (N,) step of every interval [s].
    """

    params: VLWIPParams
    theta0: jax.Array
    W: jax.Array
    lying: jax.Array
    dt: jax.Array


@functools.cache  # one Problem object per N
def swingup_schedule_problem(intervals: int) -> Problem:
    """T2's problem on ``intervals`` knots whose phases and steps are data
    (:class:`SwingUpScheduleData`): the same rows, in the same order, as
    :func:`swingup_problem`, so a plan's multipliers carry over."""
    return _build_problem(int(intervals), lambda k, d: d.lying[k], lambda k, d: d.dt[k],
                          _MPC_STEPS)


def swingup_schedule_data(data: SwingUpData, lying, dt) -> SwingUpScheduleData:
    """:class:`SwingUpScheduleData` from ``data`` and a schedule ``lying``,
    ``dt`` (N,) (:func:`swingup_schedule`)."""
    return SwingUpScheduleData(params=data.params, theta0=data.theta0, W=data.W,
                               lying=jnp.asarray(lying, bool),
                               dt=jnp.asarray(dt, data.W.dtype))


def swingup_schedule(t, t_liftoff, T, intervals: int, horizon_min: float,
                     lying_weight: float = 1.0):
    """The MPC's knots at time ``t`` [s]: ``intervals`` knots spread over what
    is left of the lying phase (until ``t_liftoff``) and of the free phase
    (until ``T``, at least ``horizon_min`` [s] from its start: after ``T`` the
    horizon recedes, balancing at rest). Each phase with time left gets at
    least one knot and about its share of the time, a lying second counting
    ``lying_weight`` free ones (the plan's ratio of steps, so that at ``t =
    0`` the knots are the plan's own: 20 lying knots of 25 ms, 80 free of
    56 ms for T2's defaults, ``lying_weight = 2.25``).

    Returns ``(lying (N,) bool, dt (N,) [s])``."""
    N = intervals
    r_lie = jnp.maximum(t_liftoff - t, 0.0)
    r_free = jnp.maximum(T - jnp.maximum(t, t_liftoff), horizon_min)
    n_lie = jnp.round(N * lying_weight * r_lie / (lying_weight * r_lie + r_free))
    n_lie = jnp.where(r_lie > 1e-9, jnp.clip(n_lie, 1, N - 1), 0)
    k = jnp.arange(N)
    lying = k < n_lie
    dt = jnp.where(lying, r_lie / jnp.maximum(n_lie, 1), r_free / jnp.maximum(N - n_lie, 1))
    return lying, dt


@dataclasses.dataclass(frozen=True)
class SwingUpMPCSettings:
    """T2's MPC (:func:`vlwip_jax.control.swingup.swingup_mpc_controller`), static.

    The defaults iterate each step to a plan feasible to 1e-3 (budget 8, on
    80 knots), the multipliers updated whenever an inner problem is solved;
    a step that does not get there applies the last converged plan's policy
    and counts as a fallback (measurements: docs/control.md).

    Attributes:
      intervals: the constant number of knots ``N`` of every re-solve.
      horizon_min: shortest free-phase horizon [s] (after ``T - horizon_min``
        the horizon stops shrinking: balancing at rest).
      liftoff_pitch: the body counts as lifted off once the observed pitch
        is this far above ``theta0`` [rad] (a lift-off seen before the plan's
        moves the schedule's lift-off to then).
      rti: the real-time iterations (:class:`~vlwip_jax.ocp.realtime.RTISettings`).
        The penalty floor 100: with the plan's own (about 1) the re-solved
        plans' leg sagged 1-5 cm below ``l_min`` while lying, beyond the
        tolerance. Multipliers updated after every solved inner problem
        (``"always"`` with ``tolerance``): after every fixed iteration the
        unconverged iterates' multipliers drifted and the robot fell; without
        updates far more steps miss 1e-3 (docs/control.md, docs/planning.md).
    """

    intervals: int = 80
    horizon_min: float = 1.0
    liftoff_pitch: float = 0.01
    rti: RTISettings = RTISettings(iterations=8, tolerance=1e-3, stationarity=1e-5,
                                   full_step_first=True, reg=1e-6, penalty_min=100.0,
                                   multiplier_update="always", violation_from_knot=0)

    def validate(self) -> "SwingUpMPCSettings":
        if not (isinstance(self.intervals, int) and self.intervals >= 2):
            raise ValueError(f"intervals must be an int >= 2, got {self.intervals!r}")
        for name in ("horizon_min", "liftoff_pitch"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive and finite, got {v!r}")
        self.rti.validate()
        return self


def swingup_phase_labels(task: SwingUpTask = SwingUpTask()) -> np.ndarray:
    """(N,) int: :data:`SUPPORT_PHASE` while lying, 0 (ground, free) after."""
    return np.repeat([SUPPORT_PHASE, LIFTOFF_PHASE], [task.intervals_lying, task.intervals_free])


def swingup_interval_dts(data: SwingUpData, task: SwingUpTask = SwingUpTask()) -> jax.Array:
    """(N,) step of every interval [s]."""
    n = (task.intervals_lying, task.intervals_free)
    dts = data.durations / jnp.asarray(n, data.durations.dtype)
    return jnp.repeat(dts, np.asarray(n), axis=-1, total_repeat_length=sum(n))


def guess_policy(params: VLWIPParams, y: jax.Array, gains: PDGains = PDGains()) -> jax.Array:
    """The paper's PD balance law toward the goal (upright, at rest, ``l``
    nominal; ``x`` free) on the reduced state, clipped to the actuator box:
    the rollout that seeds the solver. It knows nothing of how to swing up."""
    e = -y  # desired minus measured, desired = 0 for theta and the rates
    tau = -gains.kp_theta * e[Y.theta] - gains.kd_theta * e[Y.thetad] - gains.kd_x * e[Y.xd]
    f = params.m_b * params.g + gains.kp_f * (params.l_nominal - y[Y.l]) + gains.kd_f * e[Y.ld]
    lo, hi = control_box(params, y.dtype)
    return jnp.clip(jnp.stack([tau, f]), lo, hi)


def swingup_initial_guess(params: VLWIPParams | None = None, task: SwingUpTask = SwingUpTask(),
                          data: SwingUpData | None = None):
    """``(y0 (6,), U (N, 2))``: the lying, driving start and the controls of
    :func:`guess_policy` rolled out on the planner's own model over ``data``'s
    schedule (default :func:`swingup_data`)."""
    params = default_params() if params is None else params
    data = swingup_data(params, task) if data is None else data
    dtype = jnp.result_type(float)
    y0 = jnp.asarray(reduce_ground_state(task.start_state(params)), dtype)
    return y0, _guess_rollout(swingup_problem(task), y0, data)


@functools.partial(jax.jit, static_argnums=0)
def _guess_rollout(problem: Problem, y0, data):
    def step(y, k):
        u = guess_policy(data.params, y)
        return problem.dynamics(y, u, k, data), u
    return jax.lax.scan(step, y0, jnp.arange(problem.horizon))[1]


SWINGUP_SOLVER_OPTIONS = SolverOptions(constraint_tol=1e-5, max_outer_iterations=30,
                                       max_total_iterations=1500)


SWINGUP_CONTINUATION = ContinuationOptions(initial_step=0.05, max_step=0.15, grow=1.3)
GUESS_FREE_TIME = 0.75  # s: the free phase of the first, short solve (converges from the guess)


# One multiple-shooting solve from the naive knots: T3's settings with the LQ
# direction unclipped (clipped, the linear rollout of the falling body
# diverges and every trial is rejected), no trial point with larger gaps than
# the naive knots' (with 10x allowed, the first inner solve traded a 20-fold
# growth of the gaps for small drops of L_A and ended far off the dynamics;
# whether the next one recovered was a matter of rounding), and a larger
# budget (the tail of the multiplier updates at violations 1e-4; 100-2500
# iterations over lift-off times and variants: docs/planning.md).
SWINGUP_SHOOTING_OPTIONS = JUMP_SHOOTING_OPTIONS._replace(
    clip_direction=False, theta_max_factor=1.0, solver=JUMP_SHOOTING_OPTIONS.solver._replace(
        max_outer_iterations=40, max_total_iterations=4000))
SWINGUP_METHODS = ("auto", "shooting", "continuation")


def solve_swingup_shooting(data: SwingUpData, task: SwingUpTask = SwingUpTask(),
                           options: ShootingOptions = SWINGUP_SHOOTING_OPTIONS) -> Solution:
    """Solve T2 on ``data`` in one multiple-shooting AL-iLQR solve
    (:func:`vlwip_jax.ocp.shooting.solve_shooting`), no continuation, from the
    naive knots: the start state at every knot, the controls of
    :func:`guess_policy` rolled out over ``data``'s schedule (IPOPT's guess in
    ``benchmarks/plan.py``)."""
    problem = swingup_problem(task)
    y0 = jnp.asarray(reduce_ground_state(task.start_state(data.params)), data.W.dtype)
    return _solve_shooting(problem, y0, data, options)


@planner_jit(static_argnums=(0, 3))
def _solve_shooting(problem, y0, data, options):
    U = _guess_rollout(problem, y0, data)
    X = jnp.broadcast_to(y0, (problem.horizon + 1, y0.shape[0]))
    return solve_shooting(problem, y0, U, data, X, options=options)


def solve_swingup(data: SwingUpData, task: SwingUpTask = SwingUpTask(),
                  warm: Solution | None = None,
                  options: SolverOptions = SWINGUP_SOLVER_OPTIONS,
                  continuation: ContinuationOptions = SWINGUP_CONTINUATION,
                  method: str = "auto"):
    """Solve T2 on ``data``; returns a
    :class:`~vlwip_jax.ocp.continuation.ContinuationSolution`.

    ``warm`` (a converged neighbour, e.g. at a nearby lift-off time): one
    solve from its feedback policy rolled out on ``data`` (``method`` is then
    ignored). Otherwise ``method``: ``"shooting"`` -- one multiple-shooting
    solve from the naive knots (:func:`solve_swingup_shooting`);
    ``"continuation"`` -- the walk in the free phase's duration, from
    :data:`GUESS_FREE_TIME` (a swing-up that the solver finds from
    :func:`guess_policy`'s rollout) to ``data``'s: over a long horizon the
    rollout of the unstable pendulum is too far from any plan to start a
    single-shooting solve from; ``"auto"`` (the default) -- the one solve,
    the walk only if it did not converge (``solves``, ``failures`` and
    ``inner_iterations`` then count both).
    """
    if method not in SWINGUP_METHODS:
        raise ValueError(f"method must be one of {SWINGUP_METHODS}, got {method!r}")
    problem = swingup_problem(task)
    y0 = jnp.asarray(reduce_ground_state(task.start_state(data.params)), data.W.dtype)
    if warm is not None:
        return _solve_warm(problem, y0, warm_start(problem, y0, warm, data), data, options)
    shot = None
    if method != "continuation":
        sol = solve_swingup_shooting(data, task)
        one = jnp.asarray(1, jnp.int32)
        shot = ContinuationSolution(sol, jnp.where(sol.converged, 1.0, -1.0).astype(y0.dtype),
                                    one, (~sol.converged).astype(jnp.int32),
                                    sol.inner_iterations)
        if method == "shooting" or bool(sol.converged):
            return shot
    free = jnp.minimum(data.durations[1], GUESS_FREE_TIME)
    start = data._replace(durations=data.durations.at[1].set(free))
    U = _guess_rollout(problem, y0, start)
    res = _solve_walk(problem, y0, U, start, data, options, continuation)
    if shot is None:
        return res
    return res._replace(solves=res.solves + shot.solves, failures=res.failures + shot.failures,
                        inner_iterations=res.inner_iterations + shot.inner_iterations)


@planner_jit(static_argnums=(0, 4))
def _solve_warm(problem, y0, U, data, options):
    sol = solve(problem, y0, U, data, options=options)
    one = jnp.asarray(1, jnp.int32)
    return ContinuationSolution(sol, jnp.where(sol.converged, 1.0, -1.0).astype(y0.dtype),
                                one, (~sol.converged).astype(jnp.int32), sol.inner_iterations)


@planner_jit(static_argnums=(0, 5, 6))
def _solve_walk(problem, y0, U, start, data, options, continuation):
    return solve_continuation(problem, y0, U, start, data, options=options,
                              continuation=continuation)


def support_forces(params: VLWIPParams, states, controls, task: SwingUpTask = SwingUpTask()):
    """(N,) support force at the start of every interval [N]; 0 once free."""
    lam = jax.vmap(lambda y, u: reduced.lying_dynamics(params, y, u)[2])(
        jnp.asarray(states)[:-1], jnp.asarray(controls))
    return np.where(swingup_phase_labels(task) == SUPPORT_PHASE, np.asarray(lam), 0.0)


def liftoff_gradient(data: SwingUpData, solution: Solution, task: SwingUpTask = SwingUpTask()):
    """``dJ*/dt_liftoff`` () [1/s] at a converged ``solution`` (envelope theorem:
    the derivative of the Lagrangian in the data, ``T`` held)."""
    y0, _ = swingup_initial_guess(data.params, task)
    _, g = value_gradient(swingup_problem(task), y0, solution, data)
    return g.durations[0] - g.durations[1]


class LiftoffRecord(NamedTuple):
    """One visited lift-off time of :func:`optimize_liftoff`."""

    liftoff_time: float
    cost: float
    gradient: float
    converged: bool
    max_violation: float
    seconds: float


def optimize_liftoff(params: VLWIPParams | None = None, task: SwingUpTask = SwingUpTask(),
                     steps: int = 12, learning_rate: float | None = None, tol: float = 1e-4,
                     progress: Callable[[str], None] | None = None):
    """Optimise the lift-off time inside ``task.liftoff_window`` by projected
    gradient descent (optax Adam on ``t_liftoff``, the gradient from
    :func:`liftoff_gradient`; each re-solve warm-started from the last
    converged one and, beside it, one cold multiple-shooting solve from the
    naive knots, the cheaper converged one kept; ``progress`` gets a line
    per step). ``learning_rate``
    [s] defaults to a tenth of the window (Adam's steps are about that long).

    Returns ``(history [LiftoffRecord], (data, solution))`` of the cheapest
    converged plan visited.
    """
    params = default_params() if params is None else params
    task = task.validate(params)
    lo, hi = task.liftoff_window
    t = jnp.asarray(task.first_liftoff_time())
    if learning_rate is None:
        learning_rate = 0.1 * max(hi - lo, 1e-3)
    opt = optax.adam(learning_rate)
    state = opt.init(t)
    history, best, warm = [], None, None
    for i in range(steps):
        t0 = time.perf_counter()
        data = swingup_data(params, task, float(t))
        res = solve_swingup(data, task, warm)
        if warm is not None and not bool(res.solution.converged):
            res = solve_swingup(data, task)  # the warm start failed: the default solve
        elif warm is not None:
            # a warm start can carry the plan into a worse local optimum
            # (lift-off 0.3988 s, warm from 0.35 s: 0.497 against the cold
            # solve's 0.376): the cold one solve beside it, the cheaper kept
            cold = solve_swingup(data, task, method="shooting")
            if bool(cold.solution.converged) and cold.solution.cost < res.solution.cost:
                res = cold
        sol = res.solution
        ok = bool(sol.converged)
        g = float(liftoff_gradient(data, sol, task)) if ok else float("nan")
        rec = LiftoffRecord(float(t), float(sol.cost), g, ok, float(sol.max_violation),
                            time.perf_counter() - t0)
        history.append(rec)
        if progress is not None:
            progress(f"lift-off step {i + 1}/{steps}: t = {rec.liftoff_time:.4f} s, "
                     f"J = {rec.cost:.5f}, dJ/dt = {g:+.4f}, converged {ok}")
        if not ok:
            break
        warm = sol
        if best is None or rec.cost < float(best[1].cost):
            best = (data, sol)
        update, state = opt.update(jnp.asarray(g), state, t)
        t_new = jnp.clip(optax.apply_updates(t, update), lo, hi)
        if abs(float(t_new - t)) < tol:
            break
        t = t_new
    return history, best
