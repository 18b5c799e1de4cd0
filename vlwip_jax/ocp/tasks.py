"""Problem builders for the paper's planning tasks on the VL-WIP.

T1 (drive 1 m upright and stop, paper V-B) on rigid, non-slipping flat
ground (:func:`vlwip_jax.dynamics.ground_dynamics`); T3 (jump over a gap,
:func:`jump_problem`, full 10-state, three phases) and T2 (swing-up,
:func:`swingup_problem`, T1's reduced state plus a support force) further
down, and the jump with a per-interval phase schedule for the MPC
(:func:`jump_schedule_problem`). Status: T1 converges from the naive guess;
T3 converges from it by continuation (:func:`solve_jump`); T2 is infeasible
with the tasks.md torque limit (:func:`swingup_liftoff_acceleration`).

Reduced ground state. On the ground ``z = R_w`` and ``zd = 0`` are fixed
and the wheel rolls without slip, ``xd = R_w phid``; the wheel angle ``phi``
does not enter the dynamics. The planner therefore uses

    y = [x, l, theta, xd, ld, thetad]   (6,)   [m, m, rad, m/s, m/s, rad/s]

with controls ``u = [tau, f]`` [N m, N]; :func:`lift_ground_state` maps back
to the full ``[q, qd]`` (10,) (``phi = x / R_w``, i.e. ``phi = 0`` at ``x = 0``).
The continuous dynamics ``yd = [xd, ld, thetad, xdd, ldd, thetadd]`` with the
accelerations of the KKT solve are integrated with one classical RK4 step per
interval (zero-order-hold controls), ``dt = T / N``.

Constraints of T1:

* box ``|tau| <= tau_max``, ``|f| <= f_max`` (exact, in the iLQR);
* path, at every knot ``k >= 1`` (and on ``y_N``): ``l_min <= l <= l_max``,
  ``theta_min <= theta <= theta_max``;
* contact, at every knot ``k >= 0`` with the force at ``(y_k, u_k)``:
  ``lambda_z >= 0`` and ``|lambda_x| <= mu lambda_z``, scaled by
  ``1 / (m_t g)`` (dimensionless rows, better conditioned penalties);
* terminal: ``x = x_goal``, ``theta = 0``, ``xd = ld = thetad = 0``.

Cost: ``sum_k dt u_k^T W u_k`` with ``W`` from :class:`~vlwip_jax.tasks.CostWeights`.

All numbers (robot parameters, goal, ``dt``, ``W``) are in the ``data``
pytree, so one compiled solver serves any robot/goal/horizon length ``T`` (the
number of intervals ``N`` is static) and can be ``vmap``-ed over them.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from vlwip_jax import dynamics as _dyn
from vlwip_jax.ocp.continuation import (ContinuationOptions, ContinuationSolution,
                                        solve_continuation)
from vlwip_jax.ocp.problem import Problem, SolverOptions
from vlwip_jax.params import VLWIPParams, default_params
from vlwip_jax.sim.integrators import rk4_step
from vlwip_jax.tasks import CostWeights, DriveTask, JumpTask, SwingUpTask

__all__ = [
    "DriveData", "ground_ode", "ground_force", "lift_ground_state",
    "reduce_ground_state", "drive_problem", "drive_data", "drive_initial_guess",
    "DRIVE_PROBLEMS",
]

# indices of the reduced state in the full state [q, qd] = [x z phi l theta, xd zd phid ld thetad]
_REDUCED = np.array([0, 3, 4, 5, 8, 9])


class DriveData(NamedTuple):
    """Problem data of T1 (a pytree; every leaf may carry a batch axis).

    Attributes:
      params: robot parameters.
      dt: interval length ``T / N`` [s].
      x_goal: goal wheel position [m].
      W: (2, 2) cost weight [1/(N m)^2, 1/N^2].
    """

    params: VLWIPParams
    dt: jax.Array
    x_goal: jax.Array
    W: jax.Array


def lift_ground_state(params: VLWIPParams, y: jax.Array) -> jax.Array:
    """Reduced ground state ``y`` (..., 6) -> full ``[q, qd]`` (..., 10)."""
    x, l, th, xd, ld, thd = (y[..., i] for i in range(6))
    R = params.R_w
    zero = jnp.zeros_like(x)
    return jnp.stack([x, zero + R, x / R, l, th, xd, zero, xd / R, ld, thd], axis=-1)


def reduce_ground_state(state: jax.Array) -> jax.Array:
    """Full ``[q, qd]`` (..., 10) -> reduced ``[x, l, theta, xd, ld, thetad]`` (..., 6)."""
    return state[..., _REDUCED]


def _ground(params, y, u):
    full = lift_ground_state(params, y)
    q, qd = _dyn.split_state(full)
    return _dyn.ground_dynamics(params, q, qd, u)


def ground_ode(params: VLWIPParams, y: jax.Array, u: jax.Array) -> jax.Array:
    """``dy/dt`` (6,) of the reduced ground state under ``u = [tau, f]``."""
    sol = _ground(params, y, u)
    return jnp.concatenate([y[3:], sol.qdd[jnp.array([0, 3, 4])]])


def ground_force(params: VLWIPParams, y: jax.Array, u: jax.Array) -> jax.Array:
    """Contact force ``[lambda_x, lambda_z]`` [N] of the ground on the wheel."""
    return _ground(params, y, u).lam


@jax.jit  # traced once and shared by every call site (trace time)
def _rk4(params, y, u, dt):
    return rk4_step(functools.partial(ground_ode, params), y, u, dt)


_ground_force = jax.jit(ground_force)


def _dynamics(y, u, k, d: DriveData):
    return _rk4(d.params, y, u, d.dt)


def _stage_cost(y, u, k, d: DriveData):
    return d.dt * u @ d.W @ u


def _terminal_cost(y, d: DriveData):
    return 0.0 * y[0]


def _state_limits(y, p: VLWIPParams):
    l, th = y[1], y[2]
    return jnp.stack([p.l_min - l, l - p.l_max, p.theta_min - th, th - p.theta_max])


def _friction_cone_rows(p: VLWIPParams, lam):
    """``lam_z >= 0`` and ``|lam_x| <= mu lam_z`` as ``<= 0`` rows, scaled by
    the weight so that their tolerance reads as a fraction of ``m_t g``."""
    lam_x, lam_z = lam[0], lam[1]
    scale = 1.0 / (p.m_t * p.g)
    return scale * jnp.stack([-lam_z, lam_x - p.mu * lam_z, -lam_x - p.mu * lam_z])


def _stage_ineq(y, u, k, d: DriveData):
    p = d.params
    # y_0 is the given start state: its limits are not decision variables.
    limits = jnp.where(k > 0, _state_limits(y, p), -1.0)
    return jnp.concatenate([limits, _friction_cone_rows(p, _ground_force(p, y, u))])


def _terminal_ineq(y, d: DriveData):
    return _state_limits(y, d.params)


def _terminal_eq(y, d: DriveData):
    return jnp.stack([y[0] - d.x_goal, y[2], y[3], y[4], y[5]])


def _control_bounds(k, d: DriveData):
    p = d.params
    hi = jnp.stack([jnp.asarray(p.tau_max, d.dt.dtype), jnp.asarray(p.f_max, d.dt.dtype)])
    return -hi, hi


DRIVE_PROBLEMS: dict[int, Problem] = {}


def drive_problem(intervals: int = DriveTask().intervals) -> Problem:
    """The T1 :class:`Problem` with ``N = intervals`` (cached per ``N``, so
    repeated calls return the same object and the solver compiles once)."""
    if intervals not in DRIVE_PROBLEMS:
        DRIVE_PROBLEMS[intervals] = Problem(
            dynamics=_dynamics, stage_cost=_stage_cost, terminal_cost=_terminal_cost,
            horizon=intervals, state_dim=6, control_dim=2,
            stage_ineq=_stage_ineq, terminal_ineq=_terminal_ineq,
            terminal_eq=_terminal_eq, control_bounds=_control_bounds)
    return DRIVE_PROBLEMS[intervals]


def drive_data(params: VLWIPParams | None = None, task: DriveTask = DriveTask(),
               weights: CostWeights = CostWeights()) -> DriveData:
    """``DriveData`` from the task definitions (float64 if x64 is enabled)."""
    params = default_params() if params is None else params
    dtype = jnp.result_type(float)
    params = jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype), params)
    return DriveData(params=params, dt=jnp.asarray(task.horizon / task.intervals, dtype),
                     x_goal=jnp.asarray(task.x_goal, dtype),
                     W=jnp.asarray(weights.matrix(), dtype))


def drive_initial_guess(params: VLWIPParams | None = None, task: DriveTask = DriveTask()):
    """``(y0 (6,), U (N, 2))``: the start state (upright at rest) and the
    initial controls ``u = [0, m_b g]`` held (the leg carries the body)."""
    params = default_params() if params is None else params
    dtype = jnp.result_type(float)
    y0 = jnp.asarray(reduce_ground_state(np.asarray(task.start_state(params))), dtype)
    u = jnp.array([0.0, float(params.m_b) * float(params.g)], dtype)
    return y0, jnp.tile(u, (task.intervals, 1))


# ---------------------------------------------------------------------------
# T3: jump over a gap (paper V-C)
# ---------------------------------------------------------------------------
#
# Full state s = [q, qd] = [x, z, phi, l, theta, xd, zd, phid, ld, thetad] (10,)
# in every phase. Knots/intervals (N = N_pre + N_flight + N_post, defaults
# 40 + 20 + 40):
#
#   k = 0 .. N_pre-1                 ground intervals (pre-takeoff), step dt_pre
#   k = N_pre .. N_pre+N_flight-1    flight intervals, step dt_flight
#   k = K_td = N_pre+N_flight .. N-1 ground intervals (post-touchdown), dt_post
#
# Knot N_pre is the takeoff state (on the ground, state continuous); knot K_td
# is the last flight knot (z = R_w), and the dynamics of interval K_td first
# apply the plastic impact, then the ground RK4 step.


__all__ += ["JumpData", "jump_problem", "jump_data", "jump_initial_guess",
            "jump_phase_labels", "jump_interval_dts", "jump_homotopy_start", "solve_jump",
            "JUMP_PROBLEMS", "JUMP_SOLVER_OPTIONS", "JUMP_CONTINUATION"]


class JumpData(NamedTuple):
    """Problem data of T3 (a pytree; every leaf may carry a batch axis).

    Attributes:
      params: robot parameters.
      durations: (3,) ``[T_pre, T_flight, T_post]`` [s]; each phase has a
        uniform step ``T_phase / N_phase`` (data: differentiable, vmappable).
      gap: (2,) ``[g-, g+]`` [m], wheel-centre x of the gap's edges.
      x_goal: goal wheel position [m].
      z_max: flight limit of the wheel centre's height [m].
      W: (2, 2) cost weight.
      td_speed_max: bound on the wheel's downward speed ``-zd`` at touchdown
        [m/s]; ``inf`` = off (the default).
    """

    params: VLWIPParams
    durations: jax.Array
    gap: jax.Array
    x_goal: jax.Array
    z_max: jax.Array
    W: jax.Array
    td_speed_max: jax.Array


@jax.jit
def _rk4_ground10(params, s, u, dt):
    return rk4_step(functools.partial(_dyn.ground_ode, params), s, u, dt)


@jax.jit
def _rk4_flight10(params, s, u, dt):
    return rk4_step(functools.partial(_dyn.flight_ode, params), s, u, dt)


_impact = jax.jit(_dyn.touchdown_impact)
_ground_force10 = jax.jit(lambda p, s, u: _dyn.ground_dynamics(p, s[:5], s[5:], u).lam)


def _phased_jump_fns(horizon: int, phase_of, dt_of, ground_step=None, flight_step=None,
                     ground_force=None, impact=None) -> Problem:
    """The jump's :class:`Problem` for any phase schedule.

    ``phase_of(k, d)`` is the phase of interval ``k`` (0 ground before the
    take-off, 1 flight, 2 ground after the touchdown) and ``dt_of(k, d)`` its
    step [s]. Every row is switched by the phases of interval ``k`` and of the
    one before it, so the same functions serve the fixed 40/20/40 split of the
    planner (:func:`jump_problem`) and the MPC's per-knot schedule
    (:func:`jump_schedule_problem`). The touchdown impact is applied at the
    start of the first post-touchdown interval that follows a flight interval
    (never at ``k = 0``: there the start state is the observed one).

    ``ground_step``, ``flight_step`` ``(params, s (10,), u (2,), dt) -> s+``
    , ``ground_force`` ``(params, s, u) -> lambda (2,)`` and ``impact``
    ``(params, s) -> (s+, P)`` default to RK4 on the KKT model and its
    impact (:mod:`vlwip_jax.dynamics`); the MPC passes the same model in
    closed form (:mod:`vlwip_jax.ocp.realtime`).
    """
    impact = _impact if impact is None else impact
    ground_step = _rk4_ground10 if ground_step is None else ground_step
    flight_step = _rk4_flight10 if flight_step is None else flight_step
    ground_force = _ground_force10 if ground_force is None else ground_force

    def _phases(k, d):
        now = phase_of(k, d)
        before = jnp.where(k >= 1, phase_of(jnp.maximum(k - 1, 0), d), -1)
        return now, before

    def dynamics(s, u, k, d):
        # lax.cond, not jnp.where: in the solver's sequential rollouts ``k`` is
        # a scalar and only the interval's own mode is evaluated (3x faster);
        # under vmap (linearisation) it becomes a select, as jnp.where would.
        p, dt = d.params, dt_of(k, d)
        now, before = _phases(k, d)
        touchdown = (now == 2) & (before == 1)

        def ground(s):
            s_in = lax.cond(touchdown, lambda s: impact(p, s)[0], lambda s: s, s)
            return ground_step(p, s_in, u, dt)

        return lax.cond(now == 1, lambda s: flight_step(p, s, u, dt), ground, s)

    def stage_cost(s, u, k, d):
        return dt_of(k, d) * u @ d.W @ u

    def terminal_cost(s, d):
        return 0.0 * s[0]

    def limits(s, p):
        l, th = s[3], s[4]
        return jnp.stack([p.l_min - l, l - p.l_max, p.theta_min - th, th - p.theta_max])

    def stage_ineq(s, u, k, d):
        p = d.params
        x, z = s[0], s[1]
        off = -1.0
        now, before = _phases(k, d)
        touchdown = (now == 2) & (before == 1)
        pre = before == 0                       # knots that end a pre-take-off interval
        post = now == 2
        mid = (now == 1) & (before == 1)        # knots strictly inside the flight
        ground = now != 1
        rows_x = jnp.stack([jnp.where(pre, x - d.gap[0], off),
                            jnp.where(post, d.gap[1] - x, off)])
        rows_z = jnp.stack([jnp.where(mid, p.R_w - z, off),
                            jnp.where(mid | touchdown, z - d.z_max, off)])
        rows_lim = jnp.where(k >= 1, limits(s, p), off)
        s_post, P = impact(p, s)
        s_in = jnp.where(touchdown, s_post, s)
        rows_f = jnp.where(ground, _friction_cone_rows(p, ground_force(p, s_in, u)), off)
        # The touchdown impulse in the cone too, per kg: a velocity change [m/s].
        rows_p = jnp.where(touchdown, p.g * _friction_cone_rows(p, P), off)
        bound = jnp.where(jnp.isfinite(d.td_speed_max), d.td_speed_max, 0.0)
        row_v = jnp.where(touchdown & jnp.isfinite(d.td_speed_max), -s[6] - bound, off)
        return jnp.concatenate([rows_x, rows_z, rows_lim, rows_f, rows_p, row_v[None]])

    def stage_eq(s, u, k, d):
        now, before = _phases(k, d)
        return jnp.where((now == 2) & (before == 1), s[1] - d.params.R_w, 0.0)[None]

    def terminal_ineq(s, d):
        return jnp.concatenate([limits(s, d.params), (d.gap[1] - s[0])[None]])

    def terminal_eq(s, d):
        return jnp.stack([s[0] - d.x_goal, s[4], s[5], s[8], s[9]])

    def control_bounds(k, d):
        p = d.params
        dtype = d.W.dtype
        hi = jnp.stack([jnp.asarray(p.tau_max, dtype), jnp.asarray(p.f_max, dtype)])
        return -hi, hi

    return Problem(dynamics=dynamics, stage_cost=stage_cost, terminal_cost=terminal_cost,
                   horizon=horizon, state_dim=10, control_dim=2,
                   stage_ineq=stage_ineq, stage_eq=stage_eq, terminal_ineq=terminal_ineq,
                   terminal_eq=terminal_eq, control_bounds=control_bounds)


def _jump_fns(n_pre: int, n_flight: int, n_post: int) -> Problem:
    k_to, k_td = n_pre, n_pre + n_flight
    counts = (n_pre, n_flight, n_post)

    def phase_of(k, d: JumpData):
        return jnp.where(k < k_to, 0, jnp.where(k < k_td, 1, 2))

    def dt_of(k, d: JumpData):
        dts = d.durations / jnp.asarray(counts, d.durations.dtype)
        return dts[phase_of(k, d)]

    return _phased_jump_fns(n_pre + n_flight + n_post, phase_of, dt_of)


JUMP_PROBLEMS: dict[tuple[int, int, int], Problem] = {}


def _jump_intervals(task: JumpTask) -> tuple[int, int, int]:
    return (task.intervals_pre, task.intervals_flight, task.intervals_post)


def jump_problem(intervals: tuple[int, int, int] = _jump_intervals(JumpTask())) -> Problem:
    """The T3 :class:`Problem` for ``(N_pre, N_flight, N_post)`` intervals
    (cached per triple: one object, one compilation).

    State ``[q, qd]`` (10,), controls ``[tau, f]``. Constraints (rows fixed,
    switched per knot with ``jnp.where`` on ``k``):

    * box ``|tau| <= tau_max``, ``|f| <= f_max``;
    * pre-takeoff knots ``1..N_pre``: ``x <= g-``; post-touchdown knots
      ``K_td..N``: ``x >= g+``;
    * flight knots strictly inside the phase: ``R_w <= z <= z_max``; last
      flight knot ``K_td``: ``z = R_w`` (equality), ``z <= z_max``;
    * every knot ``k >= 1``: ``l_min <= l <= l_max``, ``theta_min <= theta <= theta_max``;
    * ground intervals: ``lambda_z >= 0``, ``|lambda_x| <= mu lambda_z`` at
      ``(s_k, u_k)`` (after the impact at ``K_td``), scaled by ``1/(m_t g)``;
      flight intervals have no contact force by construction (flight dynamics);
    * touchdown impulse inside the cone: ``P_z >= 0``, ``|P_x| <= mu P_z``
      (scaled by ``1/m_t``), and optionally ``-zd <= td_speed_max``;
    * terminal: ``x = x_goal``, ``theta = 0``, ``xd = ld = thetad = 0`` (``zd = 0``
      and ``phid = xd / R_w`` hold on the ground by the dynamics).

    On the ground the hard constraints ``z = R_w``, ``zd = 0``, ``xd = R_w phid``
    are invariants of the KKT dynamics (exact under RK4), so they need no rows.
    """
    intervals = tuple(int(n) for n in intervals)
    if intervals not in JUMP_PROBLEMS:
        JUMP_PROBLEMS[intervals] = _jump_fns(*intervals)
    return JUMP_PROBLEMS[intervals]


class JumpScheduleData(NamedTuple):
    """Problem data of the jump with a per-interval phase schedule (the MPC's
    receding T3, :func:`jump_schedule_problem`; a pytree, vmappable).

    Attributes:
      params: robot parameters.
      phase: (N,) int32, the phase of every interval: 0 ground before the
        take-off, 1 flight, 2 ground after the touchdown (non-decreasing).
      dt: (N,) step of every interval [s].
      gap, x_goal, z_max, W, td_speed_max: as :class:`JumpData`.
    """

    params: VLWIPParams
    phase: jax.Array
    dt: jax.Array
    gap: jax.Array
    x_goal: jax.Array
    z_max: jax.Array
    W: jax.Array
    td_speed_max: jax.Array


JUMP_SCHEDULE_PROBLEMS: dict[int, Problem] = {}


def jump_schedule_problem(intervals: int) -> Problem:
    """T3 with ``intervals`` knots whose phases and steps are data
    (:class:`JumpScheduleData`), cached per ``intervals``.

    The rows are those of :func:`jump_problem` (one builder,
    :func:`_phased_jump_fns`); only where the phases change is data. This is
    what keeps the MPC's number of knots constant while its phase limits
    shift (paper Sec. III-B): a new schedule is new data, not a new compile.
    """
    if not (isinstance(intervals, int) and intervals >= 1):
        raise ValueError(f"intervals must be an int >= 1, got {intervals!r}")
    if intervals not in JUMP_SCHEDULE_PROBLEMS:
        JUMP_SCHEDULE_PROBLEMS[intervals] = _phased_jump_fns(
            intervals, lambda k, d: d.phase[k], lambda k, d: d.dt[k])
    return JUMP_SCHEDULE_PROBLEMS[intervals]


def jump_schedule_data(data: JumpData, phase: jax.Array, dt: jax.Array) -> JumpScheduleData:
    """:class:`JumpScheduleData` with the robot, gap, goal and weights of
    ``data`` and the schedule ``phase`` (N,), ``dt`` (N,) [s]."""
    return JumpScheduleData(params=data.params, phase=jnp.asarray(phase, jnp.int32),
                            dt=jnp.asarray(dt, data.W.dtype), gap=data.gap,
                            x_goal=data.x_goal, z_max=data.z_max, W=data.W,
                            td_speed_max=data.td_speed_max)


def jump_data(params: VLWIPParams | None = None, task: JumpTask = JumpTask(),
              weights: CostWeights = CostWeights(), horizon: float | None = None,
              durations=None, touchdown_speed_bound: float | None = None) -> JumpData:
    """``JumpData`` from the task definitions.

    ``durations`` (3,) overrides the phase durations; otherwise ``T`` (=
    ``horizon`` or ``task.horizon``) is split in proportion to the interval
    counts (one common step, 2.3 s / 100 = 23 ms by default).
    ``touchdown_speed_bound`` (or ``task.touchdown_speed_bound``) enables the
    touchdown-speed row; ``None`` in both: off.
    """
    params = default_params() if params is None else params
    dtype = jnp.result_type(float)
    params = jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype), params)
    n = np.asarray(_jump_intervals(task), float)
    if durations is None:
        T = task.horizon if horizon is None else horizon
        durations = T * n / n.sum()
    bound = touchdown_speed_bound if touchdown_speed_bound is not None \
        else task.touchdown_speed_bound
    bound = np.inf if bound is None else bound
    return JumpData(params=params, durations=jnp.asarray(durations, dtype),
                    gap=jnp.asarray([task.gap_start, task.gap_end], dtype),
                    x_goal=jnp.asarray(task.x_goal, dtype),
                    z_max=jnp.asarray(task.z_max, dtype),
                    W=jnp.asarray(weights.matrix(), dtype),
                    td_speed_max=jnp.asarray(bound, dtype))


def jump_homotopy_start(data: JumpData, flight_start: float = 0.05) -> JumpData:
    """The easy end of the jump's homotopy (:mod:`vlwip_jax.ocp.continuation`):
    the same total time ``T``, a flight of ``flight_start`` [s] (or the
    target's, if shorter; the difference goes to the ground phases in
    proportion to their durations) and a gap of zero width at ``g-``. From
    standing still that is a 2-3 cm hop, which the solver finds from the
    naive guess; the walk to ``data`` then stretches flight and gap together.
    """
    dur = data.durations
    t_fl = jnp.minimum(jnp.asarray(flight_start, dur.dtype), dur[..., 1])
    extra = dur[..., 1] - t_fl
    share = dur[..., 0] / (dur[..., 0] + dur[..., 2])
    dur0 = jnp.stack([dur[..., 0] + share * extra, t_fl,
                      dur[..., 2] + (1.0 - share) * extra], axis=-1)
    gap0 = jnp.stack([data.gap[..., 0], data.gap[..., 0]], axis=-1)
    return data._replace(durations=dur0, gap=gap0)


# Per solve of the walk: a stage that converges takes 50-80 iLQR iterations;
# one that will not should fail fast (the walk then halves its step).
JUMP_SOLVER_OPTIONS = SolverOptions(constraint_tol=1e-5, max_outer_iterations=20,
                                    max_total_iterations=400)
JUMP_CONTINUATION = ContinuationOptions(initial_step=0.075, max_step=0.1, grow=1.25)


def solve_jump(data: JumpData, task: JumpTask = JumpTask(),
               options: SolverOptions = JUMP_SOLVER_OPTIONS,
               continuation: ContinuationOptions = JUMP_CONTINUATION,
               warm: tuple[JumpData, jax.Array] | None = None) -> ContinuationSolution:
    """Solve T3 on ``data``.

    By default from the naive guess (``u = [0, m_b g]`` held, standing still)
    by continuation from :func:`jump_homotopy_start` to ``data``
    (:func:`vlwip_jax.ocp.continuation.solve_continuation`). ``warm =
    (data_prev, U_prev)``, a converged neighbour (e.g. the previous step of a
    timing optimisation), walks from it instead. jit/vmap-able over
    ``data`` (e.g. over gap positions); both variants share one compilation.
    """
    p = data.params
    s0 = _start_state10(p)
    if warm is None:
        u = jnp.stack([jnp.zeros_like(p.m_b), p.m_b * p.g])
        U = jnp.broadcast_to(u, (sum(_jump_intervals(task)), 2))
        start = jump_homotopy_start(data)
    else:
        start, U = warm
    return solve_continuation(jump_problem(_jump_intervals(task)), s0, U, start, data,
                              options=options, continuation=continuation)


def _start_state10(p: VLWIPParams) -> jax.Array:
    """Upright at rest at ``x = 0`` (10,), traced from the parameters."""
    z = jnp.zeros_like(p.R_w)
    return jnp.stack([z, p.R_w, z, p.l_nominal, z, z, z, z, z, z])


def jump_phase_labels(task: JumpTask = JumpTask()) -> np.ndarray:
    """Phase of every interval, (N,) int: 0 pre-takeoff, 1 flight, 2 post-touchdown."""
    n_pre, n_fl, n_post = _jump_intervals(task)
    return np.repeat([0, 1, 2], [n_pre, n_fl, n_post])


def jump_interval_dts(data: JumpData, task: JumpTask = JumpTask()) -> jax.Array:
    """Step of every interval, (N,) [s] (works on batched ``data`` too)."""
    n = _jump_intervals(task)
    dts = data.durations / jnp.asarray(n, data.durations.dtype)
    return jnp.repeat(dts, np.asarray(n), axis=-1, total_repeat_length=sum(n))


def jump_initial_guess(params: VLWIPParams | None = None, task: JumpTask = JumpTask(),
                       data: JumpData | None = None, states: bool = False):
    """``(s0 (10,), U (N, 2))`` -- the start state (upright at rest) and the
    naive controls ``u = [0, m_b g]`` held; with ``states=True`` also a crude
    state guess ``X (N+1, 10)`` for the solver's infeasible start, built from
    the task numbers only: upright, ``l`` nominal, the wheel on the ground
    accelerating (cubic in time) from rest to takeoff just before ``g-``, a
    rigid ballistic arc over the gap in the flight time (landing just past
    ``g+``), a cubic deceleration to rest at ``x_goal``; phi rolling on the
    ground, velocities consistent with the positions."""
    params = default_params() if params is None else params
    data = jump_data(params, task) if data is None else data
    dtype = jnp.result_type(float)
    s0 = jnp.asarray(task.start_state(params), dtype)
    u = jnp.array([0.0, float(params.m_b) * float(params.g)], dtype)
    N = sum(_jump_intervals(task))
    U = jnp.tile(u, (N, 1))
    if not states:
        return s0, U
    n_pre, n_fl, n_post = _jump_intervals(task)
    dts = np.asarray(jump_interval_dts(data, task))
    t = np.concatenate([[0.0], np.cumsum(dts)])
    t1, t2, T = t[n_pre], t[n_pre + n_fl], t[-1]
    R, g = float(params.R_w), float(params.g)
    gm, gp, xg = float(data.gap[0]), float(data.gap[1]), float(data.x_goal)
    margin = 0.05 * (gp - gm)
    x1, x2 = gm - margin, gp + margin  # takeoff / touchdown wheel positions
    V = (x2 - x1) / (t2 - t1)  # horizontal speed of the ballistic flight
    vz = 0.5 * g * (t2 - t1)  # vertical take-off speed of the ballistic arc

    def hermite(tt, p0, v0, p1, v1, h):  # cubic Hermite on [0, h]
        s = tt / h
        h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
        return h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1

    N1 = N + 1
    X = np.zeros((N1, 10))
    pre, fl, post = t <= t1, (t > t1) & (t <= t2), t > t2
    X[pre, 0] = hermite(t[pre], 0.0, 0.0, x1, V, t1)
    tf = t[fl] - t1
    X[fl, 0] = x1 + V * tf
    X[fl, 1] = R + vz * tf - 0.5 * g * tf**2
    X[~fl, 1] = R
    X[post, 0] = hermite(t[post] - t2, x2, V, xg, 0.0, T - t2)
    X[:, 2] = X[:, 0] / R
    X[:, 3] = float(params.l_nominal)
    vel = np.gradient(X[:, :5], t, axis=0)
    X[:, 5:] = vel
    X[fl, 6] = vz - g * tf
    X[~fl, 6] = 0.0
    X[fl, 7] = V / R
    X[fl, 5] = V
    X[-1, 5:] = 0.0
    return s0, U, jnp.asarray(X, dtype)


# ---------------------------------------------------------------------------
# T2: swing-up from lying behind the wheel while driving (paper V-A)
# ---------------------------------------------------------------------------


__all__ += ["SwingUpData", "swingup_problem", "swingup_data", "swingup_initial_guess",
            "swingup_liftoff_acceleration",
            "swingup_ode", "swingup_ground_force", "SWINGUP_PROBLEMS"]


class SwingUpData(NamedTuple):
    """Problem data of T2 (a pytree).

    Attributes:
      params: robot parameters.
      dt: interval length ``T / N`` [s].
      W: (2, 2) cost weight on ``[tau, f]``.
      support_max: upper box limit of the support force ``s`` [N].
      support_weight: tiny regularising weight on ``(s / (m_t g))^2`` (keeps
        the iLQR's ``Q_uu`` positive definite; the support does no work).
    """

    params: VLWIPParams
    dt: jax.Array
    W: jax.Array
    support_max: jax.Array
    support_weight: jax.Array


def _support_gen_force(p, y, s):
    """Generalised force of a vertical force ``s`` on the body point
    (``J_b^T [0, s]``, ``J_b = d z_b / d q``) in full coordinates (5,)."""
    l, th = y[1], y[2]
    zero = 0.0 * l
    return s * jnp.stack([zero, 1.0 + zero, zero, jnp.cos(th), -l * jnp.sin(th)])


def _swing_kkt(p, y, v):
    q, qd = _dyn.split_state(lift_ground_state(p, y))
    return _dyn.ground_dynamics(p, q, qd, v[:2], _support_gen_force(p, y, v[2]))


def swingup_ode(params: VLWIPParams, y: jax.Array, v: jax.Array) -> jax.Array:
    """``dy/dt`` (6,) of the reduced ground state under ``v = [tau, f, s]``
    (``s``: support force on the body, see :func:`swingup_problem`)."""
    qdd, _ = _swing_kkt(params, y, v)
    return jnp.concatenate([y[3:], qdd[jnp.array([0, 3, 4])]])


@jax.jit
def _swing_rk4(params, y, v, dt):
    return rk4_step(functools.partial(swingup_ode, params), y, v, dt)


def swingup_ground_force(params: VLWIPParams, y: jax.Array, v: jax.Array) -> jax.Array:
    """Ground force on the wheel ``[lambda_x, lambda_z]`` [N] in T2, with the
    support force ``v[2]`` acting on the body."""
    return _swing_kkt(params, y, v).lam


_swing_force = jax.jit(swingup_ground_force)


def _swing_dynamics(y, v, k, d: SwingUpData):
    return _swing_rk4(d.params, y, v, d.dt)


def _swing_stage_cost(y, v, k, d: SwingUpData):
    p = d.params
    s = v[2] / (p.m_t * p.g)
    return d.dt * (v[:2] @ d.W @ v[:2] + d.support_weight * s * s)


def _swing_stage_ineq(y, v, k, d: SwingUpData):
    p = d.params
    limits = jnp.where(k > 0, _state_limits(y, p), -1.0)
    contact = _friction_cone_rows(p, _swing_force(p, y, v))
    # complementarity: the support pushes only while the body lies on it
    comp = v[2] * (y[2] - p.theta_min) / (p.m_t * p.g)
    return jnp.concatenate([limits, contact, comp[None]])


def _swing_terminal_eq(y, d):
    return jnp.stack([y[2], y[3], y[4], y[5]])


def _swing_control_bounds(k, d: SwingUpData):
    p = d.params
    dtype = d.dt.dtype
    hi = jnp.stack([jnp.asarray(p.tau_max, dtype), jnp.asarray(p.f_max, dtype),
                    jnp.asarray(d.support_max, dtype)])
    lo = jnp.stack([-hi[0], -hi[1], jnp.zeros((), dtype)])
    return lo, hi


SWINGUP_PROBLEMS: dict[int, Problem] = {}


def swingup_problem(intervals: int = SwingUpTask().intervals) -> Problem:
    """The T2 :class:`Problem` (reduced ground state as T1, cached per ``N``).

    Goal ``theta = 0``, ``xd = ld = thetad = 0`` at ``T`` (``x`` free); the T1
    limits (``theta >= -pi/2`` on every knot ``k >= 1`` and ``y_N``) and
    contact rows otherwise.

    The pitch bound at the start. The start lies exactly on ``theta_min =
    -pi/2``, where the body rests on its second set of wheels, which the
    template model lacks (an explicit RK4 step would let gravity pull
    ``theta`` below ``-pi/2`` in the first step whatever the bounded
    controls). We model **the support force the bound stands for**: a third
    control ``s >= 0`` [N], a vertical, frictionless force on the body point
    (generalised force ``J_b^T [0, s]``, ``J_b = d z_b / dq``; at ``theta = -pi/2``
    it is a pure pitch torque ``l s``), entering the KKT dynamics, with the
    complementarity row ``s_k (theta_k - theta_min) <= 0`` (scaled by
    ``1/(m_t g)``; with ``s >= 0`` and ``theta >= theta_min`` it means ``s = 0``
    unless the body lies on its wheels at the interval's start). Controls are
    ``[tau, f, s]``; the cost is the T1 cost on ``[tau, f]`` plus
    ``support_weight dt (s / (m_t g))^2`` (1e-6 by default, regularisation only).
    """
    if intervals not in SWINGUP_PROBLEMS:
        SWINGUP_PROBLEMS[intervals] = Problem(
            dynamics=_swing_dynamics, stage_cost=_swing_stage_cost,
            terminal_cost=_terminal_cost, horizon=intervals, state_dim=6, control_dim=3,
            stage_ineq=_swing_stage_ineq, terminal_ineq=_terminal_ineq,
            terminal_eq=_swing_terminal_eq, control_bounds=_swing_control_bounds)
    return SWINGUP_PROBLEMS[intervals]


def swingup_liftoff_acceleration(params: VLWIPParams | None = None,
                                  task: SwingUpTask = SwingUpTask(), samples: int = 11) -> float:
    """The largest pitch acceleration ``thetadd`` [rad/s^2] the controls can
    give the body lying on its support (``theta = theta0``, ``thetad = 0``,
    support force off), over ``l`` in ``[l_min, l_max]`` (``samples`` values)
    and the control box (``thetadd`` is affine in ``u``: its corners suffice).

    ``<= 0`` means the body can never lift off: with the leg horizontal the
    wheel's horizontal acceleration acts along the leg (no pitch torque), so
    only the motor torque lifts it, against gravity's ``m_b g l``. With the
    project's numbers ``m_b g l_min = 12.3 N m > tau_max = 10 N m``: T2 as
    specified is infeasible, whatever the planner.
    """
    params = default_params() if params is None else params
    y = np.asarray(reduce_ground_state(np.asarray(task.start_state(params))), float)
    corners = [(t, f) for t in (-params.tau_max, params.tau_max)
               for f in (-params.f_max, params.f_max)]
    best = -np.inf
    for l in np.linspace(params.l_min, params.l_max, samples):
        yl = jnp.asarray(y).at[1].set(l).at[5].set(0.0)
        for t, f in corners:
            acc = swingup_ode(params, yl, jnp.array([t, f, 0.0]))[5]
            best = max(best, float(acc))
    return best


def swingup_data(params: VLWIPParams | None = None, task: SwingUpTask = SwingUpTask(),
                 weights: CostWeights = CostWeights(), support_weight: float = 1e-6
                 ) -> SwingUpData:
    """``SwingUpData`` from the task definitions (support box ``[0, 3 m_t g]``)."""
    params = default_params() if params is None else params
    dtype = jnp.result_type(float)
    params = jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype), params)
    return SwingUpData(params=params, dt=jnp.asarray(task.horizon / task.intervals, dtype),
                       W=jnp.asarray(weights.matrix(), dtype),
                       support_max=jnp.asarray(3.0 * params.m_t * params.g, dtype),
                       support_weight=jnp.asarray(support_weight, dtype))


def swingup_initial_guess(params: VLWIPParams | None = None, task: SwingUpTask = SwingUpTask()):
    """``(y0 (6,), V (N, 3))``: the lying, driving start and ``[tau, f, s] =
    [0, m_b g, 0]`` held (no support force in the guess)."""
    params = default_params() if params is None else params
    dtype = jnp.result_type(float)
    y0 = jnp.asarray(reduce_ground_state(np.asarray(task.start_state(params))), dtype)
    u = jnp.array([0.0, float(params.m_b) * float(params.g), 0.0], dtype)
    return y0, jnp.tile(u, (task.intervals, 1))
