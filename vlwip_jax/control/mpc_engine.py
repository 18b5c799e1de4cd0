"""One real-time MPC engine; the task MPCs are thin shells over it.

A control step is one pure function of ``(state, observation, t)`` (jit- and
vmap-able, a :class:`~vlwip_jax.controller.Controller`):

1. **schedule**: the shell updates its events from the observation (e.g. a
   detected touchdown) and gives the knot times ``t_k`` (N+1,) and the
   problem data at ``t``;
2. **warm start**: the previous plan re-sampled at the new knots
   (:func:`resample`: controls, gains, stage multipliers and penalties of
   the old interval holding each new knot; states interpolated; past its end
   the shell's hold control and tail gain);
3. **estimate**: the observation projected into planner coordinates by the
   shell, fused by the :class:`~vlwip_jax.control.estimation.Estimator`
   (which may also fuse the readings between steps, ``Controller.sense``);
   the warm plan's start state where the estimate is not finite;
4. **solve**: :func:`vlwip_jax.ocp.realtime.rti_solve` from the warm plan's
   feedback rollout: a fixed number of AL-iLQR iterations (real-time
   iteration, Diehl et al. 2005: a fixed cost per step) or, with
   ``RTISettings.tolerance``, iterations until the plan is feasible to that
   tolerance within a budget;
5. **accept or fall back**: the fresh first control if the reading, the
   plan and the control are finite and the plan's violation is at most
   ``fallback_violation`` (and ``tolerance``, where given: a plan that did
   not converge within its budget is never applied); else the warm plan's
   feedback policy at ``t``,
   ``U_0 + K_0 (x - X_0)`` (no feedback on a non-finite reading; the hold
   control if even that is not finite). Never a NaN; a fallback keeps the
   warm plan and is counted (``StepInfo.fallback``, ``MPCState.fallbacks``).

A new task's MPC is a :class:`Shell` -- its problem, a schedule, a state
projection, the first plan -- plus an estimator and :class:`RTISettings`,
passed to :func:`realtime_mpc`. A swing-up shell, say: the swing-up problem
on the full state, T1's shrinking-horizon schedule, a projection that puts
the reading on the model's manifold with
:func:`~vlwip_jax.control.estimation.no_estimator`, and a full solve as the
first plan (``_drive_shell`` in :mod:`vlwip_jax.control.mpc` and
``_jump_shell`` in :mod:`vlwip_jax.control.jump_mpc` are complete shells).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.control.estimation import Estimate, Estimator
from vlwip_jax.controller import Controller, StepInfo, clip_to_limits
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.model.state import S
from vlwip_jax.ocp.problem import Multipliers, Problem
from vlwip_jax.ocp.pytree import all_finite
from vlwip_jax.ocp.realtime import RTISettings, rti_solve

__all__ = ["Plan", "Schedule", "Shell", "RTISettings", "MPCState", "resample", "graded_knots",
           "realtime_mpc"]

class Plan(NamedTuple):
    """A plan on its knots: the MPC's warm start (``N`` intervals, state
    dimension ``n``, ``m`` controls).

    Attributes:
      t: (N+1,) absolute knot times [s].
      X: (N+1, n) states; U: (N, m) controls (zero-order hold); K: (N, m, n)
        feedback gains.
      multipliers, penalties: the augmented Lagrangian's, per constraint row
        (stage rows per interval).
    """

    t: jax.Array
    X: jax.Array
    U: jax.Array
    K: jax.Array
    multipliers: Multipliers
    penalties: Multipliers


class Schedule(NamedTuple):
    """The plan's grid at one control step: ``t`` (N+1,) knot times [s],
    ``data`` the problem data, ``mode`` what the projection needs to know of
    the schedule (e.g. the first interval's phase; any pytree or ``None``)."""

    t: jax.Array
    data: Any
    mode: Any


class Shell(NamedTuple):
    """What a task supplies to the engine.

    Attributes:
      problem: the planner's :class:`~vlwip_jax.ocp.problem.Problem` (N, n, m).
      dtype: the float type of the plan and of the problem data.
      events0: the schedule's state at the start (a pytree; ``()`` if none).
      observe: ``(events, obs (10,), t) -> events``: e.g. contact detection.
      schedule: ``(events, t) -> Schedule`` at time ``t`` [s].
      project: ``(obs (10,), mode) -> z (n,)``: the observation in planner
        coordinates (non-finite where the reading is not usable).
      first_plan: ``(x0 (n,), Schedule) -> (Plan, violation ())``: the plan
        ``init`` starts from (a full solve, or a given plan re-sampled).
      hold: (m,) the control held past a plan's end and when nothing else is
        finite (the static equilibrium).
      tail_gain: ``Plan -> (m, n)``: the feedback gain past its end.
      average_controls: re-sample the controls as their time average over
        each new interval (:func:`resample`), not the held one at its start.
    """

    problem: Problem
    dtype: Any
    events0: Any
    observe: Callable
    schedule: Callable
    project: Callable
    first_plan: Callable
    hold: Any
    tail_gain: Callable
    average_controls: bool = False


class MPCState(NamedTuple):
    """The engine's state between steps (a pytree; leading batch axes under vmap).

    Attributes:
      plan: the current :class:`Plan` (the next step's warm start).
      estimate: the estimator's :class:`~vlwip_jax.control.estimation.Estimate`
        (``y``: the start state of the last plan).
      events: the shell's schedule state (e.g. detected contacts).
      fallbacks, steps: () int32 counters.
      violation: () largest constraint violation of the last fresh plan
        (accepted or not; ``inf`` if not finite).
      trusted: with ``RTISettings.tolerance``, the last plan that converged
        (its feedback policy is the fallback; ``plan`` is then the latest
        finite iterate, which the next step goes on from); else ``None``
        (``plan`` is both).
    """

    plan: Plan
    estimate: Estimate
    events: Any
    fallbacks: jax.Array
    steps: jax.Array
    violation: jax.Array
    trusted: Plan | None = None

    # the plan's and the estimate's fields, by their old names
    t_knots = property(lambda self: self.plan.t)
    X = property(lambda self: self.plan.X)
    U = property(lambda self: self.plan.U)
    K = property(lambda self: self.plan.K)
    multipliers = property(lambda self: self.plan.multipliers)
    penalties = property(lambda self: self.plan.penalties)
    t_plan = property(lambda self: self.plan.t[..., 0], doc="() start time of the plan [s]")
    dt = property(lambda self: self.plan.t[..., 1] - self.plan.t[..., 0],
                  doc="() its first interval [s]")
    y_est = property(lambda self: self.estimate.y)
    P_est = property(lambda self: self.estimate.P)
    t_est = property(lambda self: self.estimate.t)
    u_prev = property(lambda self: self.estimate.u_prev)


def resample(plan: Plan, t_new: jax.Array, u_tail: jax.Array, K_tail: jax.Array,
             average_controls: bool = False) -> Plan:
    """``plan`` on the knots ``t_new`` (N+1,) [s]: each new interval takes the
    controls, gains and stage multipliers/penalties of the old interval that
    contains its start (``u_tail`` (m,) and ``K_tail`` (m, n) past the old
    end); states linearly interpolated (held past the ends); terminal
    multipliers kept. ``average_controls``: each new control is instead the
    time average of the old (zero-order-hold) controls over its interval, so
    that the impulse of the controls is kept when the knots shift by less
    than an interval (what an aggressive, bang-bang-like plan needs: the
    swing-up's lift-off)."""
    N = plan.U.shape[0]
    starts = t_new[:-1]
    j = jnp.clip(jnp.searchsorted(plan.t, starts + 1e-9, side="right") - 1, 0, N - 1)
    past = starts >= plan.t[-1]
    U = jnp.where(past[:, None], u_tail[None, :], plan.U[j])
    if average_controls:
        # the integral of the held controls, piecewise linear in t; u_tail past the end
        impulse = jnp.concatenate([jnp.zeros_like(plan.U[:1]),
                                   jnp.cumsum(plan.U * jnp.diff(plan.t)[:, None], axis=0)])
        inside = jnp.clip(t_new, plan.t[0], plan.t[-1])
        at = jax.vmap(lambda c: jnp.interp(inside, plan.t, c), in_axes=1, out_axes=1)(impulse)
        at = at + (t_new - inside)[:, None] * u_tail[None, :]
        U = jnp.diff(at, axis=0) / jnp.maximum(jnp.diff(t_new), 1e-12)[:, None]
    K = jnp.where(past[:, None, None], K_tail[None], plan.K[j])
    X = jax.vmap(lambda c: jnp.interp(t_new, plan.t, c), in_axes=1, out_axes=1)(plan.X)

    def per_interval(m: Multipliers) -> Multipliers:
        return m._replace(stage_ineq=m.stage_ineq[j], stage_eq=m.stage_eq[j])

    return Plan(t_new, X, U, K, per_interval(plan.multipliers), per_interval(plan.penalties))


def graded_knots(t0: jax.Array, horizon: jax.Array, intervals: int,
                 grading: float) -> jax.Array:
    """``intervals + 1`` knot times [s] from ``t0`` over ``horizon``, denser at
    the start: ``t_k = t0 + H ((1 - c) s + c s^2)``, ``s = k / N``, ``c =
    grading`` in ``[0, 1)`` (0: uniform). The intervals grow linearly, from
    about ``(1 - c) H / N`` to ``(1 + c) H / N``: the first knots resolve what
    the next control steps do, the last ones only have to reach the goal."""
    if not 0.0 <= grading < 1.0:
        raise ValueError(f"grading must be in [0, 1), got {grading!r}")
    s = jnp.arange(intervals + 1, dtype=jnp.result_type(t0)) / intervals
    return t0 + horizon * ((1.0 - grading) * s + grading * s * s)


def _where(c, a, b):
    return jax.tree_util.tree_map(lambda x, y: jnp.where(c, x, y), a, b)


def _fallback_limit(settings: RTISettings) -> float:
    if settings.tolerance is None:
        return settings.fallback_violation
    return min(settings.fallback_violation, settings.tolerance)


def realtime_mpc(shell: Shell, estimator: Estimator, settings: RTISettings,
                 params: VLWIPParams, period: float, name: str = "mpc") -> Controller:
    """The MPC of ``shell`` as a :class:`~vlwip_jax.controller.Controller`
    with control period ``period`` [s] (see the module docstring); ``params``
    sets the actuator limits the control is clipped to. ``init(obs0 (10,))``
    builds the first plan (the shell's ``first_plan``); ``step`` is the
    real-time step (jit it once); ``sense`` exists if the estimator senses."""
    settings = settings.validate()
    if not (isinstance(period, (int, float)) and np.isfinite(period) and period > 0):
        raise ValueError(f"period must be a positive number of seconds, got {period!r}")
    problem, dtype = shell.problem, shell.dtype
    hold = jnp.asarray(shell.hold, dtype)
    fallback_limit = _fallback_limit(settings)

    def init(obs0) -> MPCState:
        obs0 = jnp.asarray(obs0, dtype)
        if obs0.shape != (len(S),):
            raise ValueError(f"obs0 must be the state [q, qd] ({len(S)},), got shape "
                             f"{obs0.shape}")
        sched = shell.schedule(shell.events0, jnp.zeros((), dtype))
        estimate = estimator.start(shell.project(obs0, sched.mode), hold)
        plan, violation = shell.first_plan(estimate.y, sched)
        plan = plan._replace(penalties=jax.tree_util.tree_map(
            lambda m: jnp.maximum(m, settings.penalty_min), plan.penalties))
        zero = jnp.zeros((), jnp.int32)
        return MPCState(plan=plan, estimate=estimate._replace(u_prev=plan.U[0]),
                        events=shell.events0, fallbacks=zero, steps=zero,
                        violation=jnp.asarray(violation, dtype),
                        trusted=None if settings.tolerance is None else plan)

    def sense(state: MPCState, obs, t) -> MPCState:
        obs, t = jnp.asarray(obs, dtype), jnp.asarray(t, dtype)
        mode = shell.schedule(state.events, t).mode
        estimate = estimator.update(state.estimate, shell.project(obs, mode), t,
                                    jnp.asarray(False))
        return state._replace(estimate=estimate)

    def step(state: MPCState, obs, t):
        obs, t = jnp.asarray(obs, dtype), jnp.asarray(t, dtype)
        events = shell.observe(state.events, obs, t)
        sched = shell.schedule(events, t)
        warm = resample(state.plan, sched.t, hold, shell.tail_gain(state.plan),
                        shell.average_controls)
        z = shell.project(obs, sched.mode)
        reading_ok = all_finite(z)
        estimate = estimator.update(state.estimate, z, t, state.steps == 0)
        x0 = jnp.where(all_finite(estimate.y), estimate.y, warm.X[0])
        if settings.anchor_start:
            warm = warm._replace(X=warm.X.at[0].set(x0))
        res = rti_solve(problem, x0, warm.U, warm.multipliers, warm.penalties, sched.data,
                        iterations=settings.iterations, tolerance=settings.tolerance,
                        stationarity=settings.stationarity,
                        alphas=settings.alphas, X_warm=warm.X, K_warm=warm.K,
                        reg=settings.reg,
                        update_multipliers=settings.multiplier_update != "never",
                        multiplier_gate=(settings.multiplier_gate
                                         if settings.multiplier_update == "gated" else np.inf),
                        multiplier_max=settings.multiplier_bound,
                        violation_from_knot=settings.violation_from_knot,
                        start=settings.start, full_step_first=settings.full_step_first)
        violation = res.max_violation
        u_fresh = res.controls[0]
        usable = reading_ok & res.finite & all_finite(u_fresh)
        good = usable & (violation <= fallback_limit)
        if state.trusted is None:
            ref = warm
        else:  # the last converged plan's policy at t, not the unconverged iterate's
            ref = resample(state.trusted, sched.t[:2], hold, shell.tail_gain(state.trusted))
            if settings.anchor_start:
                ref = ref._replace(X=ref.X.at[0].set(x0))
        u_fallback = ref.U[0] + jnp.where(reading_ok, ref.K[0] @ (x0 - ref.X[0]), 0.0)
        u_fallback = jnp.where(all_finite(u_fallback), u_fallback, hold)
        u = clip_to_limits(params, jnp.where(good, u_fresh, u_fallback))
        fresh = Plan(sched.t, res.states, res.controls, res.gains, res.multipliers,
                     warm.penalties)
        if state.trusted is None:
            plan, trusted = _where(good, fresh, warm), None
        else:
            plan, trusted = _where(usable, fresh, warm), _where(good, fresh, state.trusted)
        new = MPCState(plan=plan, trusted=trusted,
                       estimate=estimate._replace(y=x0, u_prev=u,
                                                  rejected=jnp.zeros((), jnp.int32)),
                       events=events,
                       fallbacks=state.fallbacks + (~good).astype(jnp.int32),
                       steps=state.steps + 1,
                       violation=jnp.where(jnp.isfinite(violation), violation, jnp.inf))
        info = StepInfo(converged=good & (violation <= settings.converged_violation),
                        fallback=~good,
                        iterations=res.iterations,
                        rejected=jnp.asarray(estimate.rejected, jnp.int32))
        return new, u, info

    return Controller(init=init, step=step, period=float(period), name=name,
                      sense=sense if estimator.senses else None)
