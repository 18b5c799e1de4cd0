"""Receding-horizon MPC for the T3 jump: constant knots, shifting phase limits.

Paper Sec. III-B: at every control step the planner re-solves the jump from
the observed state, applies the first control and recedes the horizon by the
elapsed time; "we maintain the ratio of pre / flight / post phases by
shifting the limits of the problem while keeping N the same".

This controller keeps the *absolute* phase schedule of the converged plan
(take-off ``t_to``, touchdown ``t_td``, end ``T``; ``solve_jump``, 0.92 /
1.38 / 2.3 s by default) and at time ``t`` spreads its constant ``N`` knots
over what is left of each phase, in proportion to the time left
(:func:`schedule`): 40 / 20 / 40 at ``t = 0``, then fewer pre-take-off knots
as the take-off nears, none once the wheel is in the air; after ``T`` the
post-touchdown phase keeps a receding ``post_min`` [s] so that it goes on
balancing at the goal. The schedule is data of one compiled problem
(:func:`vlwip_jax.tasks.jump_schedule_problem`): the phase limits shift,
the compile stays.

The schedule follows the contact, not only the clock (as the plan tracker
:mod:`vlwip_jax.control.jump` does): the take-off stays on the plan's clock
(the leg push commands it), but a touchdown detected before ``t_td`` starts
the post-touchdown phase then, and a wheel still in the air at ``t_td``
extends the flight by one control period at a time.

Each step (one jitted function of ``(state, observation, t)``):

1. the observation is put on the model's manifold of the current phase (on
   the ground ``z = R_w``, ``zd = 0``, ``phid = xd / R_w``; ``phi = x / R_w``
   always: the wheel angle does not enter the dynamics);
2. the previous plan, kept in absolute time, is re-sampled onto the new
   knot times (controls, gains, multipliers and penalties by the interval
   that contains the new knot; states interpolated) -- the warm start "shifted
   by one step" on a grid that has moved;
3. :func:`vlwip_jax.ocp.realtime.rti_solve`: ``iterations`` real-time
   iterations of the augmented-Lagrangian iLQR from the warm plan's feedback
   rollout, one PHR multiplier update;
4. the first control is applied if everything is finite, else the warm
   plan's feedback control (``U_0 + K_0 (s - X_0)``; counted as a fallback);
   never a NaN.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.controller import Controller, StepInfo, clip_to_limits
from vlwip_jax.control.jump import JumpPlan, jump_plan
from vlwip_jax.ocp.problem import Multipliers
from vlwip_jax.model.reduced import touchdown_impact as impact
from vlwip_jax.ocp.realtime import DEFAULT_ALPHAS, rti_solve
from vlwip_jax.tasks.jump import fast_jump_schedule_problem
from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.tasks import CostWeights, JumpTask

__all__ = ["JumpMPCSettings", "JumpMPCState", "schedule", "jump_mpc_controller"]


@dataclasses.dataclass(frozen=True)
class JumpMPCSettings:
    """Settings of :func:`jump_mpc_controller`.

    Attributes:
      intervals: the constant number of knots ``N`` of every re-solve.
      iterations: real-time iLQR iterations per control step.
      alphas: line-search step sizes tried in parallel.
      reg: regularisation added to ``Q_uu``.
      post_min: shortest post-touchdown horizon [s] (after ``T`` the horizon
        recedes at this length: balancing at the goal).
      penalty_min: floor of every penalty taken from the initial plan.
      airborne_height, contact_height: contact detection thresholds on
        ``z - R_w`` [m] (as :func:`vlwip_jax.control.jump.jump_controller`).
      takeoff_window: the wheel counts as airborne only from this long [s]
        before the scheduled take-off.
      min_flight: touchdown is detected only this long [s] after the wheel
        was first seen airborne.
      update_multipliers: one PHR multiplier update per step (else the
        initial plan's multipliers, re-sampled in time, are kept).
    """

    intervals: int = 100
    iterations: int = 1
    alphas: tuple[float, ...] = DEFAULT_ALPHAS
    reg: float = 1e-6
    post_min: float = 1.0
    penalty_min: float = 1.0
    airborne_height: float = 0.02
    contact_height: float = 0.005
    takeoff_window: float = 0.1
    min_flight: float = 0.2
    update_multipliers: bool = True

    def validate(self) -> "JumpMPCSettings":
        if not (isinstance(self.intervals, int) and self.intervals >= 3):
            raise ValueError(f"intervals must be an int >= 3, got {self.intervals!r}")
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise ValueError(f"iterations must be an int >= 1, got {self.iterations!r}")
        for name in ("post_min", "airborne_height", "contact_height", "min_flight"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive and finite, got {v!r}")
        if self.contact_height >= self.airborne_height:
            raise ValueError(f"contact_height {self.contact_height} must be below "
                             f"airborne_height {self.airborne_height}")
        if not (np.isfinite(self.reg) and self.reg >= 0):
            raise ValueError(f"reg must be >= 0, got {self.reg!r}")
        return self


class JumpMPCState(NamedTuple):
    """The MPC's state (a pytree of arrays; ``N`` knots, ``n = 10``, ``m = 2``).

    Attributes:
      t_knots: (N+1,) absolute knot times of the current plan [s].
      X, U, K: (N+1, 10), (N, 2), (N, 2, 10) the current plan and its gains.
      multipliers, penalties: per-knot :class:`Multipliers` of the plan's rows.
      t_to, t_td: () the schedule's take-off and touchdown times [s].
      airborne, landed: () bool, the wheel was seen in the air / has landed.
      t_air: () when the wheel was first seen in the air [s] (``inf`` before).
      fallbacks, steps: () int counters.
      violation: () largest constraint violation of the last re-solve.
    """

    t_knots: jax.Array
    X: jax.Array
    U: jax.Array
    K: jax.Array
    multipliers: Multipliers
    penalties: Multipliers
    t_to: jax.Array
    t_td: jax.Array
    airborne: jax.Array
    landed: jax.Array
    t_air: jax.Array
    fallbacks: jax.Array
    steps: jax.Array
    violation: jax.Array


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


def _resample(t_old, t_new, X, U, K, lam: Multipliers, mu: Multipliers, u_tail):
    """The plan ``(t_old (N+1,), X, U, K, lam, mu)`` on the knots ``t_new``:
    interval quantities from the old interval that contains each new
    interval's start (``u_tail`` and zero gains past the old plan's end),
    states linearly interpolated (held past the ends)."""
    N = U.shape[0]
    j = jnp.clip(jnp.searchsorted(t_old, t_new[:-1] + 1e-9, side="right") - 1, 0, N - 1)
    past = t_new[:-1] >= t_old[-1]
    U_w = jnp.where(past[:, None], u_tail[None, :], U[j])
    K_w = jnp.where(past[:, None, None], 0.0, K[j])
    X_w = jax.vmap(lambda c: jnp.interp(t_new, t_old, c), in_axes=1, out_axes=1)(X)

    def per_knot(m: Multipliers) -> Multipliers:
        # stage rows are per interval, terminal rows are not (whatever their count)
        return m._replace(stage_ineq=m.stage_ineq[j], stage_eq=m.stage_eq[j])

    return X_w, U_w, K_w, per_knot(lam), per_knot(mu)


def _plan_multipliers(plan: JumpPlan):
    if plan.multipliers is None or plan.penalties is None:
        raise ValueError("the jump MPC needs a JumpPlan with multipliers and penalties "
                         "(vlwip_jax.control.jump.jump_plan returns them)")
    return plan.multipliers, plan.penalties


def jump_mpc_controller(params: VLWIPParams | None = None, plan: JumpPlan | None = None,
                        period: float = 0.01, task: JumpTask = JumpTask(),
                        settings: JumpMPCSettings = JumpMPCSettings(),
                        weights: CostWeights = CostWeights()) -> Controller:
    """The T3 MPC as a :class:`~vlwip_jax.control.base.Controller`.

    Args:
      params: the planner's robot parameters (the template model).
      plan: the converged T3 plan with its multipliers (default:
        :func:`vlwip_jax.control.jump.jump_plan`, solved here: about a minute).
      period: control period [s] (zero-order hold between steps).
      task: the jump task (gap, goal).
      settings: :class:`JumpMPCSettings`.
      weights: the cost weights (minimum energy, ``tasks.md``).

    ``init(obs0)`` returns the plan as the first warm start (no solve);
    ``step(state, obs (10,), t)`` is the real-time step (jit it once).
    """
    from vlwip_jax import tasks as ot

    if not (isinstance(period, (int, float)) and np.isfinite(period) and period > 0):
        raise ValueError(f"period must be a positive number of seconds, got {period!r}")
    settings = settings.validate()
    params = default_params() if params is None else params
    plan = jump_plan(params, task) if plan is None else plan
    lam0, mu0 = _plan_multipliers(plan)
    dtype = jnp.result_type(float)
    N = settings.intervals
    problem = fast_jump_schedule_problem(N)
    base = ot.jump_data(params, task, weights)
    phase_plan = np.asarray(plan.phase)
    t_plan = np.asarray(plan.t, float)
    t_to0 = float(t_plan[int(np.argmax(phase_plan == 1))])
    t_td0 = float(t_plan[int(np.argmax(phase_plan == 2))])
    T = float(t_plan[-1])
    R = float(params.R_w)
    u_hold = jnp.asarray([0.0, float(params.m_b) * float(params.g)], dtype)
    post_min = float(settings.post_min)
    mu0 = jax.tree_util.tree_map(lambda m: jnp.maximum(jnp.asarray(m, dtype),
                                                       settings.penalty_min), mu0)
    lam0 = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), lam0)
    X0, U0, K0 = (jnp.asarray(a, dtype) for a in (plan.X, plan.U, plan.K))
    t0 = jnp.asarray(t_plan, dtype)

    def knots(t, t_to, t_td):
        phase, dt = schedule(t, t_to, t_td, T, N, post_min)
        return phase, dt, jnp.concatenate([t[None], t + jnp.cumsum(dt)])

    def on_manifold(obs, ground):
        # On the ground the state is projected by the template's plastic
        # touchdown impulse (wheel's vertical speed and slip removed, momentum
        # kept): right after a touchdown the simulator's wheel still moves
        # down (zd ~ -8 m/s) and the impact on xd and thetad (2.6 -> 1.5 m/s
        # measured) is what the plan must start from; on the ground it is the
        # identity up to noise.
        s = obs.at[2].set(obs[0] / R)
        s_g, _ = impact(params, s.at[1].set(R))
        return jnp.where(ground, s_g, s)

    def init(obs0) -> JumpMPCState:
        zero = jnp.zeros((), dtype)
        phase, dt, t_new = knots(zero, jnp.asarray(t_to0, dtype), jnp.asarray(t_td0, dtype))
        X, U, K, lam, mu = _resample(t0, t_new, X0, U0, K0, lam0, mu0, u_hold)
        inf = jnp.asarray(jnp.inf, dtype)
        return JumpMPCState(t_knots=t_new, X=X, U=U, K=K, multipliers=lam, penalties=mu,
                            t_to=jnp.asarray(t_to0, dtype), t_td=jnp.asarray(t_td0, dtype),
                            airborne=jnp.asarray(False), landed=jnp.asarray(False),
                            t_air=inf, fallbacks=jnp.zeros((), jnp.int32),
                            steps=jnp.zeros((), jnp.int32), violation=zero)

    def step(state: JumpMPCState, obs, t):
        obs = jnp.asarray(obs, dtype)
        t = jnp.asarray(t, dtype)
        ok = jnp.all(jnp.isfinite(obs))
        # -- contact events shift the phase limits
        h = obs[1] - R
        lift = (~state.airborne & ok & (h > settings.airborne_height)
                & (t >= state.t_to - settings.takeoff_window))
        airborne = state.airborne | lift
        t_air = jnp.where(lift, t, state.t_air)
        touch = (airborne & ~state.landed & ok & (h < settings.contact_height)
                 & (t >= t_air + settings.min_flight))
        landed = state.landed | touch
        # The take-off stays on the plan's clock (the leg push of the last
        # pre-take-off intervals commands it): with observation noise on z a
        # "lift" seen early is mostly noise, and a flight model applied to a
        # wheel still on the ground throws the robot (sigma 0.05, measured).
        t_to = state.t_to
        t_td = jnp.where(touch, jnp.minimum(state.t_td, t), state.t_td)
        # still in the air when the schedule says landed: one more period of flight
        late = airborne & ~landed & (t + 0.5 * period >= t_td)
        t_td = jnp.where(late, t + period, t_td)
        phase, dt, t_new = knots(t, t_to, t_td)
        data = ot.jump_schedule_data(base, phase, dt)
        # -- warm start: the previous plan on the new knots
        X_w, U_w, K_w, lam_w, mu_w = _resample(state.t_knots, t_new, state.X, state.U,
                                               state.K, state.multipliers, state.penalties,
                                               u_hold)
        s0 = on_manifold(jnp.where(ok, obs, X_w[0]), phase[0] != 1)
        X_w = X_w.at[0].set(s0)
        res = rti_solve(problem, s0, U_w, lam_w, mu_w, data, iterations=settings.iterations,
                        alphas=settings.alphas, reg=settings.reg, X_warm=X_w, K_warm=K_w,
                        update_multipliers=settings.update_multipliers)
        u_new = res.controls[0]
        good = ok & res.finite & jnp.all(jnp.isfinite(u_new))
        u_fb = U_w[0] + K_w[0] @ (s0 - X_w[0])
        u_fb = jnp.where(jnp.all(jnp.isfinite(u_fb)), u_fb, u_hold)
        u = clip_to_limits(params, jnp.where(good, u_new, u_fb))

        def pick(a, b):
            return jax.tree_util.tree_map(lambda x, y: jnp.where(good, x, y), a, b)

        new = JumpMPCState(
            t_knots=t_new, X=pick(res.states, X_w), U=pick(res.controls, U_w),
            K=pick(res.gains, K_w), multipliers=pick(res.multipliers, lam_w),
            penalties=mu_w, t_to=t_to, t_td=t_td, airborne=airborne, landed=landed,
            t_air=t_air, fallbacks=state.fallbacks + (~good).astype(jnp.int32),
            steps=state.steps + 1,
            violation=jnp.where(jnp.isfinite(res.max_violation), res.max_violation, jnp.inf))
        info = StepInfo(converged=good & (res.max_violation <= 1e-2), fallback=~good,
                        iterations=jnp.where(good, settings.iterations, 0).astype(jnp.int32))
        return new, u, info

    return Controller(init=init, step=step, period=float(period), name="mpc")
