"""The T3 jump plan tracker: the converged plan's own feedback policy, phases
switched on the detected contact, an LQR hand-over at the goal; no re-solve.

* **Tracking**: at plan time ``tau`` in interval ``k`` (zero-order hold),
  ``u = U_k + K_k (s - X(tau))``, ``X(tau)`` interpolated between the knots,
  ``K`` the time-varying LQR gains of the solver's last backward pass. The
  deviation is taken on the template's manifold of the current phase: ``phi``
  never enters the dynamics (its deviation is 0; MuJoCo's drifts by slip);
  on the ground ``dz = dzd = 0`` and ``dphid = dxd / R_w`` (the gains were
  computed on the ground model, where other deviations are not physical).
* **Phase timing by contact, not by clock**: before touchdown ``tau = t``
  (the plan's leg push commands the take-off); once the wheel has been seen
  airborne, a detected touchdown (:mod:`vlwip_jax.control.touchdown`: the
  height above the ground height learnt from the readings)
  starts the post-touchdown part, ``tau = t_td_plan + (t - t_td_sim)``; a
  wheel still airborne at the plan's touchdown holds the last flight interval
  (or an earlier one, ``impact_intervals``).
* **Balancing** for the plan's last ``handover`` seconds and after its end
  (the plan's own end brakes hard, which noise makes bounce): an
  infinite-horizon discrete LQR on the reduced ground model at rest upright
  at ``x_goal`` (:func:`balance_gain`), around ``u = [0, m_b g]``.

The MPC that re-solves at every step is :mod:`vlwip_jax.control.jump_mpc`.
Measurements: ``docs/control.md``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.control.touchdown import ContactTrack, contact_start, contact_update
from vlwip_jax.controller import Controller, StepInfo, clip_to_limits
from vlwip_jax.model import reduced
from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import S, Y, reduce_ground_state
from vlwip_jax.ocp.integrators import rk4
from vlwip_jax.ocp.problem import Status
from vlwip_jax import tasks
from vlwip_jax.tasks.clearance import on_step_top, pit_clearance
from vlwip_jax.tasks.common import CONTROL_PERIOD, PHYSICS_STEP, hold_control_value
from vlwip_jax.tasks.jump import JumpTask, jump_data, jump_interval_dts, jump_phase_labels
from vlwip_jax.tasks.jump_closed_loop import JumpContact

__all__ = ["JumpPlan", "JumpState", "ContactPlanTracking", "CONTACT_PLAN_TRACKING", "jump_plan",
           "jump_controller", "balance_gain", "jump_metrics", "step_jump_metrics"]


class ContactPlanTracking(NamedTuple):
    """The tracker's clock on a plan made through the contact model
    (``vlwip mpc jump --contact-implicit``), chosen in C MuJoCo on the three
    plans there are (the default pit's, a 0.7 m pit's, the 0.2 m step's;
    ``docs/control.md``).

    Attributes:
      period: control period [s], 2 physics steps. Such a plan pushes off the
        pit's edge and lands on its far corner within a few ms; a 10 ms hold
        misses both in MuJoCo (the step costs microseconds); 1 ms drops the
        step's plan, 3 ms does worse under noise.
      impact_intervals: see :func:`jump_controller` (the touchdown's impact is
        inside the last flight interval).
      retime_window: see :func:`jump_controller` [s] (the push is placed by
        position: a 2 cm run-up error, 8 ms, drops the wheel into the pit).
    """

    period: float = 2 * PHYSICS_STEP
    impact_intervals: int = 1
    retime_window: float = 0.3


CONTACT_PLAN_TRACKING = ContactPlanTracking()


class JumpPlan(NamedTuple):
    """A T3 plan (NumPy or JAX arrays).

    Attributes:
      t: (N+1,) knot times [s].
      X: (N+1, 10) knot states ``[q, qd]``.
      U: (N, 2) controls ``[tau, f]`` (zero-order hold).
      K: (N, 2, 10) feedback gains.
      phase: (N,) int, 0 pre-take-off, 1 flight, 2 post-touchdown.
      multipliers, penalties: the solver's :class:`~vlwip_jax.ocp.problem.Multipliers`
        and penalties at the plan (optional; the MPC,
        :mod:`vlwip_jax.control.jump_mpc`, warm-starts from them).
    """

    t: np.ndarray
    X: np.ndarray
    U: np.ndarray
    K: np.ndarray
    phase: np.ndarray
    multipliers: object = None
    penalties: object = None


class JumpState(NamedTuple):
    """The controller's state: the lift/touchdown detector's
    :class:`~vlwip_jax.control.touchdown.ContactTrack` (``airborne``,
    ``t_air``, ``landed``, ``t_td`` read through it); ``offset`` () [s], the
    plan time minus the clock set by the run-up's position (0 without
    ``retime_window``); ``passed`` (), the plan time reached the take-off or
    the wheel was seen airborne (``offset`` then stays)."""

    contact: ContactTrack
    offset: jax.Array
    passed: jax.Array

    airborne = property(lambda self: self.contact.airborne, doc="() seen in the air")
    t_air = property(lambda self: self.contact.t_air, doc="() when [s], inf before")
    landed = property(lambda self: self.contact.landed, doc="() touchdown detected")
    t_td = property(lambda self: self.contact.t_land,
                    doc="() the simulated touchdown time [s], inf before")


def jump_plan(params: VLWIPParams | None = None, task: JumpTask = JumpTask()) -> JumpPlan:
    """Solve T3 (:func:`vlwip_jax.tasks.jump.solve_jump_default`: one
    multiple-shooting solve, the walk if it fails; 15-30 s the first time,
    mostly compilation) and return the plan; ``RuntimeError`` if it did not
    converge."""
    params = default_params() if params is None else params
    d = jump_data(params, task)
    res = tasks.solve_jump_default(d, task)
    sol = res.solution
    if not bool(sol.converged):
        raise RuntimeError(f"the T3 plan did not converge ({res.method}: "
                           f"{Status(int(sol.status)).name}, "
                           f"violation {float(sol.max_violation):.3g})")
    dts = np.asarray(jump_interval_dts(d, task))
    return JumpPlan(t=np.concatenate([[0.0], np.cumsum(dts)]), X=np.asarray(sol.states),
                    U=np.asarray(sol.controls), K=np.asarray(sol.gains),
                    phase=np.asarray(jump_phase_labels(task)),
                    multipliers=jax.tree_util.tree_map(np.asarray, sol.multipliers),
                    penalties=jax.tree_util.tree_map(np.asarray, sol.penalties))


def _upright_goal(params: VLWIPParams, x_goal: float) -> np.ndarray:
    """The reduced state (6,) at rest upright at ``x_goal``, leg nominal."""
    y = np.zeros(len(Y))
    y[Y.x], y[Y.l] = x_goal, float(params.l_nominal)
    return y


def balance_gain(params: VLWIPParams, x_goal: float, period: float,
                 Q=(10.0, 10.0, 100.0, 1.0, 1.0, 1.0), R=(1.0, 1e-3)) -> np.ndarray:
    """Discrete infinite-horizon LQR gain (2, 6) on the reduced ground state
    ``[x, l, theta, xd, ld, thetad]`` at rest upright at ``x_goal``,
    ``u = u_eq - K (y - y_goal)``."""
    import scipy.linalg

    dtype = jnp.result_type(float)
    y0 = jnp.asarray(_upright_goal(params, x_goal), dtype)
    u0 = jnp.asarray(hold_control_value(params), dtype)

    def f(y, u):
        return rk4(reduced.ground_ode)(params, y, u, period)

    A = np.asarray(jax.jacfwd(f, 0)(y0, u0))
    B = np.asarray(jax.jacfwd(f, 1)(y0, u0))
    Qm, Rm = np.diag(Q), np.diag(R)
    P = scipy.linalg.solve_discrete_are(A, B, Qm, Rm)
    return np.linalg.solve(Rm + B.T @ P @ B, B.T @ P @ A)


def jump_controller(params: VLWIPParams | None = None, plan: JumpPlan | None = None,
                    period: float = CONTROL_PERIOD["track"], task: JumpTask = JumpTask(),
                    airborne_height: float = JumpContact.airborne_height,
                    contact_height: float = JumpContact.contact_height,
                    takeoff_window: float = JumpContact.takeoff_window,
                    min_flight: float = JumpContact.min_flight,
                    handover: float = 0.4,
                    ground_rate: float = JumpContact.ground_rate,
                    impact_intervals: int = 0,
                    retime_window: float = 0.0,
                    landing_rise: float = 0.0) -> Controller:
    """The T3 plan tracker (see the module docstring).

    Args:
      params: the planner's robot parameters.
      plan: a :class:`JumpPlan` (default: :func:`jump_plan`, solved here).
      period: control period [s].
      task: the jump task (goal ``x_goal``).
      airborne_height, contact_height, takeoff_window, min_flight, ground_rate:
        contact detection (:class:`~vlwip_jax.tasks.jump_closed_loop.JumpContact`,
        :mod:`vlwip_jax.control.touchdown`) [m, m, s, s, 1/reading].
      handover: the balancing LQR takes over ``handover`` [s] before the
        plan's end (plan time ``tau >= T - handover``); 0: at the end.
      impact_intervals: a wheel still airborne holds the plan time before the
        last ``impact_intervals`` flight intervals instead of the last one
        (0). A plan made through the contact model has the touchdown's impact
        inside its last flight interval, whose gains are then 10-100x the
        flight's (measured, ``docs/control.md``): applied to a late landing they
        saturate the wheel torque in the air.
      retime_window: for up to this long [s] before the plan's take-off
        (within the run-up over which the plan's ``x`` rises), the plan time
        moves towards the time at which the plan passes the wheel's observed
        ``x``, by at most ``period`` per step, not with the clock: the push
        comes where the plan pushes, whatever the run-up's timing error; the
        offset then holds through the flight. 0: the clock.
      landing_rise: the ground at the plan's touchdown is this much higher
        than at its take-off [m] (a jump onto a step; the touchdown is detected
        against it).
    """
    params = default_params() if params is None else params
    plan = jump_plan(params, task) if plan is None else plan
    dtype = jnp.result_type(float)
    t_k = jnp.asarray(plan.t, dtype)
    X = jnp.asarray(plan.X, dtype)
    U = jnp.asarray(plan.U, dtype)
    K = jnp.asarray(plan.K, dtype)
    phase = np.asarray(plan.phase)
    N = U.shape[0]
    k_td = int(np.argmax(phase == 2))  # first post-touchdown interval = touchdown knot
    t_td_plan = float(plan.t[k_td])
    k_to = int(np.argmax(phase == 1))
    if not (isinstance(impact_intervals, (int, np.integer)) and impact_intervals >= 0):
        raise ValueError(f"impact_intervals must be an int >= 0, got {impact_intervals!r}")
    if impact_intervals >= k_td - k_to:
        raise ValueError(f"impact_intervals {impact_intervals} leaves none of the plan's "
                         f"{k_td - k_to} flight intervals")
    # the latest plan time an airborne wheel is tracked at
    t_air_hold = float(plan.t[k_td - impact_intervals]) - 1e-9
    t_to_plan = float(plan.t[k_to])
    if not (np.isfinite(retime_window) and retime_window >= 0):
        raise ValueError(f"retime_window must be >= 0 s, got {retime_window!r}")
    if not np.isfinite(landing_rise):
        raise ValueError(f"landing_rise must be finite, got {landing_rise!r}")
    # the run-up: knots before take-off over which the plan's x rises
    x_plan = np.asarray(plan.X)[:, S.x]
    k_run = k_to
    while (k_run > 0 and x_plan[k_run - 1] < x_plan[k_run]
           and float(plan.t[k_to] - plan.t[k_run - 1]) <= retime_window + 1e-12):
        k_run -= 1
    retime = k_run < k_to
    t_run = jnp.asarray(plan.t[k_run:k_to + 1], dtype)
    x_run = jnp.asarray(x_plan[k_run:k_to + 1], dtype)
    T = float(plan.t[-1])
    R = float(params.R_w)
    x_goal = float(task.x_goal)
    K_bal = jnp.asarray(balance_gain(params, x_goal, period), dtype)
    y_goal = jnp.asarray(_upright_goal(params, x_goal), dtype)
    u_eq = jnp.asarray(hold_control_value(params), dtype)
    ground_phase = jnp.asarray(phase != 1)

    contact = JumpContact(airborne_height, contact_height, takeoff_window, min_flight,
                          ground_rate)

    def init(obs0):
        zero = jnp.asarray(0.0, dtype)
        return JumpState(contact_start(R, dtype), zero, jnp.asarray(False))

    def step(state: JumpState, obs, t):
        obs = jnp.asarray(obs, dtype)
        t = jnp.asarray(t, dtype)
        ok = jnp.all(jnp.isfinite(obs))
        # the take-off window in clock time: the retimed plan's take-off
        track, _, _ = contact_update(contact, state.contact, obs, t, t_to_plan - state.offset,
                                     landing_rise)
        airborne, landed, t_td = track.airborne, track.landed, track.t_land
        offset, passed = state.offset, state.passed
        if retime:
            x = obs[S.x]
            in_run = ok & ~passed & ~airborne & ((t >= t_run[0]) | (x >= x_run[0]))
            # one period per step at most: the plan's clock runs at 0-2x, and a
            # reading it cannot explain moves it by one period, not to take-off
            move = jnp.clip(jnp.interp(x, x_run, t_run) - t - offset, -period, period)
            offset = jnp.where(in_run, offset + move, offset)
            passed = passed | airborne | (t + offset >= t_run[-1])
        t_plan = t + offset
        tau = jnp.where(landed, t_td_plan + (t - t_td),
                        jnp.where(airborne, jnp.minimum(t_plan, t_air_hold), t_plan))
        k = jnp.clip(jnp.searchsorted(t_k, tau, side="right") - 1, 0, N - 1)
        ref = jax.vmap(lambda c: jnp.interp(tau, t_k, c), in_axes=1)(X)
        e = obs - ref
        e = e.at[S.phi].set(0.0)
        on_ground = ground_phase[k]
        e = jnp.where(on_ground,
                      e.at[S.z].set(0.0).at[S.zd].set(0.0).at[S.phid].set(e[S.xd] / R), e)
        e = jnp.where(ok, e, 0.0)
        u_plan = U[k] + K[k] @ e
        y = reduce_ground_state(obs)
        u_bal = u_eq - K_bal @ jnp.where(ok, y - y_goal, 0.0)
        u = jnp.where(tau >= T - handover, u_bal, u_plan)
        fin = jnp.all(jnp.isfinite(u))
        u = clip_to_limits(params, jnp.where(fin, u, u_eq))
        info = StepInfo(converged=jnp.asarray(True), fallback=~(ok & fin),
                        iterations=jnp.asarray(0, jnp.int32))
        return JumpState(track, offset, passed), u, info

    return Controller(init=init, step=step, period=float(period), name="jump")


def jump_metrics(states, params: VLWIPParams, task: JumpTask = JumpTask()) -> dict:
    """Outcome of a jump episode from its true states ``(steps+1, 10)``.

    * ``min_z_over_gap``: the lowest wheel-centre height while ``g- < x < g+``
      (the older judge's number: a wheel on the far rim's corner is below
      ``R_w`` with ``x`` still inside the gap);
    * ``pit_contact_depth``: the deepest point of the task's pit profile the
      wheel's disc touched, m below the rim;
    * ``cleared``: no touch deeper than ``RIM_MARGIN`` and the final ``x > g+``
      (:func:`vlwip_jax.tasks.clearance.pit_clearance`, on ``task.terrain()``:
      the pit's walls smoothed over 2 cm inside the gap, the MuJoCo scene's
      box walls at its edges);
    * ``x_error``: ``|x_end - x_goal|``; ``final_theta``; ``max_abs_theta``;
    * ``success``: the task met: cleared, at rest within ``x_error <= 0.1`` m
      and upright, ``|theta_end| <= 0.3`` rad.
    """
    s = np.asarray(states, float)
    judge = pit_clearance(s, float(params.R_w), task.terrain(), task.gap_start, task.gap_end)
    return {**_outcome(s, params, judge.cleared, task.x_goal, np.zeros(len(s))),
            "min_z_over_gap": judge.min_z_over_gap, "pit_contact_depth": judge.contact_depth,
            "gap": [float(task.gap_start), float(task.gap_end)]}


def _outcome(s: np.ndarray, params: VLWIPParams, cleared: bool, x_goal: float,
             ground: np.ndarray) -> dict:
    """The keys every jump judge shares, from the states ``s (steps+1, 10)``,
    whether the obstacle was ``cleared`` and the ground height [m] under the
    wheel at each step (for ``airborne_steps``: 1 cm above it)."""
    final = s[-1]
    x_err = float(abs(final[S.x] - x_goal))
    ok = bool(np.all(np.isfinite(final)) and cleared and x_err <= 0.1
              and abs(final[S.theta]) <= 0.3)
    air = s[:, S.z] - ground > float(params.R_w) + 0.01
    return {"success": ok, "cleared": bool(cleared), "x_error": x_err,
            "final_theta": float(final[S.theta]),
            "max_abs_theta": float(np.max(np.abs(s[:, S.theta]))),
            "final_speed": float(abs(final[S.xd])), "airborne_steps": int(air.sum()),
            "x_goal": float(x_goal)}


def step_jump_metrics(states, params: VLWIPParams, step_position: float, step_height: float,
                      x_goal: float) -> dict:
    """Outcome of a jump onto a step up of ``step_height`` [m] at
    ``step_position`` [m] from its true states ``(steps+1, 10)``: the keys of
    :func:`jump_metrics`, ``cleared`` meaning on the step's top at the end
    (:func:`vlwip_jax.tasks.clearance.on_step_top`); no pit (``nan`` depths)."""
    s = np.asarray(states, float)
    cleared = on_step_top(s[-1], float(params.R_w), step_position, step_height)
    ground = np.where(s[:, S.x] > step_position, step_height, 0.0)
    return {**_outcome(s, params, cleared, x_goal, ground), "min_z_over_gap": float("nan"),
            "pit_contact_depth": float("nan"),
            "step": [float(step_position), float(step_height)]}
