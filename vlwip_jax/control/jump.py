"""Closed-loop T3 jump: track the converged jump plan, switch phases on contact.

Controller (a :class:`~vlwip_jax.control.base.Controller`, pure and jittable):

* **Plan**: the converged T3 plan (:func:`vlwip_jax.tasks.solve_jump`,
  101 knots ``X``, 100 zero-order-hold controls ``U`` and the time-varying
  LQR gains ``K`` of the solver's last backward pass) on the template model.
* **Tracking** with the plan's own feedback policy: at plan time ``tau`` in
  interval ``k`` (zero-order hold), ``u = U_k + K_k (s - X(tau))``, ``X(tau)``
  linearly interpolated between the knots, clipped to the actuator limits.
  The deviation is taken on the template's manifold of the current phase:
  the wheel angle ``phi`` never enters the dynamics (its deviation is set to
  0; MuJoCo's ``phi`` drifts from ``x / R_w`` by slip); on the ground
  ``z = R_w``, ``zd = 0`` and ``phid = xd / R_w`` are the constraint's, so the
  deviation uses ``dz = dzd = 0`` and ``dphid = dxd / R_w`` (the gains were
  computed on the 10-state ground model, where other deviations are not
  physical).
* **Phase timing by contact, not by clock**: before touchdown ``tau = t``
  (the take-off is commanded by the plan's clock: the leg push of the last
  pre-take-off intervals); once the wheel has been seen airborne (``z > R_w +
  airborne_height``, counted only from ``takeoff_window`` before the plan's
  take-off), touchdown is detected when ``z < R_w + contact_height`` (and at
  least ``min_flight`` after the wheel was first seen airborne);
  from then on ``tau = t_td_plan + (t - t_td_sim)``, i.e. the post-touchdown
  part of the plan starts when the simulated wheel actually lands. A wheel
  still airborne at the plan's touchdown time holds the last flight interval
  (``tau`` frozen just before ``t_td_plan``).
* **Balancing** for the plan's last ``handover`` = 0.4 s and after its end
  (the plan's own end brakes hard: pitch to -0.5 rad, force gains up to ~700
  N/rad, which noise makes bounce): an infinite-horizon discrete LQR on
  the reduced ground model (:func:`vlwip_jax.tasks.ground_ode`,
  ``[x, l, theta, xd, ld, thetad]``, linearised at rest upright at
  ``x_goal``, discretised with RK4 at the control period) around
  ``u = [0, m_b g]``.

**No replanning**: this controller is the plan's time-varying LQR policy
(the local, first-order solution of the T3 problem around the plan) plus the
contact-triggered phase switch. The receding-horizon MPC that re-solves at
every step is :mod:`vlwip_jax.control.jump_mpc` (one real-time iteration on
a constant number of knots with shifting phase limits); a full warm re-solve
of the remaining problem to convergence took 21 s here (from t = 0.2 s; from
0.46 s it did not converge), far too slow for a closed loop.

**Measured** (C MuJoCo pit scene, g- = 1.0, g+ = 1.5, 1 m deep; 100 Hz;
``tests/control/test_jump_controller.py``; default ``handover`` 0.4 s): real
box inertia -- take-off at t = 0.95 s, x = 0.78 (plan 0.92 s, 0.71), 0.42 s
in the air, landing at x = 1.77 (plan 1.73), lowest wheel centre over the
gap 0.47 m (it flies over the pit), max |theta| 0.50 rad (post-touchdown
braking), no fallback, controller step 0.11 ms median; final x error 0.9
cm after 5 s (5.9 cm after 3.5 s, still settling at 4 cm/s), final theta
< 5e-3 rad. Point-mass body: 1.0 cm after 3.5 s. 200 Hz: 0.7 cm after 3.5
s. 50 Hz (ZOH of 20 ms against the plan's 23 ms knots) **fails**: the
post-touchdown tracking diverges and the robot falls.

Observation noise (Gaussian ``sigma`` on all ten observed components, 5 s):
with one draw per physics step (the closed loops' convention since the
sensor-rate change; readings at the control steps only), seeds 0-3: sigma =
0.02 -- 2 of 4 succeed, 0.05 -- 2 of 4 (the others land short of the far
rim). The earlier measurement with one draw per control step (seeds 0-2:
3 of 3 up to sigma 0.1, 1 of 3 at 0.2) was luck of the draws, not robustness. Tracking the plan to its end instead
(``handover = 0``): 2 of 3 at 0.005 and 0.01, 1 of 3 at 0.02 (the plan's end
brakes hard and noise makes the robot bounce off its wheel). Gating the
contact detection (take-off window, minimum flight) is needed: without it
noise of 0.01 on ``z`` faked a touchdown before the take-off.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.controller import Controller, StepInfo, clip_to_limits
from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax import tasks as ot
from vlwip_jax.model import reduced
from vlwip_jax.ocp.integrators import rk4
from vlwip_jax.tasks import JumpTask

__all__ = ["JumpPlan", "JumpState", "jump_plan", "jump_controller", "balance_gain", "jump_metrics"]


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
    """The controller's state: ``airborne`` (() bool, the wheel has been seen
    in the air), ``t_air`` (() when [s], ``inf`` before), ``landed`` (() bool,
    touchdown detected), ``t_td`` (() the simulated touchdown time [s],
    ``inf`` before)."""

    airborne: jax.Array
    t_air: jax.Array
    landed: jax.Array
    t_td: jax.Array


def jump_plan(params: VLWIPParams | None = None, task: JumpTask = JumpTask()) -> JumpPlan:
    """Solve T3 (:func:`vlwip_jax.tasks.solve_jump`, ~1-2 min the first
    time) and return the plan; ``RuntimeError`` if it did not converge."""
    params = default_params() if params is None else params
    d = ot.jump_data(params, task)
    res = ot.solve_jump(d, task)
    sol = res.solution
    if not bool(sol.converged):
        raise RuntimeError(f"the T3 plan did not converge (reached s = {float(res.reached):.3g})")
    dts = np.asarray(ot.jump_interval_dts(d, task))
    return JumpPlan(t=np.concatenate([[0.0], np.cumsum(dts)]), X=np.asarray(sol.states),
                    U=np.asarray(sol.controls), K=np.asarray(sol.gains),
                    phase=np.asarray(ot.jump_phase_labels(task)),
                    multipliers=jax.tree_util.tree_map(np.asarray, sol.multipliers),
                    penalties=jax.tree_util.tree_map(np.asarray, sol.penalties))


def balance_gain(params: VLWIPParams, x_goal: float, period: float,
                 Q=(10.0, 10.0, 100.0, 1.0, 1.0, 1.0), R=(1.0, 1e-3)) -> np.ndarray:
    """Discrete infinite-horizon LQR gain (2, 6) on the reduced ground state
    ``[x, l, theta, xd, ld, thetad]`` at rest upright at ``x_goal``,
    ``u = u_eq - K (y - y_goal)``."""
    import scipy.linalg

    dtype = jnp.result_type(float)
    y0 = jnp.asarray([x_goal, float(params.l_nominal), 0, 0, 0, 0], dtype)
    u0 = jnp.asarray([0.0, float(params.m_b) * float(params.g)], dtype)

    def f(y, u):
        return rk4(reduced.ground_ode)(params, y, u, period)

    A = np.asarray(jax.jacfwd(f, 0)(y0, u0))
    B = np.asarray(jax.jacfwd(f, 1)(y0, u0))
    Qm, Rm = np.diag(Q), np.diag(R)
    P = scipy.linalg.solve_discrete_are(A, B, Qm, Rm)
    return np.linalg.solve(Rm + B.T @ P @ B, B.T @ P @ A)


def jump_controller(params: VLWIPParams | None = None, plan: JumpPlan | None = None,
                    period: float = 0.01, task: JumpTask = JumpTask(),
                    airborne_height: float = 0.02, contact_height: float = 0.005,
                    takeoff_window: float = 0.1, min_flight: float = 0.2,
                    handover: float = 0.4) -> Controller:
    """The T3 jump controller (see the module docstring).

    Args:
      params: the planner's robot parameters.
      plan: a :class:`JumpPlan` (default: :func:`jump_plan`, solved here).
      period: control period [s].
      task: the jump task (goal ``x_goal``).
      airborne_height, contact_height: touchdown detection thresholds on
        ``z - R_w`` [m].
      takeoff_window: the wheel counts as airborne only from ``takeoff_window``
        [s] before the plan's take-off time on (a noisy height on the ground
        must not start the flight logic).
      min_flight: touchdown is detected only ``min_flight`` [s] after the
        wheel was first seen airborne.
      handover: the balancing LQR takes over ``handover`` [s] before the
        plan's end (plan time ``tau >= T - handover``); 0: at the end.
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
    t_to_plan = float(plan.t[int(np.argmax(phase == 1))])
    T = float(plan.t[-1])
    R = float(params.R_w)
    x_goal = float(task.x_goal)
    K_bal = jnp.asarray(balance_gain(params, x_goal, period), dtype)
    y_goal = jnp.asarray([x_goal, float(params.l_nominal), 0, 0, 0, 0], dtype)
    u_eq = jnp.asarray([0.0, float(params.m_b) * float(params.g)], dtype)
    red = np.array([0, 3, 4, 5, 8, 9])
    ground_phase = jnp.asarray(phase != 1)

    def init(obs0):
        inf = jnp.asarray(jnp.inf, dtype)
        return JumpState(airborne=jnp.asarray(False), t_air=inf, landed=jnp.asarray(False),
                         t_td=inf)

    def step(state: JumpState, obs, t):
        obs = jnp.asarray(obs, dtype)
        t = jnp.asarray(t, dtype)
        ok = jnp.all(jnp.isfinite(obs))
        h = obs[1] - R
        lift = ~state.airborne & ok & (h > airborne_height) & (t >= t_to_plan - takeoff_window)
        airborne = state.airborne | lift
        t_air = jnp.where(lift, t, state.t_air)
        touch = (airborne & ~state.landed & ok & (h < contact_height)
                 & (t >= t_air + min_flight))
        landed = state.landed | touch
        t_td = jnp.where(touch, t, state.t_td)
        tau = jnp.where(landed, t_td_plan + (t - t_td),
                        jnp.where(airborne, jnp.minimum(t, t_td_plan - 1e-9), t))
        k = jnp.clip(jnp.searchsorted(t_k, tau, side="right") - 1, 0, N - 1)
        ref = jax.vmap(lambda c: jnp.interp(tau, t_k, c), in_axes=1)(X)
        e = obs - ref
        e = e.at[2].set(0.0)
        on_ground = ground_phase[k]
        e = jnp.where(on_ground, e.at[1].set(0.0).at[6].set(0.0).at[7].set(e[5] / R), e)
        e = jnp.where(ok, e, 0.0)
        u_plan = U[k] + K[k] @ e
        y = obs[red]
        u_bal = u_eq - K_bal @ jnp.where(ok, y - y_goal, 0.0)
        u = jnp.where(tau >= T - handover, u_bal, u_plan)
        fin = jnp.all(jnp.isfinite(u))
        u = clip_to_limits(params, jnp.where(fin, u, u_eq))
        info = StepInfo(converged=jnp.asarray(True), fallback=~(ok & fin),
                        iterations=jnp.asarray(0, jnp.int32))
        return JumpState(airborne=airborne, t_air=t_air, landed=landed, t_td=t_td), u, info

    return Controller(init=init, step=step, period=float(period), name="jump")


def jump_metrics(states, params: VLWIPParams, task: JumpTask = JumpTask()) -> dict:
    """Outcome of a jump episode from its true states ``(S+1, 10)``.

    * ``min_z_over_gap``: the lowest wheel-centre height while ``g- < x < g+``
      (``R_w`` or more: the wheel never dropped below the rim into the pit);
    * ``cleared``: ``min_z_over_gap >= R_w - 0.02`` and the final ``x > g+``;
    * ``x_error``: ``|x_end - x_goal|``; ``final_theta``; ``max_abs_theta``;
    * ``success``: cleared, ``x_error <= 0.1`` m and ``|theta_end| <= 0.3`` rad
      (issue 4: "clears the pit, lands, and comes to rest upright within 10 cm").
    """
    s = np.asarray(states, float)
    R = float(params.R_w)
    over = (s[:, 0] > task.gap_start) & (s[:, 0] < task.gap_end)
    min_z = float(s[over, 1].min()) if over.any() else float("nan")
    final = s[-1]
    cleared = bool(over.any() and min_z >= R - 0.02 and final[0] > task.gap_end)
    x_err = float(abs(final[0] - task.x_goal))
    ok = bool(np.all(np.isfinite(final)) and cleared and x_err <= 0.1 and abs(final[4]) <= 0.3)
    air = s[:, 1] > R + 0.01
    return {"success": ok, "cleared": cleared, "min_z_over_gap": min_z, "x_error": x_err,
            "final_theta": float(final[4]), "max_abs_theta": float(np.max(np.abs(s[:, 4]))),
            "final_speed": float(abs(final[5])), "airborne_steps": int(air.sum()),
            "x_goal": float(task.x_goal), "gap": [float(task.gap_start), float(task.gap_end)]}
