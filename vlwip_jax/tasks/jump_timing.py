"""Timing of the jump by gradient: ``dJ*/dT`` and an optax loop over it.

The phase durations ``D = [T_pre, T_flight, T_post]`` [s] are data of the T3
problem (:class:`~vlwip_jax.tasks.JumpData`), so the derivative of the
optimal cost with respect to them is the envelope-theorem gradient of
:func:`vlwip_jax.ocp.sensitivity.value_gradient` at a converged plan: one
reverse pass, no re-solve. :func:`optimize_jump_timing` runs a projected
gradient method (any optax transformation; by default
:func:`scale_by_barzilai_borwein`, a secant step, clipped) on

* ``mode="total"``: the total time ``T``, split 40/20/40 as the paper did
  (``D = T n / sum(n)``, ``dJ*/dT = dJ*/dD . n / sum(n)``), within the
  task's ``[0.3, 5]`` s; or
* ``mode="phases"``: each phase's duration on its own (the switching times the
  paper fixed by hand), each at least ``min_phase`` and the total within the
  same bounds.

Every visited point is one multiple-shooting solve
(:func:`vlwip_jax.tasks.solve_jump_shooting`) warm-started from the previous
point's plan, knots and multipliers (one compilation for all of them), and
checked independently (``defect_max``, ``com_flight_error`` of
:func:`vlwip_jax.tasks.checks.check_plan`), so that the descent cannot run
into a region where the plan exploits its grid unnoticed: every record
carries both numbers. A step whose re-solve fails or raises the cost is
halved (backtracking); the loop stops when the projected gradient is below
``grad_tol`` or the step below ``step_tol``.

The outer loop is a Python loop over optimiser steps (each step is one
jitted solve, compiled once).
"""

from __future__ import annotations

import dataclasses
import time
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
import optax

from vlwip_jax.tasks import checks as _checks
from vlwip_jax.tasks import jump as _tasks
from vlwip_jax.ocp.compilation import planner_jit
from vlwip_jax.ocp.sensitivity import value_gradient
from vlwip_jax.tasks import JumpTask

__all__ = ["TimingRecord", "TimingResult", "jump_duration_gradient", "optimize_jump_timing",
           "jump_cost_curve", "scale_by_barzilai_borwein", "secant_descent"]


class TimingRecord(NamedTuple):
    """One visited timing (all plain Python numbers).

    Attributes:
      durations: ``[T_pre, T_flight, T_post]`` [s].
      horizon: their sum ``T`` [s].
      cost: optimal cost ``J*`` (NaN if not converged).
      gradient: ``dJ*/dD`` (3,) [1/s].
      converged: the solve converged.
      max_violation: of the solve.
      defect_max, com_flight_error: independent checks [state units, m].
      solve_time_s: wall time of the solve [s].
      iterations: Gauss-Newton iterations of the solve.
      accepted: the descent moved here (``False``: a rejected trial,
        backtracked from).
    """

    durations: tuple
    horizon: float
    cost: float
    gradient: tuple
    converged: bool
    max_violation: float
    defect_max: float
    com_flight_error: float
    solve_time_s: float
    iterations: int = 0
    accepted: bool = True


# -- the step rule -------------------------------------------------------------------

class BarzilaiBorweinState(NamedTuple):
    """Previous point and gradient (``count`` 0: none yet)."""

    count: jax.Array
    params: optax.Params
    grad: optax.Updates


def scale_by_barzilai_borwein(initial_step: float = 0.1, min_rate: float = 1e-3,
                              max_rate: float = 1e3) -> optax.GradientTransformation:
    """Barzilai-Borwein (secant) scaling: ``updates = -a g`` with ``a = s^T s /
    s^T y`` (``s``, ``y`` the last change of the parameters and of the
    gradient; in one dimension the secant Newton step). The first step, and
    any step where the curvature ``s^T y`` is not positive, has the length
    ``initial_step`` (in the parameters' units). ``a`` is kept in
    ``[min_rate, max_rate]``. Needs ``params`` in ``update``; chain with
    :func:`optax.clip_by_global_norm` for a trust region."""

    def init(params):
        zeros = jax.tree_util.tree_map(jnp.zeros_like, params)
        return BarzilaiBorweinState(jnp.zeros((), jnp.int32), zeros, zeros)

    def update(updates, state, params=None):
        if params is None:
            raise ValueError("scale_by_barzilai_borwein needs params")
        leaves = jax.tree_util.tree_leaves
        dot = lambda a, b: sum(jnp.vdot(x, y) for x, y in zip(leaves(a), leaves(b)))
        s = jax.tree_util.tree_map(jnp.subtract, params, state.params)
        y = jax.tree_util.tree_map(jnp.subtract, updates, state.grad)
        sy, ss = dot(s, y), dot(s, s)
        gnorm = jnp.sqrt(dot(updates, updates))
        first = initial_step / jnp.maximum(gnorm, jnp.finfo(gnorm.dtype).tiny)
        secant = (state.count > 0) & (sy > 0)
        rate = jnp.clip(jnp.where(secant, ss / jnp.where(secant, sy, 1.0), first),
                        min_rate, max_rate)
        new = jax.tree_util.tree_map(lambda g: -rate * g, updates)
        return new, BarzilaiBorweinState(state.count + 1, params, updates)

    return optax.GradientTransformation(init, update)


def secant_descent(initial_step: float = 0.1, max_step: float = 0.3
                   ) -> optax.GradientTransformation:
    """The default step rule of :func:`optimize_jump_timing`: Barzilai-Borwein
    steps (first ``initial_step`` [s]) clipped to ``max_step`` [s]."""
    return optax.chain(scale_by_barzilai_borwein(initial_step),
                       optax.clip_by_global_norm(max_step))


# -- gradient, records, solves ---------------------------------------------------------

def jump_duration_gradient(data: _tasks.JumpData, solution, task: JumpTask = JumpTask(),
                           closed_form: bool = False) -> jax.Array:
    """``dJ*/dD`` (3,) [1/s] at a converged T3 ``solution`` on ``data``
    (``closed_form``: of :func:`~vlwip_jax.tasks.jump_problem` ``(closed_form=True)``)."""
    s0 = _tasks._start_state10(data.params)
    problem = _tasks.jump_problem(_tasks._jump_intervals(task), closed_form)
    _, g = value_gradient(problem, s0, solution, data)
    return g.durations


_gradient_jit = planner_jit(jump_duration_gradient, static_argnames=("task", "closed_form"))


def _check(params, task, data, states, controls) -> _checks.PlanCheck:
    return _checks.check_plan(params, np.asarray(states), np.asarray(controls),
                              _tasks.jump_phase_labels(task) == 1,
                              np.asarray(_tasks.jump_interval_dts(data, task)),
                              x_goal=float(data.x_goal), gap=tuple(np.asarray(data.gap)),
                              z_max=float(data.z_max))


def _compile_ahead(params, task, data, closed_form) -> list[Future]:
    """Compile, on another thread, the two programs that the first record
    needs after the first solve (the envelope gradient and the independent
    check, the latter by checking the naive knots) while the solve compiles:
    XLA compiles without the GIL, so on two cores the first step ends
    sooner. The solution's shape traces the solve, which reuses that."""
    shape = _tasks.solve_jump_shooting_shape(data, task, closed_form=closed_form)
    s0, hold = _tasks.jump_initial_guess(params, task, data)  # the naive guess
    knots = np.broadcast_to(np.asarray(s0), (hold.shape[0] + 1, s0.shape[0]))
    x64 = bool(jax.config.jax_enable_x64)  # a scoped setting: the thread's own is the default

    def gradient():
        with jax.enable_x64(x64):
            _gradient_jit.lower(data, shape, task=task, closed_form=closed_form).compile()

    def check():
        with jax.enable_x64(x64):
            _check(params, task, data, knots, hold)

    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vlwip-compile")
    futures = [pool.submit(gradient), pool.submit(check)]
    pool.shutdown(wait=False)
    return futures


def _record(params, task, data, sol, seconds, accepted=True, closed_form=False) -> TimingRecord:
    ok = bool(sol.converged)
    dur = np.asarray(data.durations, float)
    grad = (np.asarray(_gradient_jit(data, sol, task=task, closed_form=closed_form)) if ok
            else np.full(3, np.nan))
    check = _check(params, task, data, sol.states, sol.controls)
    return TimingRecord(durations=tuple(dur.tolist()), horizon=float(dur.sum()),
                        cost=float(sol.cost) if ok else float("nan"),
                        gradient=tuple(grad.tolist()), converged=ok,
                        max_violation=float(sol.max_violation),
                        defect_max=float(check.defect_max),
                        com_flight_error=float(check.com_flight_error),
                        solve_time_s=seconds, iterations=int(sol.inner_iterations),
                        accepted=accepted)


def _solve(data, task, warm, closed_form=False):
    """One multiple-shooting solve (``warm``: a converged neighbour's
    :class:`~vlwip_jax.ocp.Solution`, or ``None`` for the naive knots); cold
    and warm calls share one compilation. Returns ``(solution, seconds)``."""
    t = time.perf_counter()
    sol = jax.block_until_ready(_tasks.solve_jump_shooting(data, task, warm=warm,
                                                           closed_form=closed_form))
    return sol, time.perf_counter() - t


def _project(D, mode, n_share, bounds, min_phase):
    lo, hi = bounds
    if mode == "total":
        return n_share * np.clip(D.sum(), lo, hi)
    D = np.maximum(D, min_phase)
    total = D.sum()
    return D * (np.clip(total, lo, hi) / total)


@dataclasses.dataclass(frozen=True)
class TimingResult:
    """What :func:`optimize_jump_timing` returns.

    Attributes:
      history: every visited :class:`TimingRecord` in order (rejected trials
        included, ``accepted=False``).
      best: index of the accepted converged record of lowest cost (``None``
        if none converged).
      solution: the converged :class:`~vlwip_jax.ocp.Solution` at ``best``
        (a warm start for the final solve), or ``None``.
      closed_form: the model it was solved on (``jump_problem(closed_form=)``).
      stop: why the loop ended: ``"gradient"`` (projected gradient below
        ``grad_tol``: converged), ``"step"`` (step below ``step_tol``:
        converged), ``"steps"`` (out of steps), ``"failed"`` (no acceptable
        step after backtracking, or the first solve did not converge).
      projected_gradient: the norm of the projected gradient at ``best`` [1/s].
    """

    history: list
    best: Optional[int]
    solution: object
    stop: str
    projected_gradient: float
    closed_form: bool = False


def optimize_jump_timing(params=None, task: JumpTask = JumpTask(), mode: str = "total",
                         steps: int = 25, optimizer: Optional[optax.GradientTransformation] = None,
                         horizon: Optional[float] = None, min_phase: float = 0.05,
                         grad_tol: float = 1e-3, step_tol: float = 1e-3,
                         backtracks: int = 3, durations=None, closed_form: bool = True,
                         progress: Optional[Callable[[int, TimingRecord], None]] = None
                         ) -> TimingResult:
    """Projected gradient descent on the jump's timing.

    Args:
      params: robot parameters (default: the project's).
      task: the T3 numbers (start ``T`` = ``horizon`` or ``task.horizon``;
        bounds ``task.horizon_bounds``).
      mode: ``"total"`` (``T`` with the fixed split) or ``"phases"`` (each
        duration).
      steps: optimiser steps at most (each one solve, plus any backtracks).
      optimizer: an optax transformation on the durations [s]; default
        :func:`secant_descent` (Barzilai-Borwein, first step 0.1 s, at most
        0.3 s).
      min_phase: lower bound of each phase in ``"phases"`` mode [s].
      grad_tol: stop when the projected gradient's norm is below it [1/s]
        (``mode="total"``: ``|dJ*/dT|``).
      step_tol: stop when a step moves the durations by less [s].
      backtracks: halvings of a step whose solve fails or raises the cost.
      durations: start durations (3,) [s] instead of the split of ``horizon``
        (``mode="phases"`` only).
      closed_form: solve and differentiate the problem of
        :func:`~vlwip_jax.tasks.jump_problem` ``(closed_form=True)`` (the same
        physics to rounding, a third less to compile, 3x faster solves); the
        checks stay on the KKT model. ``False``: the KKT model's problem.
      progress: called with ``(step, record)`` after every solve.

    Returns:
      :class:`TimingResult` (unpacks as ``history, best``).
    """
    if mode not in ("total", "phases"):
        raise ValueError(f"mode must be 'total' or 'phases', got {mode!r}")
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    params = _tasks.default_params() if params is None else params
    lo, hi = task.horizon_bounds
    T0 = task.horizon if horizon is None else float(horizon)
    if not lo <= T0 <= hi:
        raise ValueError(f"horizon {T0} s outside the bounds [{lo}, {hi}] s")
    n = np.asarray(_tasks._jump_intervals(task), float)
    n_share = n / n.sum()
    opt = secant_descent() if optimizer is None else optimizer
    if durations is not None:
        if mode != "phases":
            raise ValueError("durations applies to mode='phases' only")
        D = np.asarray(durations, float)
        if D.shape != (3,) or not np.all(np.isfinite(D)) or np.any(D < min_phase) \
                or not lo <= D.sum() <= hi:
            raise ValueError(f"durations {D.tolist()} must be 3 finite values >= {min_phase} "
                             f"s with a sum in [{lo}, {hi}] s")
    else:
        D = n_share * T0
    base = _tasks.jump_data(params, task)

    def project(D):
        return _project(D, mode, n_share, (lo, hi), min_phase)

    def descent_gradient(rec):
        g = np.asarray(rec.gradient)
        if mode == "total":  # along the split
            g = n_share * float(g @ n_share) / float(n_share @ n_share)
        return g

    def projected_norm(D, g):
        return float(np.linalg.norm(project(D - g) - D))

    data = base._replace(durations=jnp.asarray(D))
    ahead = _compile_ahead(params, task, data, closed_form)
    sol, sec = _solve(data, task, None, closed_form)
    for future in ahead:
        future.result()  # done, or raises what went wrong there
    history = [_record(params, task, data, sol, sec, closed_form=closed_form)]
    if progress:
        progress(0, history[-1])
    state = opt.init(jnp.asarray(D))
    update = jax.jit(opt.update)  # one compiled call, not op-by-op dispatch
    stop, current, current_sol = "steps", 0, sol
    if not history[0].converged:
        stop = "failed"
    step = 0
    while stop == "steps" and step < steps:
        rec = history[current]
        g = descent_gradient(rec)
        if projected_norm(D, g) < grad_tol:
            stop = "gradient"
            break
        updates, state = update(jnp.asarray(g), state, jnp.asarray(D))
        trial_step = project(D + np.asarray(updates)) - D
        if np.linalg.norm(trial_step) < step_tol:
            stop = "step"
            break
        step += 1
        for attempt in range(backtracks + 1):
            D_new = D + trial_step
            data = base._replace(durations=jnp.asarray(D_new))
            new_sol, sec = _solve(data, task, current_sol, closed_form)
            # a rise below the solves' own accuracy (warm vs cold: ~1e-6 relative) is noise
            ok = bool(new_sol.converged) and float(new_sol.cost) <= rec.cost * (1 + 1e-6)
            history.append(_record(params, task, data, new_sol, sec, accepted=ok,
                                   closed_form=closed_form))
            if progress:
                progress(step, history[-1])
            if ok:
                break
            trial_step = 0.5 * trial_step
            if np.linalg.norm(trial_step) < step_tol:
                break
        if not ok:
            stop = "failed" if np.linalg.norm(trial_step) >= step_tol else "step"
            break
        D, current, current_sol = D_new, len(history) - 1, new_sol
    ok_costs = [r.cost if (r.converged and r.accepted) else np.inf for r in history]
    best = int(np.argmin(ok_costs)) if np.isfinite(min(ok_costs)) else None
    pg = (projected_norm(np.asarray(history[best].durations), descent_gradient(history[best]))
          if best is not None else float("nan"))
    return TimingResult(history, best, current_sol if best is not None else None, stop, pg,
                        closed_form)


def jump_cost_curve(params=None, task: JumpTask = JumpTask(), horizons=None,
                    progress: Optional[Callable[[int, TimingRecord], None]] = None
                    ) -> list[TimingRecord]:
    """``J*(T)`` with the 40/20/40 split on a grid of ``horizons`` [s]
    (default 1.5 .. 3.5 s): solved from ``task.horizon`` outwards, each point
    warm from its neighbour; records sorted by ``T``."""
    params = _tasks.default_params() if params is None else params
    horizons = np.linspace(1.5, 3.5, 9) if horizons is None else np.asarray(horizons, float)
    n = np.asarray(_tasks._jump_intervals(task), float)
    base = _tasks.jump_data(params, task)
    T0 = task.horizon
    data0 = base._replace(durations=jnp.asarray(n / n.sum() * T0))
    sol0, _ = _solve(data0, task, None)
    records = []
    for side in (horizons[horizons >= T0], horizons[horizons < T0][::-1]):
        sol = sol0
        for T in side:
            warm = sol if bool(sol.converged) else None
            data = base._replace(durations=jnp.asarray(n / n.sum() * T))
            sol, sec = _solve(data, task, warm)
            records.append(_record(params, task, data, sol, sec))
            if progress:
                progress(len(records), records[-1])
    return sorted(records, key=lambda r: r.horizon)
