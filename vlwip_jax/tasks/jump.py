"""T3 (paper V-C): jump over a gap, three phases with a mode schedule.

Full state ``s = [q, qd]`` (10,) in every phase. Knots/intervals (``N =
N_pre + N_flight + N_post``, default 40 + 20 + 40): intervals ``0 ..
N_pre-1`` on the ground before the take-off, ``N_pre .. K_td-1`` in flight
(``K_td = N_pre + N_flight``), ``K_td .. N-1`` on the ground after the
touchdown. Knot ``N_pre`` is the take-off state (on the ground, state
continuous); knot ``K_td`` is the last flight knot (``z = R_w``), and the
dynamics of interval ``K_td`` apply the plastic impact, then the ground step.
The phase durations are data (:class:`JumpData`), so the timing can be
optimised by gradient (:mod:`vlwip_jax.tasks.jump_timing`); the MPC's receding
variant has a per-interval schedule (:func:`jump_schedule_problem`).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from vlwip_jax.model import dynamics as _dyn
from vlwip_jax.model import reduced
from vlwip_jax.model import terrain as _terrain
from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import S, upright_at_rest
from vlwip_jax.ocp.augmented_lagrangian import constraint_values
from vlwip_jax.ocp.continuation import (ContinuationOptions, ContinuationSolution,
                                        solve_continuation)
from vlwip_jax.ocp.integrators import rk4, rk4_scan
from vlwip_jax.ocp.problem import Problem, Solution, SolverOptions
from vlwip_jax.ocp.shooting import ShootingOptions, solve_shooting
from vlwip_jax.tasks.common import (CostWeights, as_data_params, control_box, friction_cone_rows,
                                    hold_control, state_limit_rows)
from vlwip_jax.tasks.drive import zero_terminal_cost

__all__ = ["JumpTask", "JumpData", "JumpScheduleData", "jump_problem", "jump_schedule_problem",
           "fast_jump_schedule_problem", "jump_schedule_data", "jump_data",
           "jump_initial_guess", "jump_phase_labels", "jump_interval_dts",
           "jump_homotopy_start", "solve_jump", "solve_jump_default", "JumpSolve", "JUMP_SOLVER_OPTIONS", "JUMP_CONTINUATION",
           "solve_jump_shooting", "solve_jump_shooting_shape", "JUMP_SHOOTING_OPTIONS"]


@dataclasses.dataclass(frozen=True)
class JumpTask:
    """T3 (paper V-C): jump over the gap ``[gap_start, gap_end]`` (wheel-centre x).

    Phases with uniform steps: pre-takeoff (``x <= gap_start``, ground), flight
    (``lambda = 0``, ``R_w <= z <= z_max``), post-touchdown (``x >= gap_end``,
    ground). ``horizon`` is the paper's optimum for its robot; the timing
    optimisation searches ``horizon_bounds``."""

    gap_start: float = 1.0  # m
    gap_end: float = 1.5  # m
    x_goal: float = 2.5  # m
    z_max: float = 1.0  # m
    intervals_pre: int = 40
    intervals_flight: int = 20
    intervals_post: int = 40
    horizon: float = 2.3  # s
    horizon_bounds: tuple[float, float] = (0.3, 5.0)  # s
    touchdown_speed_bound: float | None = None  # m/s, off by default
    pit_depth: float = 1.0  # m, for the simulated pit

    def start_state(self, params: VLWIPParams) -> np.ndarray:
        return upright_at_rest(params)

    def terrain(self) -> _terrain.Pit:
        """The gap as the physics simulators' pit: no ground between the edges."""
        return _terrain.pit(self.gap_start, self.gap_end, self.pit_depth)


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


# the KKT model (the planner's); jitted once, shared by every call site. The
# RK4 stages in a scan: one copy of each ODE in a solver's compiled program
# (the planners trace the step 5-7 times; compiling the multiple-shooting solve
# took 32 s before, 14 s after on the loaded 2-core machine; the same iterates).
_rk4_ground10 = jax.jit(rk4_scan(_dyn.ground_ode))
_rk4_flight10 = jax.jit(rk4_scan(_dyn.flight_ode))
_impact = jax.jit(_dyn.touchdown_impact)
_ground_force10 = jax.jit(lambda p, s, u: _dyn.ground_dynamics(p, *_dyn.split_state(s), u).lam)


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
    impact (:mod:`vlwip_jax.model.dynamics`); the MPC passes the same model in
    closed form (:mod:`vlwip_jax.model.reduced`).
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

    def limits(s, p):
        return state_limit_rows(p, s[S.l], s[S.theta])

    def stage_ineq(s, u, k, d):
        p = d.params
        x, z = s[S.x], s[S.z]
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
        rows_f = jnp.where(ground, friction_cone_rows(p, ground_force(p, s_in, u)), off)
        # The touchdown impulse in the cone too, per kg: a velocity change [m/s].
        rows_p = jnp.where(touchdown, p.g * friction_cone_rows(p, P), off)
        bound = jnp.where(jnp.isfinite(d.td_speed_max), d.td_speed_max, 0.0)
        row_v = jnp.where(touchdown & jnp.isfinite(d.td_speed_max), -s[S.zd] - bound, off)
        return jnp.concatenate([rows_x, rows_z, rows_lim, rows_f, rows_p, row_v[None]])

    def stage_eq(s, u, k, d):
        now, before = _phases(k, d)
        return jnp.where((now == 2) & (before == 1), s[S.z] - d.params.R_w, 0.0)[None]

    def terminal_ineq(s, d):
        return jnp.concatenate([limits(s, d.params), (d.gap[1] - s[S.x])[None]])

    def terminal_eq(s, d):
        return jnp.stack([s[S.x] - d.x_goal, s[S.theta], s[S.xd], s[S.ld], s[S.thetad]])

    def control_bounds(k, d):
        return control_box(d.params, d.W.dtype)

    return Problem(dynamics=dynamics, stage_cost=stage_cost, terminal_cost=zero_terminal_cost,
                   horizon=horizon, state_dim=len(S), control_dim=2,
                   stage_ineq=stage_ineq, stage_eq=stage_eq, terminal_ineq=terminal_ineq,
                   terminal_eq=terminal_eq, control_bounds=control_bounds)


# The same model in closed form (model.reduced; equal to the KKT solve to
# rounding), RK4 stages in a scan: the planner's alternative with a third less
# to compile and a 3x faster solve (docs/planning.md, "Compile time").
_CLOSED_FORM_SCAN = dict(ground_step=jax.jit(rk4_scan(reduced.ground_ode_full)),
                         flight_step=jax.jit(rk4_scan(reduced.flight_ode_full)),
                         ground_force=reduced.ground_force_full,
                         impact=reduced.touchdown_impact)


@functools.cache  # one Problem object per split and model: one compilation
def _jump_fns(n_pre: int, n_flight: int, n_post: int, closed_form: bool = False) -> Problem:
    k_to, k_td = n_pre, n_pre + n_flight
    counts = (n_pre, n_flight, n_post)

    def phase_of(k, d: JumpData):
        return jnp.where(k < k_to, 0, jnp.where(k < k_td, 1, 2))

    def dt_of(k, d: JumpData):
        dts = d.durations / jnp.asarray(counts, d.durations.dtype)
        return dts[phase_of(k, d)]

    return _phased_jump_fns(n_pre + n_flight + n_post, phase_of, dt_of,
                            **(_CLOSED_FORM_SCAN if closed_form else {}))


def _jump_intervals(task: JumpTask) -> tuple[int, int, int]:
    return (task.intervals_pre, task.intervals_flight, task.intervals_post)


def jump_problem(intervals: tuple[int, int, int] = _jump_intervals(JumpTask()),
                 closed_form: bool = False) -> Problem:
    """The T3 :class:`Problem` for ``(N_pre, N_flight, N_post)`` intervals
    (cached per triple and model: one object, one compilation).

    ``closed_form``: the ground and flight dynamics, the ground force and the
    impact of :mod:`vlwip_jax.model.reduced` (the same physics to rounding,
    RK4 stages in a scan) instead of the KKT solves of
    :mod:`vlwip_jax.model.dynamics`: the same rows, less to compile, faster.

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
    return _jump_fns(*(int(n) for n in intervals), closed_form=bool(closed_form))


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


def jump_schedule_problem(intervals: int) -> Problem:
    """T3 with ``intervals`` knots whose phases and steps are data
    (:class:`JumpScheduleData`), cached per ``intervals``.

    The rows are those of :func:`jump_problem` (one builder,
    :func:`_phased_jump_fns`); only where the phases change is data. This is
    what keeps the MPC's number of knots constant while its phase limits
    shift (paper Sec. III-B): a new schedule is new data, not a new compile.
    """
    return _schedule_problem(_check_intervals(intervals), False)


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
    params = as_data_params(params)
    dtype = jnp.result_type(float)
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


# A stage of the walk that converges takes 50-80 iLQR iterations; one that
# will not should fail fast (the walk then halves its step).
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
        U = jnp.broadcast_to(hold_control(p), (sum(_jump_intervals(task)), 2))
        start = jump_homotopy_start(data)
    else:
        start, U = warm
    return solve_continuation(jump_problem(_jump_intervals(task)), s0, U, start, data,
                              options=options, continuation=continuation)


# Multiple shooting from the naive knots: one solve. The loose inner
# tolerances while the rows are violated cut the iterations by a fifth (89 ->
# 64 on T3) and converged on all 22 variants measured (docs/planning.md).
JUMP_SHOOTING_OPTIONS = ShootingOptions(solver=SolverOptions(
    constraint_tol=1e-5, max_outer_iterations=30, max_total_iterations=1000,
    intermediate_cost_tol=1e-5, intermediate_step_tol=1e-3))


def solve_jump_shooting(data: JumpData, task: JumpTask = JumpTask(),
                        options: ShootingOptions = JUMP_SHOOTING_OPTIONS,
                        guess: str = "naive", warm: Solution | None = None,
                        closed_form: bool = False) -> Solution:
    """Solve T3 on ``data`` in one multiple-shooting AL-iLQR solve
    (:func:`vlwip_jax.ocp.shooting.solve_shooting`), no continuation.

    ``guess``: ``"naive"`` -- the start state at every knot, ``u = [0, m_b
    g]`` held (IPOPT's naive guess in ``benchmarks/plan.py``); ``"ballistic"``
    -- the knots of :func:`jump_initial_guess` ``(states=True)`` with the same
    controls (built with NumPy: not traceable). ``warm``: a converged
    solution of a neighbouring problem (e.g. the previous step of a timing
    optimisation): its states, controls, multipliers and penalties start the
    solve instead (``guess`` is then ignored). The multipliers and penalties
    are always passed (zeros and ``penalty_init`` when cold), so cold and
    warm calls share one compilation of the solver; the naive and warm
    variants trace (``jit`` over ``data``). ``closed_form``: the problem of
    :func:`jump_problem` ``(closed_form=True)``.
    """
    args, kwargs = _shooting_arguments(data, task, options, guess, warm, closed_form)
    return solve_shooting(*args, **kwargs)


def solve_jump_shooting_shape(data: JumpData, task: JumpTask = JumpTask(),
                              options: ShootingOptions = JUMP_SHOOTING_OPTIONS,
                              guess: str = "naive", warm: Solution | None = None,
                              closed_form: bool = False) -> Solution:
    """The :class:`~vlwip_jax.ocp.Solution` of :func:`solve_jump_shooting`
    (same arguments) as ``jax.ShapeDtypeStruct`` leaves, without solving: so
    that a program taking the solution can be compiled while the solve
    compiles. It traces the solve, and the solve that follows reuses that."""
    args, kwargs = _shooting_arguments(data, task, options, guess, warm, closed_form)
    return solve_shooting.eval_shape(*args, **kwargs)


def _shooting_arguments(data, task, options, guess, warm, closed_form):
    if guess not in ("naive", "ballistic"):
        raise ValueError(f"guess must be 'naive' or 'ballistic', got {guess!r}")
    p = data.params
    s0 = _start_state10(p)
    N = sum(_jump_intervals(task))
    problem = jump_problem(_jump_intervals(task), closed_form)
    if warm is not None:
        X, U = warm.states, warm.controls
        lam, mu = warm.multipliers, warm.penalties
    else:
        U = jnp.broadcast_to(hold_control(p), (N, 2))
        if guess == "naive":
            X = jnp.broadcast_to(s0, (N + 1, s0.shape[0]))
        else:
            X = jump_initial_guess(p, task, data, states=True)[2]
        shapes = jax.eval_shape(lambda X, U, d: constraint_values(problem, X, U, d), X, U, data)
        lam = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), shapes)
        mu = jax.tree_util.tree_map(
            lambda a: jnp.full(a.shape, options.solver.penalty_init, a.dtype), shapes)
    return (problem, s0, U, data, X), dict(options=options, multipliers=lam, penalties=mu)


class JumpSolve(NamedTuple):
    """A T3 plan and how it was found (:func:`solve_jump_default`).

    Attributes:
      solution: the :class:`~vlwip_jax.ocp.Solution`.
      method: ``"shooting"`` (one solve) or ``"continuation"`` (the walk).
      solves, failures: AL-iLQR solves made, and those that did not converge.
    """

    solution: Solution
    method: str
    solves: int
    failures: int


def solve_jump_default(data: JumpData, task: JumpTask = JumpTask()) -> JumpSolve:
    """T3 the project's default way: one multiple-shooting solve from the
    naive knots on the closed-form model (:func:`solve_jump_shooting`; it
    reaches the walk's optimum in a tenth of its time), the continuation walk
    (:func:`solve_jump`) only if that one did not converge."""
    sol = jax.block_until_ready(solve_jump_shooting(data, task, closed_form=True))
    if bool(sol.converged):
        return JumpSolve(sol, "shooting", 1, 0)
    res = jax.block_until_ready(solve_jump(data, task))
    return JumpSolve(res.solution, "continuation", 1 + int(res.solves),
                     1 + int(res.failures))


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
    return _interval_dts(data.durations, _jump_intervals(task))


@functools.partial(jax.jit, static_argnums=1)  # eager, jnp.repeat dispatches (and compiles) op by op
def _interval_dts(durations, n):
    dts = durations / jnp.asarray(n, durations.dtype)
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
    N = sum(_jump_intervals(task))
    U = jnp.tile(jnp.asarray(hold_control(params), dtype), (N, 1))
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
    X[:, S.phi] = X[:, S.x] / R
    X[:, S.l] = float(params.l_nominal)
    vel = np.gradient(X[:, :5], t, axis=0)
    X[:, 5:] = vel
    X[fl, 6] = vz - g * tf
    X[~fl, 6] = 0.0
    X[fl, 7] = V / R
    X[fl, 5] = V
    # the ends are the task's states: the one-sided differences would start
    # the guess rolling (0.05 m/s), and a solver that fixes its first knot
    # from the guess (IPOPT's transcription) would solve another problem
    X[0] = np.asarray(s0)
    X[-1, 5:] = 0.0
    return s0, U, jnp.asarray(X, dtype)


_rk4_closed_ground = rk4(reduced.ground_ode_full)
_rk4_closed_flight = rk4(reduced.flight_ode_full)


def fast_jump_schedule_problem(intervals: int) -> Problem:
    """:func:`jump_schedule_problem` with the ground and flight dynamics and
    the impact in closed form (:mod:`vlwip_jax.model.reduced`; same rows, same
    :class:`JumpScheduleData`): the jump MPC's problem."""
    return _schedule_problem(_check_intervals(intervals), True)


def _check_intervals(intervals) -> int:
    if not (isinstance(intervals, (int, np.integer)) and intervals >= 1):
        raise ValueError(f"intervals must be an int >= 1, got {intervals!r}")
    return int(intervals)


@functools.cache  # one Problem object per shape and model: one compilation
def _schedule_problem(intervals: int, closed_form: bool) -> Problem:
    models = dict(ground_step=_rk4_closed_ground, flight_step=_rk4_closed_flight,
                  ground_force=reduced.ground_force_full,
                  impact=reduced.touchdown_impact) if closed_form else {}
    return _phased_jump_fns(intervals, lambda k, d: d.phase[k], lambda k, d: d.dt[k], **models)
