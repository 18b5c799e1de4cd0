"""The contact-implicit jump's horizon ``T`` by gradient (issue 13: "with T
free the planner also chooses T").

The contact jump's intervals are ``substeps`` physics steps of the
simulator's 1 ms (:class:`~vlwip_jax.tasks.contact_jump.ContactJumpTask`).
To differentiate in ``T`` the physics step is made data: on
:func:`free_step_problem` an interval is ``substeps`` steps of ``h = d.dt /
substeps`` with ``d.dt = T / N``, so ``J*(T)`` is the optimal cost of the
family of simulators whose step scales with ``T`` (the complementarity-free
contact model depends on ``h`` itself: the ``gap / h`` term, the ``erp`` per
step, the softplus's reach ``h smoothing``). ``dJ*/dT = (dJ*/d dt) / N`` is
the envelope-theorem derivative of
:func:`vlwip_jax.ocp.sensitivity.value_gradient` at a last-level solution
(the simulator's contact settings, no assist): one reverse pass through the
plan's feedback policy, no re-solve, with the goal rows' multipliers by
least squares on stationarity
(:func:`~vlwip_jax.ocp.sensitivity.least_squares_multipliers`; the solver's
are inflated where its outer loop stalled). At ``h = 1 ms`` the free problem is the
walk's own (``2.3 / 100 / 23 == 0.001`` exactly).

:func:`optimize_contact_horizon` descends on ``T`` from the walk's last
solution (Barzilai-Borwein steps,
:func:`vlwip_jax.tasks.jump_timing.secant_descent`), every visit one
last-level solve warm-started from the current plan's policy
(:func:`~vlwip_jax.tasks.contact_walk.solve_warm`), accepted when its goal
violation is within the walk's last-level tolerance and its cost did not
rise. :func:`snap_task` then puts ``T`` on a grid of whole 1 ms physics steps
per interval (``"intervals"``: the ``substeps`` kept, ``N`` changed, a grid of
``substeps`` ms; ``"substeps"``: ``N`` kept, a grid of ``N`` ms), and
:func:`solve_snapped` re-solves there on the ordinary
:func:`~vlwip_jax.tasks.contact_jump.contact_jump_problem` at the simulator's
own step, from the best visit's plan resampled in ``t / T``
(:func:`resample`): the plan that is written and checked is at 1 ms.
Measurements: ``docs/planning.md``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
import optax

from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import S
from vlwip_jax.ocp.problem import Problem, Solution, SolverOptions, Status
from vlwip_jax.ocp.sensitivity import least_squares_multipliers, value_gradient
from vlwip_jax.tasks import contact_jump as cj
from vlwip_jax.tasks import contact_walk as cw
from vlwip_jax.tasks.jump import JumpTask
from vlwip_jax.tasks.jump_timing import secant_descent

__all__ = ["SNAP_MODES", "HorizonRecord", "HorizonResult", "free_step_problem", "horizon_data",
           "horizon_gradient", "snap_task", "resample", "optimize_contact_horizon",
           "solve_snapped"]

SNAP_MODES = ("intervals", "substeps")


def free_step_problem(intervals: int, substeps: int, sweeps: int = 1) -> Problem:
    """:func:`~vlwip_jax.tasks.contact_jump.contact_jump_problem` with the
    physics step ``d.dt / substeps`` as data (one compilation for every ``T``)."""
    return cj.contact_jump_problem(intervals, substeps, None, sweeps)


def horizon_data(data: cj.ContactJumpData, horizon: float, intervals: int
                 ) -> cj.ContactJumpData:
    """``data`` with the interval ``dt = horizon / intervals`` [s]."""
    return data._replace(dt=jnp.asarray(horizon / intervals, data.dt.dtype))


@functools.partial(jax.jit, static_argnames=("problem", "solver_multipliers"))
def _horizon_gradient(problem, x0, solution, data, solver_multipliers=False):
    if not solver_multipliers:
        solution = solution._replace(
            multipliers=least_squares_multipliers(problem, x0, solution, data))
    _, g = value_gradient(problem, x0, solution, data)
    return g.dt / problem.horizon


def horizon_gradient(problem: Problem, x0: jax.Array, solution: Solution,
                     data: cj.ContactJumpData, solver_multipliers: bool = False) -> float:
    """``dJ*/dT`` [1/s] at ``solution`` of :func:`free_step_problem` on ``data``
    (``T = N data.dt``; the gradient along ``dt``, the physics step with it),
    with the goal rows' multipliers by least squares
    (:func:`~vlwip_jax.ocp.sensitivity.least_squares_multipliers`; the
    solver's PHR estimates with ``solver_multipliers``: through the contact
    model the solves stop short of a KKT point, their penalties large, and
    those estimates are inflated by orders of magnitude, docs/planning.md)."""
    return float(_horizon_gradient(problem, x0, solution, data,
                                   solver_multipliers=solver_multipliers))


def snap_task(task: cj.ContactJumpTask, horizon: float, how: str = "intervals"
              ) -> cj.ContactJumpTask:
    """``task`` at the horizon nearest ``horizon`` [s] whose intervals are a
    whole number of ``task.physics_step``: ``"intervals"`` keeps
    ``task.substeps`` and rounds ``N``; ``"substeps"`` keeps ``N`` and rounds
    the substeps (each at least 1). Validated."""
    if how not in SNAP_MODES:
        raise ValueError(f"snap must be one of {', '.join(SNAP_MODES)}, got {how!r}")
    if not (horizon > 0 and math.isfinite(horizon)):
        raise ValueError(f"horizon must be positive, got {horizon!r}")
    h = task.physics_step
    if how == "intervals":
        s = task.substeps
        N = max(2, int(round(horizon / (s * h))))
    else:
        N = task.intervals
        s = max(1, int(round(horizon / (N * h))))
    # the horizon as the task computes its substeps from it
    return dataclasses.replace(task, horizon=round(N * s * h, 12), intervals=N).validate()


def resample(solution: Solution, intervals: int) -> Solution:
    """``solution``'s knots, controls and gains on ``intervals`` intervals of
    the same relative time ``t / T``: controls and gains of the interval whose
    midpoint holds, knots at the nearest old knot (a warm start by policy on
    the new grid; multipliers, penalties kept: the contact problem's are the
    terminal rows')."""
    N = solution.controls.shape[0]
    mid = np.minimum(((np.arange(intervals) + 0.5) * N / intervals).astype(int), N - 1)
    knot = np.minimum(np.round(np.arange(intervals + 1) * N / intervals).astype(int), N)
    return solution._replace(states=solution.states[knot], controls=solution.controls[mid],
                             gains=solution.gains[mid])


class HorizonRecord(NamedTuple):
    """One visited horizon (plain Python numbers).

    Attributes:
      horizon: ``T`` [s]; physics_step: ``T / (N substeps)`` [s].
      cost: ``J*`` of the solve; max_violation: its goal violation.
      gradient: ``dJ*/dT`` [1/s] (``nan`` where not accepted).
      status: the solve's :class:`~vlwip_jax.ocp.problem.Status` name.
      accepted: the descent moved here (violation within tolerance, cost not risen).
      seconds: wall time of the solve [s]; inner_iterations.
      final_x, final_theta: the plan's end [m, rad].
    """

    horizon: float
    physics_step: float
    cost: float
    max_violation: float
    gradient: float
    status: str
    accepted: bool
    seconds: float
    inner_iterations: int
    final_x: float
    final_theta: float


@dataclasses.dataclass(frozen=True)
class HorizonResult:
    """What :func:`optimize_contact_horizon` returns.

    Attributes:
      history: every visit in order (rejected trials ``accepted=False``).
      best: index of the descent's last accepted visit (no accepted step
        raised the cost).
      solution, data: that visit's solution (gains by
        :func:`~vlwip_jax.tasks.contact_walk.plan_gains`) and data (of
        :func:`free_step_problem`).
      stop: ``"gradient"`` (``|dJ*/dT|`` below ``grad_tol``), ``"step"`` (a
        step below ``step_tol``), ``"bound"`` (at a bound, pushing out),
        ``"steps"`` (out of steps), ``"failed"`` (no acceptable step after
        backtracking).
    """

    history: list
    best: int
    solution: Solution
    data: cj.ContactJumpData
    stop: str


def _visit(problem, x0, sol, data, task, T, seconds, accepted, gradient=math.nan):
    X = np.asarray(sol.states)
    return HorizonRecord(
        horizon=float(T), physics_step=float(T) / (task.intervals * task.substeps),
        cost=float(sol.cost), max_violation=float(sol.max_violation), gradient=gradient,
        status=Status(int(sol.status)).name, accepted=accepted, seconds=float(seconds),
        inner_iterations=int(sol.inner_iterations), final_x=float(X[-1, S.x]),
        final_theta=float(X[-1, S.theta]))


def optimize_contact_horizon(params: VLWIPParams | None, task: cj.ContactJumpTask,
                             solution: Solution, steps: int = 25,
                             optimizer: Optional[optax.GradientTransformation] = None,
                             bounds: Optional[tuple] = None, grad_tol: float = 1e-3,
                             step_tol: Optional[float] = None, backtracks: int = 2,
                             snap: str = "intervals",
                             options: SolverOptions = cw.CONTACT_JUMP_SOLVER_OPTIONS,
                             progress: Optional[Callable[[int, HorizonRecord], None]] = None
                             ) -> HorizonResult:
    """Projected gradient descent on ``T`` from ``solution``, the walk's last
    level at ``task.horizon`` (module docstring).

    Args:
      steps: optimiser steps at most (each one solve, plus backtracks).
      optimizer: optax on ``T`` [s]; default
        :func:`~vlwip_jax.tasks.jump_timing.secant_descent` (first step
        0.1 s, at most 0.3 s).
      bounds: ``(T_min, T_max)`` [s], default ``JumpTask.horizon_bounds``.
      grad_tol: stop at ``|dJ*/dT|`` below it [1/s] (or at a bound, the
        gradient pushing out).
      step_tol: stop at a step below it [s]; default half the ``snap`` grid
        (a smaller move changes nothing after :func:`snap_task`).
      backtracks: halvings of a step whose solve is not accepted.
    """
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    if snap not in SNAP_MODES:
        raise ValueError(f"snap must be one of {', '.join(SNAP_MODES)}, got {snap!r}")
    task = task.validate()
    params = default_params() if params is None else params
    lo, hi = JumpTask.horizon_bounds if bounds is None else bounds
    T = float(task.horizon)
    if not lo <= T <= hi:
        raise ValueError(f"horizon {T} s outside the bounds [{lo}, {hi}] s")
    grid = task.physics_step * (task.substeps if snap == "intervals" else task.intervals)
    step_tol = 0.5 * grid if step_tol is None else step_tol
    N = task.intervals
    problem = free_step_problem(N, task.substeps, task.contact_sweeps)
    x0 = jnp.asarray(task.start_state(params), jnp.result_type(float))
    base = cj.contact_jump_data(params, task)  # the last level: simulator's settings
    tol = cw.final_level_tolerance(task, options)
    data = horizon_data(base, T, N)
    sol = solution._replace(gains=cw.plan_gains(problem, solution, data))
    g = horizon_gradient(problem, x0, sol, data)
    history = [_visit(problem, x0, sol, data, task, T, 0.0, True, g)]
    if progress:
        progress(0, history[-1])
    opt = secant_descent() if optimizer is None else optimizer
    state = opt.init(jnp.asarray(T))
    update = jax.jit(opt.update)
    current, cur_sol, cur_data, stop = 0, sol, data, "steps"
    for step in range(1, steps + 1):
        rec = history[current]
        g = rec.gradient
        if abs(g) < grad_tol:
            stop = "gradient"
            break
        if (T <= lo and g > 0) or (T >= hi and g < 0):
            stop = "bound"
            break
        upd, state = update(jnp.asarray(g), state, jnp.asarray(T))
        trial = float(np.clip(T + float(upd), lo, hi)) - T
        if abs(trial) < step_tol:
            stop = "step"
            break
        ok = False
        for _ in range(backtracks + 1):
            T_new = T + trial
            data = horizon_data(base, T_new, N)
            start = time.perf_counter()
            new = cw.solve_warm(problem, x0, cur_sol, data, task, options)
            seconds = time.perf_counter() - start
            viol = float(new.max_violation)
            ok = (math.isfinite(viol) and viol <= tol
                  and float(new.cost) <= rec.cost * (1 + 1e-6))
            gnew = horizon_gradient(problem, x0, new, data) if ok else math.nan
            history.append(_visit(problem, x0, new, data, task, T_new, seconds, ok, gnew))
            if progress:
                progress(step, history[-1])
            if ok:
                break
            trial *= 0.5
            if abs(trial) < step_tol:
                break
        if not ok:
            stop = "failed" if abs(trial) >= step_tol else "step"
            break
        T, current, cur_sol, cur_data = T_new, len(history) - 1, new, data
    # accepted steps do not raise the cost: the current point is the best
    return HorizonResult(history, current, cur_sol, cur_data, stop)


def solve_snapped(params: VLWIPParams | None, task: cj.ContactJumpTask, horizon: float,
                  warm: Solution, snap: str = "intervals",
                  options: SolverOptions = cw.CONTACT_JUMP_SOLVER_OPTIONS):
    """The last-level solve at :func:`snap_task` ``(task, horizon, snap)`` on the
    simulator's own step (:func:`~vlwip_jax.tasks.contact_jump.contact_jump_problem`
    at ``physics_step``), warm from ``warm`` resampled to its grid. Returns
    ``(snapped task, solution, data, seconds)``."""
    params = default_params() if params is None else params
    snapped = snap_task(task, horizon, snap)
    problem = cj.task_problem(snapped)
    data = cj.contact_jump_data(params, snapped)
    x0 = jnp.asarray(snapped.start_state(params), jnp.result_type(float))
    start = time.perf_counter()
    sol = cw.solve_warm(problem, x0, resample(warm, snapped.intervals), data, snapped, options)
    return snapped, sol, data, time.perf_counter() - start
