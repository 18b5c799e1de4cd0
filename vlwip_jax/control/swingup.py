"""T2 swing-up closed loops: the plan's tracker and the MPC on the real-time
engine, both from the converged T2 plan (:mod:`vlwip_jax.tasks.swingup`).

Both plan on the reduced ground state ``y = [x, l, theta, xd, ld, thetad]``
and take the lift-off from the contact, not only from the clock: the body
counts as lifted once the observed pitch is ``liftoff_pitch`` above
``theta0``; a lift-off seen before the plan's moves the plan's lift-off to
then. While lying (the schedule's first interval on the support, no lift-off
seen) the observation is put on the support's manifold, ``theta = theta0``,
``thetad = 0`` (the gains of the lying intervals were computed there).

* **Tracking** (:func:`swingup_controller`): ``u = U_k + K_k (y - Y(tau))``
  with the plan's time-varying LQR gains, ``tau`` the plan's time (the clock,
  shifted by an early lift-off); for the plan's last ``handover`` seconds and
  after its end the balancing LQR of the jump tracker
  (:func:`vlwip_jax.control.jump.balance_gain`) at rest upright where the
  robot was at the hand-over (``x`` is free in T2; the plan's final ``x``
  is not where the simulated robot gets to: 0.6 m off with the box's inertia).
* **MPC** (:func:`swingup_mpc_controller`): a shell of
  :mod:`vlwip_jax.control.mpc_engine`: ``N`` constant knots spread over what
  is left of the lying and the free phase (:func:`vlwip_jax.tasks.swingup.
  swingup_schedule`: phases shifting with time and with the detected
  lift-off), the horizon shrinking to ``T`` and then receding at
  ``horizon_min`` (balancing at rest, the terminal goal held), re-solved at
  every step by AL-iLQR iterations from the observed state to a plan
  feasible to ``SwingUpMPCSettings.rti.tolerance`` within a budget (else the
  last converged plan's policy, a counted fallback); the first plan is the
  converged plan re-sampled (no solve in ``init``).

Measurements: ``docs/planning.md`` (T2) and ``docs/benchmarks.md``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax import tasks
from vlwip_jax.control.estimation import no_estimator
from vlwip_jax.control.jump import balance_gain
from vlwip_jax.control.mpc_engine import Plan, Schedule, Shell, realtime_mpc, resample
from vlwip_jax.controller import Controller, StepInfo, clip_to_limits
from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import S, Y, reduce_ground_state
from vlwip_jax.tasks.common import CONTROL_PERIOD, CostWeights, hold_control_value
from vlwip_jax.tasks.swingup import (SETTLE_AFTER, STILL_TOL, SUPPORT_PHASE, UPRIGHT_TOL,
                                     SwingUpMPCSettings, SwingUpTask,
                                     swingup_data, swingup_interval_dts, swingup_phase_labels,
                                     swingup_schedule, swingup_schedule_data,
                                     swingup_schedule_problem)

__all__ = ["SwingUpPlan", "LiftoffEvents", "TrackState", "swingup_plan", "swingup_controller",
           "swingup_mpc_controller", "swingup_metrics", "SwingUpMPCSettings",
           "UPRIGHT_TOL", "STILL_TOL", "SETTLE_AFTER"]

BELOW_TOL = 0.005  # rad: MuJoCo's support contact sinks ~1e-4 rad below theta0
FALLBACK_FORCE = 1.0  # N: a support contact force above this after lift-off is a fall back


class SwingUpPlan(NamedTuple):
    """A converged T2 plan (NumPy arrays).

    Attributes:
      t: (N+1,) knot times [s].
      Y: (N+1, 6) reduced states; U: (N, 2) controls; K: (N, 2, 6) gains.
      lying: (N,) bool, the interval lies on the support.
      liftoff_time: [s]; cost: the plan's effort ``J``.
      multipliers, penalties: the solver's (the MPC warm-starts from them).
    """

    t: np.ndarray
    Y: np.ndarray
    U: np.ndarray
    K: np.ndarray
    lying: np.ndarray
    liftoff_time: float
    cost: float
    multipliers: object = None
    penalties: object = None


class LiftoffEvents(NamedTuple):
    """The schedule's state (() arrays): ``t_liftoff`` [s] (the plan's, or
    when the lift-off was seen if earlier), ``lifted`` (bool, seen) and
    ``t_seen`` (when [s], ``inf`` before)."""

    t_liftoff: jax.Array
    lifted: jax.Array
    t_seen: jax.Array


class TrackState(NamedTuple):
    """The tracker's state: the lift-off ``events`` and ``x_hold`` () [m],
    the ``x`` the balancing LQR holds (the last observed before the
    hand-over: T2 leaves ``x`` free)."""

    events: LiftoffEvents
    x_hold: jax.Array


def swingup_plan(params: VLWIPParams | None = None, task: SwingUpTask = SwingUpTask(),
                 timing_steps: int = 12, progress=None) -> SwingUpPlan:
    """Solve T2: the lift-off time optimised inside ``task.liftoff_window``
    (:func:`vlwip_jax.tasks.optimize_liftoff`, ``timing_steps`` re-solves) or,
    with ``task.liftoff_time`` set, at that time (one continuation solve,
    about a minute on one core). ``RuntimeError`` if it did not converge."""
    params = default_params() if params is None else params
    task = task.validate(params)
    if task.liftoff_time is None:
        _, best = tasks.optimize_liftoff(params, task, steps=timing_steps, progress=progress)
        if best is None:
            raise RuntimeError("the T2 plan did not converge at the first lift-off time")
        data, sol = best
    else:
        data = swingup_data(params, task)
        sol = tasks.solve_swingup(data, task).solution
        if not bool(sol.converged):
            raise RuntimeError(f"the T2 plan did not converge (max violation "
                               f"{float(sol.max_violation):.2g})")
    dts = np.asarray(swingup_interval_dts(data, task))
    return SwingUpPlan(t=np.concatenate([[0.0], np.cumsum(dts)]), Y=np.asarray(sol.states),
                       U=np.asarray(sol.controls), K=np.asarray(sol.gains),
                       lying=swingup_phase_labels(task) == SUPPORT_PHASE,
                       liftoff_time=float(data.durations[0]), cost=float(sol.cost),
                       multipliers=jax.tree_util.tree_map(np.asarray, sol.multipliers),
                       penalties=jax.tree_util.tree_map(np.asarray, sol.penalties))


def _observe_liftoff(ev: LiftoffEvents, y, ok, t, theta0, liftoff_pitch) -> LiftoffEvents:
    seen = ~ev.lifted & ok & (y[Y.theta] > theta0 + liftoff_pitch)
    return LiftoffEvents(t_liftoff=jnp.where(seen, jnp.minimum(ev.t_liftoff, t), ev.t_liftoff),
                         lifted=ev.lifted | seen, t_seen=jnp.where(seen, t, ev.t_seen))


def _on_support(y, lying, theta0):
    """``y`` put on the support's manifold where ``lying``."""
    return jnp.where(lying, y.at[Y.theta].set(theta0).at[Y.thetad].set(0.0), y)


def _events0(plan: SwingUpPlan, dtype) -> LiftoffEvents:
    return LiftoffEvents(t_liftoff=jnp.asarray(plan.liftoff_time, dtype),
                         lifted=jnp.asarray(False), t_seen=jnp.asarray(jnp.inf, dtype))


def swingup_controller(params: VLWIPParams | None = None, plan: SwingUpPlan | None = None,
                       period: float = CONTROL_PERIOD["track"],
                       task: SwingUpTask = SwingUpTask(), handover: float = 0.3,
                       liftoff_pitch: float = SwingUpMPCSettings.liftoff_pitch) -> Controller:
    """The T2 plan tracker (see the module docstring).

    Args:
      params: the planner's robot parameters.
      plan: a :class:`SwingUpPlan` (default: :func:`swingup_plan`, solved here).
      period: control period [s].
      task: the swing-up task (``theta0``).
      handover: the balancing LQR takes over ``handover`` [s] before the
        plan's end; 0: at the end.
      liftoff_pitch: lift-off detection threshold above ``theta0`` [rad].
    """
    if not (isinstance(period, (int, float)) and np.isfinite(period) and period > 0):
        raise ValueError(f"period must be a positive number of seconds, got {period!r}")
    if not (np.isfinite(handover) and handover >= 0):
        raise ValueError(f"handover must be >= 0 seconds, got {handover!r}")
    params = default_params() if params is None else params
    plan = swingup_plan(params, task) if plan is None else plan
    dtype = jnp.result_type(float)
    t_k, X, U, K = (jnp.asarray(a, dtype) for a in (plan.t, plan.Y, plan.U, plan.K))
    lying = jnp.asarray(plan.lying)
    N, T, t_lo = U.shape[0], float(plan.t[-1]), float(plan.liftoff_time)
    theta0 = float(task.theta0)
    x_plan = float(plan.Y[-1, Y.x])
    K_bal = jnp.asarray(balance_gain(params, x_plan, period), dtype)  # invariant in x
    y_goal = jnp.zeros(len(Y), dtype).at[Y.l].set(float(params.l_nominal))
    u_eq = jnp.asarray(hold_control_value(params), dtype)

    def init(obs0):
        return TrackState(_events0(plan, dtype), jnp.asarray(x_plan, dtype))

    def step(state: TrackState, obs, t):
        obs, t = jnp.asarray(obs, dtype), jnp.asarray(t, dtype)
        ok = jnp.all(jnp.isfinite(obs))
        y = reduce_ground_state(obs)
        ev = _observe_liftoff(state.events, y, ok, t, theta0, liftoff_pitch)
        # an early lift-off starts the plan's free part then
        tau = jnp.where(ev.t_seen < t_lo, t_lo + (t - ev.t_seen), t)
        k = jnp.clip(jnp.searchsorted(t_k, tau, side="right") - 1, 0, N - 1)
        ref = jax.vmap(lambda c: jnp.interp(tau, t_k, c), in_axes=1)(X)
        y = _on_support(y, lying[k] & ~ev.lifted, theta0)
        e = jnp.where(ok, y - ref, 0.0)
        u_plan = U[k] + K[k] @ e
        balancing = tau >= T - handover
        x_hold = jnp.where(balancing | ~ok, state.x_hold, y[Y.x])
        u_bal = u_eq - K_bal @ jnp.where(ok, y - y_goal.at[Y.x].set(x_hold), 0.0)
        u = jnp.where(balancing, u_bal, u_plan)
        fin = jnp.all(jnp.isfinite(u))
        u = clip_to_limits(params, jnp.where(fin, u, u_eq))
        info = StepInfo(converged=jnp.asarray(True), fallback=~(ok & fin),
                        iterations=jnp.asarray(0, jnp.int32))
        return TrackState(ev, x_hold), u, info

    return Controller(init=init, step=step, period=float(period), name="track")


def _swingup_shell(params: VLWIPParams, plan: SwingUpPlan, task: SwingUpTask,
                   settings: SwingUpMPCSettings, weights: CostWeights) -> Shell:
    if plan.multipliers is None or plan.penalties is None:
        raise ValueError("the swing-up MPC needs a SwingUpPlan with multipliers and penalties "
                         "(swingup_plan returns them)")
    dtype = jnp.result_type(float)
    N = settings.intervals
    base = swingup_data(params, task, plan.liftoff_time, weights)
    T, theta0 = float(task.horizon), float(task.theta0)
    hold = jnp.asarray(hold_control_value(params), dtype)
    given = Plan(*(jnp.asarray(a, dtype) for a in (plan.t, plan.Y, plan.U, plan.K)),
                 *(jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), m)
                   for m in (plan.multipliers, plan.penalties)))
    no_gain = jnp.zeros((hold.shape[0], given.X.shape[1]), dtype)
    # the plan's ratio of free to lying steps: at t = 0 the knots are the plan's
    steps = np.diff(plan.t)
    weight = float(np.mean(steps[~plan.lying]) / np.mean(steps[plan.lying]))

    def observe(ev: LiftoffEvents, obs, t) -> LiftoffEvents:
        ok = jnp.all(jnp.isfinite(obs))
        return _observe_liftoff(ev, reduce_ground_state(obs), ok, t, theta0,
                                settings.liftoff_pitch)

    def schedule_at(ev: LiftoffEvents, t) -> Schedule:
        t_lo = jnp.where(ev.lifted, jnp.minimum(ev.t_liftoff, t), ev.t_liftoff)
        lying, dt = swingup_schedule(t, t_lo, T, N, float(settings.horizon_min), weight)
        return Schedule(t=jnp.concatenate([t[None], t + jnp.cumsum(dt)]),
                        data=swingup_schedule_data(base, lying, dt), mode=lying[0])

    def project(obs, lying0):
        y = _on_support(reduce_ground_state(obs), lying0, theta0)
        return jnp.where(jnp.all(jnp.isfinite(obs)), y, jnp.nan)

    def first_plan(y0, sched: Schedule):
        return resample(given, sched.t, hold, no_gain, True), jnp.zeros((), dtype)

    return Shell(problem=swingup_schedule_problem(N), dtype=dtype,
                 events0=_events0(plan, dtype), observe=observe, schedule=schedule_at,
                 project=project, first_plan=first_plan, hold=hold,
                 tail_gain=lambda p: p.K[-1], average_controls=True)


def swingup_mpc_controller(params: VLWIPParams | None = None, plan: SwingUpPlan | None = None,
                           period: float = CONTROL_PERIOD["mpc"],
                           task: SwingUpTask = SwingUpTask(),
                           settings: SwingUpMPCSettings = SwingUpMPCSettings(),
                           weights: CostWeights = CostWeights()) -> Controller:
    """The T2 MPC as a :class:`~vlwip_jax.controller.Controller` (see the
    module docstring); ``plan`` defaults to :func:`swingup_plan` (solved
    here). ``init(obs0)`` re-samples the plan on the first schedule (no
    solve); ``step(state, obs (10,), t)`` is the real-time step (jit it)."""
    if not (isinstance(period, (int, float)) and np.isfinite(period) and period > 0):
        raise ValueError(f"period must be a positive number of seconds, got {period!r}")
    settings = settings.validate()
    params = default_params() if params is None else params
    plan = swingup_plan(params, task) if plan is None else plan
    shell = _swingup_shell(params, plan, task, settings, weights)
    return realtime_mpc(shell, no_estimator(), settings.rti, params, period)


def swingup_metrics(t, states, params: VLWIPParams, task: SwingUpTask = SwingUpTask(),
                    support_force=None, plan_liftoff: float | None = None,
                    liftoff_pitch: float = SwingUpMPCSettings.liftoff_pitch) -> dict:
    """Outcome of a swing-up episode (JSON-ready) from its times ``t`` (S+1,)
    and true states (S+1, 10); ``support_force`` (S, 2) [N] the support
    wheels' contact force per control step where logged (C MuJoCo).

    * ``liftoff_time_s``: first time the pitch is ``liftoff_pitch`` above
      ``theta0`` (``None``: never); ``support_release_s``: where logged, the
      last control step with a support force above 1 N before it, plus one;
    * ``fell_back``: after the lift-off the pitch came back within
      ``BELOW_TOL`` of ``theta0``, or (logged) the support carried more than
      1 N again;
    * ``min_theta_minus_theta0`` (>= ``-BELOW_TOL``: never below ``theta0``);
    * ``settled``: ``|theta| < UPRIGHT_TOL`` and ``|xd| < STILL_TOL`` at
      every state from ``T + SETTLE_AFTER`` to the end (the episode must
      reach that time); ``settle_time_s``: from when on they hold;
    * ``max_wheel_lift_m``: the wheel centre's highest point above ``R_w``
      (T2 plans the wheel on the ground throughout; MuJoCo's hops show here);
    * ``success``: lifted off, never fell back, never below, settled.
    """
    t, s = np.asarray(t, float), np.asarray(states, float)
    theta0, T = float(task.theta0), float(task.horizon)
    theta, xd = s[:, S.theta], s[:, S.xd]
    up = np.flatnonzero(theta > theta0 + liftoff_pitch)
    lifted = up.size > 0
    i_lo = int(up[0]) if lifted else len(t)
    fell = bool(lifted and np.any(theta[i_lo:] < theta0 + BELOW_TOL))
    release = None
    if support_force is not None:
        fz = np.asarray(support_force, float)[:, 1]
        carried = np.flatnonzero(fz[:i_lo] > FALLBACK_FORCE)
        release = float(t[carried[-1] + 1]) if carried.size else 0.0
        fell = fell or bool(lifted and np.any(fz[i_lo:] > FALLBACK_FORCE))
    good = (np.abs(theta) < UPRIGHT_TOL) & (np.abs(xd) < STILL_TOL) & np.all(np.isfinite(s), 1)
    bad = np.flatnonzero(~good)
    settle = float(t[bad[-1] + 1]) if bad.size and bad[-1] + 1 < len(t) else (
        None if bad.size else float(t[0]))
    reaches = t[-1] >= T + SETTLE_AFTER - 1e-9
    settled = bool(reaches and settle is not None and settle <= T + SETTLE_AFTER + 1e-9)
    min_below = float(np.min(theta) - theta0)
    final = s[-1]
    return {"success": bool(lifted and not fell and min_below >= -BELOW_TOL and settled),
            "lifted_off": bool(lifted),
            "liftoff_time_s": float(t[i_lo]) if lifted else None,
            "support_release_s": release,
            "plan_liftoff_time_s": None if plan_liftoff is None else float(plan_liftoff),
            "fell_back": fell, "min_theta_minus_theta0": min_below, "settled": settled,
            "settle_time_s": settle, "final_theta": float(final[S.theta]),
            "final_xd": float(final[S.xd]), "final_l": float(final[S.l]),
            "max_theta": float(np.max(theta)), "theta0": theta0, "horizon_s": T,
            "max_wheel_lift_m": float(np.max(s[:, S.z]) - float(params.R_w)),
            "success_rule": (f"lifted off, never back on the support, theta >= theta0 - "
                             f"{BELOW_TOL:g}, |theta| < {UPRIGHT_TOL:g} rad and |xd| < "
                             f"{STILL_TOL:g} m/s from T + {SETTLE_AFTER:g} s to the end")}
