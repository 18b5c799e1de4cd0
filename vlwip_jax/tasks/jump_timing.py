"""Timing of the jump by gradient: ``dJ*/dT`` and an optax loop over it.

The phase durations ``D = [T_pre, T_flight, T_post]`` [s] are data of the T3
problem (:class:`~vlwip_jax.tasks.JumpData`), so the derivative of the
optimal cost with respect to them is the envelope-theorem gradient of
:func:`vlwip_jax.ocp.sensitivity.value_gradient` at a converged plan: one
reverse pass, no re-solve. :func:`optimize_jump_timing` runs gradient
descent (any optax transformation) on

* ``mode="total"``: the total time ``T``, split 40/20/40 as the paper did
  (``D = T n / sum(n)``, ``dJ*/dT = dJ*/dD . n / sum(n)``), within the
  task's ``[0.3, 5]`` s; or
* ``mode="phases"``: each phase's duration on its own (the switching times the
  paper fixed by hand), each at least ``min_phase`` and the total within the
  same bounds.

Every visited point is re-solved warm from the previous one (a short
continuation walk) and checked independently (``defect_max``,
``com_flight_error`` of :func:`vlwip_jax.tasks.checks.check_plan`), so that
the descent cannot run into a region where the plan exploits its grid
unnoticed: every record carries both numbers.

The outer loop is a Python loop over optimiser steps (each step is one
jitted solve, compiled once).
"""

from __future__ import annotations

import time
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
import optax

from vlwip_jax.tasks import checks as _checks
from vlwip_jax.tasks import jump as _tasks
from vlwip_jax.ocp.sensitivity import value_gradient
from vlwip_jax.tasks import JumpTask

__all__ = ["TimingRecord", "jump_duration_gradient", "optimize_jump_timing",
           "jump_cost_curve"]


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


def jump_duration_gradient(data: _tasks.JumpData, solution) -> jax.Array:
    """``dJ*/dD`` (3,) [1/s] at a converged T3 ``solution`` on ``data``."""
    s0 = _tasks._start_state10(data.params)
    _, g = value_gradient(_tasks.jump_problem(), s0, solution, data)
    return g.durations


_gradient_jit = jax.jit(jump_duration_gradient)


def _record(params, task, data, result, seconds) -> TimingRecord:
    sol = result.solution
    ok = bool(sol.converged)
    dur = np.asarray(data.durations, float)
    grad = np.asarray(_gradient_jit(data, sol)) if ok else np.full(3, np.nan)
    check = _checks.check_plan(params, np.asarray(sol.states), np.asarray(sol.controls),
                               _tasks.jump_phase_labels(task) == 1,
                               np.asarray(_tasks.jump_interval_dts(data, task)),
                               x_goal=float(data.x_goal), gap=tuple(np.asarray(data.gap)),
                               z_max=float(data.z_max))
    return TimingRecord(durations=tuple(dur.tolist()), horizon=float(dur.sum()),
                        cost=float(sol.cost) if ok else float("nan"),
                        gradient=tuple(grad.tolist()), converged=ok,
                        max_violation=float(sol.max_violation),
                        defect_max=float(check.defect_max),
                        com_flight_error=float(check.com_flight_error),
                        solve_time_s=seconds)


def _solve(data, task, warm):
    t = time.perf_counter()
    # not wrapped in another jit: solve_jump's inner solve_continuation takes the
    # warm start as data, so cold and warm calls share one compilation
    res = jax.block_until_ready(_tasks.solve_jump(data, task, warm=warm))
    return res, time.perf_counter() - t


def _project(D, mode, n_share, bounds, min_phase):
    lo, hi = bounds
    if mode == "total":
        return n_share * np.clip(D.sum(), lo, hi)
    D = np.maximum(D, min_phase)
    total = D.sum()
    return D * (np.clip(total, lo, hi) / total)


def optimize_jump_timing(params=None, task: JumpTask = JumpTask(), mode: str = "total",
                         steps: int = 25, optimizer: Optional[optax.GradientTransformation] = None,
                         horizon: Optional[float] = None, min_phase: float = 0.05,
                         grad_tol: float = 1e-4,
                         progress: Optional[Callable[[int, TimingRecord], None]] = None
                         ) -> tuple[list[TimingRecord], Optional[int]]:
    """Gradient descent on the jump's timing.

    Args:
      params: robot parameters (default: the project's).
      task: the T3 numbers (start ``T`` = ``horizon`` or ``task.horizon``;
        bounds ``task.horizon_bounds``).
      mode: ``"total"`` (``T`` with the fixed split) or ``"phases"`` (each
        duration).
      steps: optimiser steps (each one solve).
      optimizer: an optax transformation on the durations [s]; default
        ``optax.adam(0.1)`` (steps of about 0.1 s at first).
      min_phase: lower bound of each phase in ``"phases"`` mode [s].
      grad_tol: stop when the projected gradient's norm is below it [1/s].
      progress: called with ``(step, record)`` after every solve.

    Returns:
      ``(history, best)``: every visited :class:`TimingRecord` in order, and
      the index of the converged record of lowest cost (``None`` if none
      converged).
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
    opt = optax.adam(0.1) if optimizer is None else optimizer
    D = n_share * T0
    base = _tasks.jump_data(params, task)
    data = base._replace(durations=jnp.asarray(D))
    res, sec = _solve(data, task, None)
    history = [_record(params, task, data, res, sec)]
    if progress:
        progress(0, history[-1])
    state = opt.init(jnp.asarray(D))
    for step in range(1, steps + 1):
        rec = history[-1]
        if not rec.converged:
            break
        g = np.asarray(rec.gradient)
        if mode == "total":
            g = n_share * float(g @ n_share) / float(n_share @ n_share)  # along the split
        updates, state = opt.update(jnp.asarray(g), state, jnp.asarray(D))
        D_new = _project(np.asarray(D) + np.asarray(updates), mode, n_share, (lo, hi), min_phase)
        moved = np.linalg.norm(D_new - D)
        if np.linalg.norm(g) < grad_tol or moved < 1e-6:
            break
        prev = (data, res.solution.controls)
        D = D_new
        data = base._replace(durations=jnp.asarray(D))
        res, sec = _solve(data, task, prev)
        history.append(_record(params, task, data, res, sec))
        if progress:
            progress(step, history[-1])
    costs = [r.cost if r.converged else np.inf for r in history]
    best = int(np.argmin(costs)) if np.isfinite(min(costs)) else None
    return history, best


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
    res0, _ = _solve(data0, task, None)
    records = []
    for side in (horizons[horizons >= T0], horizons[horizons < T0][::-1]):
        data, res = data0, res0
        for T in side:
            warm = (data, res.solution.controls) if bool(res.solution.converged) else None
            data = base._replace(durations=jnp.asarray(n / n.sum() * T))
            res, sec = _solve(data, task, warm)
            records.append(_record(params, task, data, res, sec))
            if progress:
                progress(len(records), records[-1])
    return sorted(records, key=lambda r: r.horizon)
