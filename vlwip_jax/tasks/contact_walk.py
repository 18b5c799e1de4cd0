"""The annealing walk of the contact-implicit jump: the solves.

:mod:`vlwip_jax.tasks.contact_jump` defines the problem (the contact
simulator as the dynamics, the goal, the virtual floor);
:mod:`vlwip_jax.tasks.contact_annealing` the order of the levels. This module
solves them: each level is one augmented-Lagrangian solve
(:func:`vlwip_jax.ocp.augmented_lagrangian.solve`) on that level's data,
warm-started by the previous accepted level's feedback policy
(:func:`vlwip_jax.ocp.continuation.warm_start`); a level that fails is
bisected toward the last one that succeeded (:class:`AnnealingWalk`). Every
solve is recorded (:class:`LevelRecord`), and a plan's time-varying LQR gains
are recomputed at its solution (:func:`plan_gains`) for the tracker.

Float64 throughout (the solver's tolerances and the contact model's 1 ms
steps need it). Measurements: ``docs/planning.md``.
"""

from __future__ import annotations

import functools
import math
import time
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import S
from vlwip_jax.ocp.augmented_lagrangian import augmented_problem, max_violation
from vlwip_jax.ocp.augmented_lagrangian import solve as _al_solve
from vlwip_jax.ocp.continuation import warm_start
from vlwip_jax.ocp.ilqr import backward_pass, linearize, rollout, trajectory_cost
from vlwip_jax.ocp.problem import (ILQROptions, Problem, Solution, SolverOptions, Status,
                                   control_limits)
from vlwip_jax.tasks.common import as_data_params, hold_control
from vlwip_jax.tasks.contact_annealing import AnnealingWalk
from vlwip_jax.tasks.contact_assist import assist_force
from vlwip_jax.tasks.contact_jump import (ContactJumpData, ContactJumpTask,
                                          contact_jump_assist_problem, contact_jump_data,
                                          plan_forces, task_problem)
from vlwip_jax.tasks.contact_phases import flights

__all__ = ["CONTACT_JUMP_SOLVER_OPTIONS", "LevelRecord", "ContactJumpResult", "plan_gains",
           "solve_level", "level_options", "final_level_tolerance", "solve_warm",
           "solve_contact_jump"]


# The inner iLQR through the contact model rarely meets the tight stationarity
# test within its budget (the gradients are those of a stiff model); a level
# is accepted on feasibility (``max_violation <= constraint_tol``).
CONTACT_JUMP_SOLVER_OPTIONS = SolverOptions(ilqr=ILQROptions(max_iterations=100),
                                            constraint_tol=1e-3, max_outer_iterations=15,
                                            max_total_iterations=500)


class LevelRecord(NamedTuple):
    """One solve of the annealing walk (plain Python numbers).

    Attributes:
      terrain_scale, smoothing: the level [-, m/s].
      status: :class:`~vlwip_jax.ocp.problem.Status` name of the solve.
      accepted: feasible (``max_violation <= constraint_tol``): the walk
        goes on from it.
      cost, max_violation, outer_iterations, inner_iterations, seconds.
      final_x, final_theta: the plan's end [m, rad].
      min_z_over_gap: lowest wheel-centre height over the pit [m] (``nan``
        if no knot lies over it).
      flights: the plan's airborne stretches
        (:class:`~vlwip_jax.tasks.contact_phases.Flight` as dicts).
      assist_price: the level's assist price (``inf``: no assist).
      assist_impulse: the virtual floor's force the plan used, ``sum dt F``
        at the knots [N s] (:func:`~vlwip_jax.tasks.contact_assist.assist_force`).
      assist_peak: its largest force at a knot [N].
      assist_stiffness: the floor's stiffness [N/m] (0: none).
      rolled_out: no solve: the last accepted level's feedback policy
        rolled out on this level (``ContactAnnealing.final_rollout``).
    """

    terrain_scale: float
    smoothing: float
    status: str
    accepted: bool
    cost: float
    max_violation: float
    outer_iterations: int
    inner_iterations: int
    seconds: float
    final_x: float
    final_theta: float
    min_z_over_gap: float
    flights: list
    assist_price: float = math.inf
    assist_impulse: float = 0.0
    assist_peak: float = 0.0
    assist_stiffness: float = 0.0
    rolled_out: bool = False


class ContactJumpResult(NamedTuple):
    """The annealing walk's outcome.

    Attributes:
      solution: the last accepted :class:`~vlwip_jax.ocp.problem.Solution`
        (``None`` if none was).
      data: its :class:`ContactJumpData`.
      reached_final: the accepted solution is at the last level (the
        simulator's settings, the real terrain).
      levels: every solve, in order (:class:`LevelRecord`).
      last_solution: the last solve's solution, accepted or not (what to
        report when none was accepted).
    """

    solution: Optional[Solution]
    data: Optional[ContactJumpData]
    reached_final: bool
    levels: list
    last_solution: Optional[Solution] = None


@functools.partial(jax.jit, static_argnames=("problem", "options"))
def _solve_level(problem, x0, U0, data, options):
    return _al_solve(problem, x0, U0, data, options=options)


@functools.partial(jax.jit, static_argnames=("problem", "options"))
def _solve_level_from_states(problem, x0, U0, X0, data, options):
    return _al_solve(problem, x0, U0, data, X_init=X0, options=options)


@functools.partial(jax.jit, static_argnames=("problem",))
def plan_gains(problem: Problem, solution: Solution, data, reg: float = 1e-6) -> jax.Array:
    """The time-varying LQR gains (N, m, n) of the augmented Lagrangian's
    quadratic model at ``solution`` (its multipliers and penalties), by one
    backward pass; the regularisation is raised tenfold until the pass
    succeeds (zeros if it never does). The solver returns the gains of its
    last successful backward pass *within* its last inner solve: through the
    contact model that solve often ends at once (no step accepted, the
    regularisation at its cap), and its gains are then zero."""
    X, U = solution.states, solution.controls
    aug = augmented_problem(problem)
    adata = (data, solution.multipliers, solution.penalties)
    lin = linearize(problem.dynamics, X, U, data)
    quad = aug.quadratize(X, U, adata)
    lo, hi = control_limits(problem, data, U.dtype)

    def cond(c):
        r, bp = c
        return (~bp.ok) & (r < 1e8)

    def body(c):
        r, _ = c
        r = r * 10.0
        return r, backward_pass(lin, quad, U, lo, hi, r, jnp.zeros_like(U))

    first = backward_pass(lin, quad, U, lo, hi, jnp.asarray(reg, U.dtype), jnp.zeros_like(U))
    _, bp = jax.lax.while_loop(cond, body, (jnp.asarray(reg, U.dtype), first))
    return jnp.where(bp.ok, bp.K, 0.0)


def solve_level(params: VLWIPParams | None, task: ContactJumpTask, terrain_scale: float,
                smoothing: float, U0: jax.Array | None = None,
                options: SolverOptions = CONTACT_JUMP_SOLVER_OPTIONS
                ) -> tuple[Solution, ContactJumpData]:
    """One level on its own: ``(solution, data)`` of the augmented-Lagrangian
    solve at ``(terrain_scale, smoothing)`` from ``U0`` (default: the naive
    guess)."""
    task = task.validate()
    params = default_params() if params is None else params
    data = contact_jump_data(params, task, terrain_scale, smoothing)
    dtype = jnp.result_type(float)
    U0 = (jnp.broadcast_to(hold_control(data.params), (task.intervals, 2)) if U0 is None
          else jnp.asarray(U0, dtype))
    x0 = jnp.asarray(task.start_state(params), dtype)
    sol = jax.block_until_ready(_solve_level(task_problem(task), x0, U0, data, options))
    return sol._replace(gains=plan_gains(task_problem(task), sol, data)), data


@functools.partial(jax.jit, static_argnames=("problem",))
def _warm(problem, x0, previous, data):
    return warm_start(problem, x0, previous, data)


def _record(task, params, scale, smoothing, data, sol, seconds, tol,
            rolled_out: bool = False) -> LevelRecord:
    X = np.asarray(sol.states)
    wheel, _ = plan_forces(data, sol.states, sol.controls, task.substeps,
                           float(task.physics_step), assist=bool(float(data.assist.gain) > 0),
                           sweeps=task.contact_sweeps)
    wheel = np.asarray(wheel).reshape(-1, 2)
    t_fine = np.arange(wheel.shape[0] + 1) * task.physics_step
    # knot states at the fine grid's knots (x at take-off to the interval)
    X_fine = np.repeat(X[:-1], task.substeps, axis=0)
    X_fine = np.concatenate([X_fine, X[-1:]])
    over = (X[:, S.x] > task.gap_start) & (X[:, S.x] < task.gap_end)
    viol = float(sol.max_violation)
    price, impulse, peak, stiffness = math.inf, 0.0, 0.0, 0.0
    if float(data.assist.gain) > 0.0:
        force = np.asarray(jax.vmap(lambda s_: assist_force(data.assist, s_[:5], s_[5:]))(
            sol.states[:-1]))
        price, stiffness = float(data.assist.price), float(data.assist.stiffness)
        impulse, peak = float(np.sum(force) * float(data.dt)), float(np.max(force))
    return LevelRecord(
        terrain_scale=float(scale), smoothing=float(smoothing),
        status=Status(int(sol.status)).name, accepted=bool(np.isfinite(viol) and viol <= tol),
        cost=float(sol.cost), max_violation=viol, outer_iterations=int(sol.outer_iterations),
        inner_iterations=int(sol.inner_iterations), seconds=float(seconds),
        final_x=float(X[-1, S.x]), final_theta=float(X[-1, S.theta]),
        min_z_over_gap=float(X[over, S.z].min()) if over.any() else math.nan,
        flights=[f._asdict() for f in flights(t_fine, X_fine, wheel, params)],
        assist_price=price, assist_impulse=impulse, assist_peak=peak,
        assist_stiffness=stiffness, rolled_out=bool(rolled_out))


@functools.partial(jax.jit, static_argnames=("problem",))
def _rolled_out(problem, x0, previous, data):
    """``previous``'s feedback policy rolled out on ``data`` as a
    :class:`Solution` (no solve: 0 iterations, status MAX_ITERATIONS, its
    multipliers at 0), its cost and violation those of ``problem``."""
    U = warm_start(problem, x0, previous, data)
    X = rollout(problem.dynamics, x0, U, data)
    zero = jnp.zeros((), jnp.int32)
    return previous._replace(
        states=X, controls=U,
        multipliers=jax.tree_util.tree_map(jnp.zeros_like, previous.multipliers),
        cost=trajectory_cost(problem.stage_cost, problem.terminal_cost, X, U, data),
        max_violation=max_violation(problem, X, U, data), outer_iterations=zero,
        inner_iterations=zero, converged=jnp.asarray(False),
        status=jnp.asarray(Status.MAX_ITERATIONS, jnp.int32))


def level_options(task: ContactJumpTask, options: SolverOptions, warm: bool,
                  final: bool) -> SolverOptions:
    """The solver options of one level of the walk: ``warm`` (started from
    an accepted level) with gentler penalty growth and ``task.annealing``'s
    first penalty, an intermediate warm level within its smaller budget; the
    first (cold) level with ``options`` (or the gentle growth, with
    ``gentle_first``)."""
    # warm-started levels: gentler penalty growth (x3 where a row's violation
    # did not halve; the default x10 where it did not fall to a quarter
    # declared INFEASIBLE within 50-100 iterations); the first level starts
    # from the naive guess: the full budget too
    gentle = dict(penalty_scale=3.0, stall_ratio=0.5, max_outer_iterations=30)
    if warm:
        opts = options._replace(**gentle, penalty_init=task.annealing.warm_penalty)
    else:
        opts = options._replace(**gentle) if task.annealing.gentle_first else options
    if not final and warm:
        opts = opts._replace(max_total_iterations=min(
            options.max_total_iterations, task.annealing.intermediate_iterations))
    return opts


def final_level_tolerance(task: ContactJumpTask, options: SolverOptions) -> float:
    """The goal violation the walk's last level is accepted at."""
    return (options.constraint_tol if task.annealing.final_violation is None
            else task.annealing.final_violation)


def solve_warm(problem: Problem, x0: jax.Array, previous: Solution, data: ContactJumpData,
               task: ContactJumpTask, options: SolverOptions = CONTACT_JUMP_SOLVER_OPTIONS
               ) -> Solution:
    """One last-level solve of ``problem`` on ``data``, warm-started as the
    walk's last level is (``previous``'s feedback policy rolled out on
    ``data``, :func:`level_options` ``(warm=True, final=True)``), with its
    gains recomputed (:func:`plan_gains`). ``previous`` has ``problem``'s
    number of intervals."""
    opts = level_options(task, options, warm=True, final=True)
    sol = _solve_level(problem, x0, _warm(problem, x0, previous, data), data, opts)
    sol = jax.block_until_ready(sol)
    return sol._replace(gains=plan_gains(problem, sol, data))


def solve_contact_jump(params: VLWIPParams | None = None,
                       task: ContactJumpTask = ContactJumpTask(),
                       options: SolverOptions = CONTACT_JUMP_SOLVER_OPTIONS,
                       U_init: jax.Array | None = None,
                       progress: Callable[[str], None] | None = None,
                       warm: str = "policy") -> ContactJumpResult:
    """Walk ``task.annealing`` from the naive guess (``u = [0, m_b g]`` held,
    standing still, no assist; or ``U_init`` (N, 2)).

    Each level is one augmented-Lagrangian solve on that level's data,
    warm-started by the previous accepted solution's feedback policy; a level
    with a finite assist price is solved on :func:`contact_jump_assist_problem`
    (the virtual floor), one without on :func:`contact_jump_problem`. A level
    that is not feasible (``max_violation`` above
    ``task.annealing.accept_violation``, the last level above its
    ``final_violation`` or, if that is None, ``options.constraint_tol``) is
    retried at the midpoint (in ``log`` of scale, smoothing, price and
    stiffness) between it and the last accepted one, up to
    ``task.annealing.max_bisections`` times in a row; the walk stops there,
    or after ``task.annealing.max_solves`` solves (:class:`AnnealingWalk`).
    A walk that stops short of the last level ends, with
    ``task.annealing.final_rollout``, with the last accepted level's policy
    rolled out on the last level (no solve), kept if it meets that level's
    tolerance. ``progress`` gets one line per solve.

    ``warm``: how a level starts from the previous one: ``"policy"`` (its
    feedback policy rolled out on the new level) or ``"states"`` (its knots as
    an infeasible start, :func:`~vlwip_jax.ocp.augmented_lagrangian.solve`'s
    ``X_init``: the defects are closed by the solver, so a warm start that
    would fall over on the new terrain is not rolled out).
    """
    if warm not in ("policy", "states"):
        raise ValueError(f"warm must be 'policy' or 'states', got {warm!r}")
    task = task.validate()
    params = default_params() if params is None else params
    plain = task_problem(task)
    assisted = contact_jump_assist_problem(task.intervals, task.substeps,
                                           float(task.physics_step), task.contact_sweeps)
    dtype = jnp.result_type(float)
    x0 = jnp.asarray(task.start_state(params), dtype)
    p = as_data_params(params)
    U = (jnp.broadcast_to(hold_control(p), (task.intervals, 2)) if U_init is None
         else jnp.asarray(U_init, dtype))
    tol = options.constraint_tol
    records: list[LevelRecord] = []
    best, best_data, last_sol = None, None, None  # the last accepted solve, the last solve
    final_tol = final_level_tolerance(task, options)

    def settle(problem, sol, data, scale, smoothing, start, level_tol, rolled_out=False):
        """A level's solution with its plan gains, recorded and reported."""
        nonlocal last_sol
        sol = jax.block_until_ready(sol)
        sol = sol._replace(gains=plan_gains(problem, sol, data))
        rec = _record(task, params, scale, smoothing, data, sol, time.perf_counter() - start,
                      level_tol, rolled_out=rolled_out)
        records.append(rec)
        last_sol = sol
        if progress:
            progress(_describe(rec))
        return sol, rec

    walk = AnnealingWalk(task.annealing)
    while (level := walk.next()) is not None:
        scale, smoothing, price, stiffness = level
        has_assist = math.isfinite(price)
        problem = assisted if has_assist else plain
        data = contact_jump_data(params, task, scale, smoothing, assist_price=price,
                                 assist_stiffness=stiffness or None)
        start = time.perf_counter()
        final = walk.final
        opts = level_options(task, options, warm=best is not None, final=final)
        if best is None:
            sol = _solve_level(problem, x0, U, data, opts)
        elif warm == "policy":
            sol = _solve_level(problem, x0, _warm(problem, x0, best, data), data, opts)
        else:
            sol = _solve_level_from_states(problem, x0, best.controls, best.states, data, opts)
        sol, rec = settle(problem, sol, data, scale, smoothing, start,
                          final_tol if final else max(tol, task.annealing.accept_violation))
        if rec.accepted:
            best, best_data = sol, data
        walk.report(rec.accepted)
    reached = walk.reached_final
    if not reached and best is not None and task.annealing.final_rollout:
        scale, smoothing, _, _ = task.annealing.steps()[-1]
        data = contact_jump_data(params, task, scale, smoothing)
        start = time.perf_counter()
        sol, rec = settle(plain, _rolled_out(plain, x0, best, data), data, scale, smoothing,
                          start, final_tol, rolled_out=True)
        if rec.accepted:
            best, best_data, reached = sol, data, True
    return ContactJumpResult(solution=best, data=best_data, reached_final=bool(reached),
                             levels=records, last_solution=last_sol)


def _describe(r: LevelRecord) -> str:
    fl = "; ".join(f"flight {f['takeoff_time']:.3f}-{f['touchdown_time']:.3f} s, "
                   f"x {f['takeoff_x']:.3f}->{f['touchdown_x']:.3f} m" for f in r.flights)
    return (f"level scale {r.terrain_scale:.3g} smoothing {r.smoothing:.3g} m/s: {r.status}"
            f"{' (accepted)' if r.accepted else ' (NOT accepted)'}"
            f"{', the last accepted policy rolled out, no solve' if r.rolled_out else ''}"
            f", cost {r.cost:.4f}, "
            f"violation {r.max_violation:.2e}, {r.outer_iterations}/{r.inner_iterations} "
            f"iterations, {r.seconds:.0f} s, final x {r.final_x:.4f} m theta "
            f"{r.final_theta:.4f} rad; {fl or 'no flight'}"
            + (f"; floor {r.assist_stiffness:.3g} N/m at price {r.assist_price:.3g}: "
               f"{r.assist_impulse:.3f} N s, peak {r.assist_peak:.1f} N"
               if math.isfinite(r.assist_price) else ""))
