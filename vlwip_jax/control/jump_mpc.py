"""The T3 jump MPC as a shell of the real-time engine: constant knots,
shifting phase limits (paper Sec. III-B: "we maintain the ratio of pre /
flight / post phases by shifting the limits of the problem while keeping N
the same").

The shell keeps the converged plan's *absolute* phase schedule (take-off
``t_to``, touchdown ``t_td``, end ``T``) and at time ``t`` spreads its ``N``
knots over what is left of each phase (:func:`schedule`): the plan's
40 / 20 / 40 split scaled to ``N`` (20 / 10 / 20 for the default 50) at
``t = 0``, fewer pre-take-off knots as the take-off nears, none once in the
air; after ``T`` the post-touchdown phase recedes at ``post_min`` (balancing
at the goal). The schedule is data of one compiled problem
(:func:`vlwip_jax.tasks.jump.fast_jump_schedule_problem`).

The schedule follows the contact, not only the clock: the take-off stays on
the plan's clock (the leg push commands it; with noise on ``z`` an early
"lift" is mostly noise), a touchdown detected before ``t_td`` starts the
post-touchdown phase then, and a wheel still in the air at ``t_td`` extends
the flight by one control period at a time. The state projection puts the
observation on the current phase's manifold (``phi = x / R_w``; on the
ground the template's plastic touchdown impulse, which removes the wheel's
vertical speed and slip right after a touchdown). No estimator. Lift and
touchdown are seen above the ground height learnt from the readings
(:mod:`vlwip_jax.control.touchdown`), not the model's radius. Each step
iterates to a plan feasible to ``JumpMPCSettings.rti.tolerance`` within a
budget (a PHR multiplier update whenever an inner problem is solved); a
step whose budget runs out applies the last converged plan's feedback
policy and counts as a fallback (:mod:`vlwip_jax.control.mpc_engine`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.control.estimation import no_estimator
from vlwip_jax.control.jump import JumpPlan, jump_plan
from vlwip_jax.control.touchdown import ContactTrack, contact_start, contact_update
from vlwip_jax.control.mpc_engine import (MPCState, Plan, Schedule, Shell,
                                          realtime_mpc, resample)
from vlwip_jax.controller import Controller
from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.reduced import touchdown_impact
from vlwip_jax.model.state import S
from vlwip_jax.tasks.common import CONTROL_PERIOD, CostWeights, hold_control_value
from vlwip_jax.tasks.jump import (JumpTask, fast_jump_schedule_problem, jump_data,
                                  jump_schedule_data)
from vlwip_jax.tasks.jump_closed_loop import JumpMPCSettings

__all__ = ["JumpMPCSettings", "JumpMPCState", "ContactEvents", "schedule",
           "jump_mpc_controller"]

JumpMPCState = MPCState  # the engine's state; ``events`` is a :class:`ContactEvents`


class ContactEvents(NamedTuple):
    """The jump shell's schedule state (() arrays).

    Attributes:
      t_to, t_td: the schedule's take-off and touchdown times [s].
      contact: the lift/touchdown detector's
        :class:`~vlwip_jax.control.touchdown.ContactTrack` (the ground height
        learnt from the readings, not the model's radius).
    """

    t_to: jax.Array
    t_td: jax.Array
    contact: ContactTrack

    airborne = property(lambda self: self.contact.airborne, doc="() the wheel was seen in the air")
    landed = property(lambda self: self.contact.landed, doc="() it has landed since")
    t_air = property(lambda self: self.contact.t_air, doc="() when it was first seen in the air")


def schedule(t, t_to, t_td, T, intervals: int, post_min: float):
    """Spread ``intervals`` knots over the time left in each phase.

    Args:
      t: now [s]; t_to, t_td, T: take-off, touchdown and end times [s].
      intervals: ``N`` (static).
      post_min: shortest post-touchdown horizon [s].

    Returns:
      ``(phase (N,) int32, dt (N,) [s])``: each phase that has time left gets
      at least one knot and about ``N`` times its share of the time left; the
      post-touchdown phase always gets at least one knot and ``max(T - t,
      post_min)`` (from its start) of time.
    """
    N = intervals
    r_pre = jnp.maximum(t_to - t, 0.0)
    r_fl = jnp.maximum(t_td - jnp.maximum(t, t_to), 0.0)
    r_post = jnp.maximum(T - jnp.maximum(t, t_td), post_min)
    total = r_pre + r_fl + r_post
    eps = 1e-9
    n_pre = jnp.round(N * r_pre / total)
    n_pre = jnp.where(r_pre > eps, jnp.clip(n_pre, 1, N - 2), 0)
    n_fl = jnp.round(N * r_fl / total)
    n_fl = jnp.where(r_fl > eps, jnp.clip(n_fl, 1, N - 1 - n_pre), 0)
    b1, b2 = n_pre, n_pre + n_fl
    k = jnp.arange(N)
    phase = jnp.where(k < b1, 0, jnp.where(k < b2, 1, 2)).astype(jnp.int32)
    steps = jnp.stack([r_pre / jnp.maximum(n_pre, 1), r_fl / jnp.maximum(n_fl, 1),
                       r_post / jnp.maximum(N - b2, 1)])
    return phase, steps[phase]


def _jump_shell(params: VLWIPParams, plan: JumpPlan, period: float, task: JumpTask,
                settings: JumpMPCSettings, weights: CostWeights) -> Shell:
    if plan.multipliers is None or plan.penalties is None:
        raise ValueError("the jump MPC needs a JumpPlan with multipliers and penalties "
                         "(vlwip_jax.control.jump.jump_plan returns them)")
    dtype = jnp.result_type(float)
    N = settings.intervals
    base = jump_data(params, task, weights)
    phase_plan = np.asarray(plan.phase)
    t_plan = np.asarray(plan.t, float)
    t_to0 = float(t_plan[int(np.argmax(phase_plan == 1))])
    t_td0 = float(t_plan[int(np.argmax(phase_plan == 2))])
    T = float(t_plan[-1])
    R = float(params.R_w)
    hold = jnp.asarray(hold_control_value(params), dtype)
    contact = settings.contact()
    given = Plan(*(jnp.asarray(a, dtype) for a in (t_plan, plan.X, plan.U, plan.K)),
                 *(jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), m)
                   for m in (plan.multipliers, plan.penalties)))
    n_state = given.X.shape[1]
    no_gain = jnp.zeros((hold.shape[0], n_state), dtype)
    events0 = ContactEvents(t_to=jnp.asarray(t_to0, dtype), t_td=jnp.asarray(t_td0, dtype),
                            contact=contact_start(R, dtype))

    def observe(ev: ContactEvents, obs, t) -> ContactEvents:
        track, _, touch = contact_update(contact, ev.contact, obs, t, ev.t_to)
        t_td = jnp.where(touch, jnp.minimum(ev.t_td, t), ev.t_td)
        # still in the air when the schedule says landed: one more period of flight
        late = track.airborne & ~track.landed & (t + 0.5 * period >= t_td)
        t_td = jnp.where(late, t + period, t_td)
        return ContactEvents(ev.t_to, t_td, track)

    def schedule_at(ev: ContactEvents, t) -> Schedule:
        phase, dt = schedule(t, ev.t_to, ev.t_td, T, N, float(settings.post_min))
        return Schedule(t=jnp.concatenate([t[None], t + jnp.cumsum(dt)]),
                        data=jump_schedule_data(base, phase, dt), mode=phase[0] != 1)

    def project(obs, ground):
        s = obs.at[S.phi].set(obs[S.x] / R)  # the wheel angle does not enter the dynamics
        s_ground, _ = touchdown_impact(params, s.at[S.z].set(R))
        s = jnp.where(ground, s_ground, s)
        return jnp.where(jnp.all(jnp.isfinite(obs)), s, jnp.nan)

    def first_plan(x0, sched: Schedule):
        return resample(given, sched.t, hold, no_gain), jnp.zeros((), dtype)

    return Shell(problem=fast_jump_schedule_problem(N), dtype=dtype, events0=events0,
                 observe=observe, schedule=schedule_at, project=project,
                 first_plan=first_plan, hold=hold, tail_gain=lambda p: no_gain)


def jump_mpc_controller(params: VLWIPParams | None = None, plan: JumpPlan | None = None,
                        period: float = CONTROL_PERIOD["mpc"], task: JumpTask = JumpTask(),
                        settings: JumpMPCSettings = JumpMPCSettings(),
                        weights: CostWeights = CostWeights()) -> Controller:
    """The T3 MPC as a :class:`~vlwip_jax.controller.Controller`.

    Args:
      params: the planner's robot parameters (the template model).
      plan: the converged T3 plan with its multipliers (default:
        :func:`vlwip_jax.control.jump.jump_plan`, solved here: about a minute).
      period: control period [s] (zero-order hold between steps).
      task: the jump task (gap, goal).
      settings: :class:`~vlwip_jax.tasks.jump_closed_loop.JumpMPCSettings`.
      weights: the minimum-energy cost weights.

    ``init(obs0)`` returns the plan re-sampled on the first schedule (no
    solve); ``step(state, obs (10,), t)`` is the real-time step (jit it once).
    """
    if not (isinstance(period, (int, float)) and np.isfinite(period) and period > 0):
        raise ValueError(f"period must be a positive number of seconds, got {period!r}")
    settings = settings.validate()
    params = default_params() if params is None else params
    plan = jump_plan(params, task) if plan is None else plan
    shell = _jump_shell(params, plan, float(period), task, settings, weights)
    return realtime_mpc(shell, no_estimator(), settings.rti, params, period)
