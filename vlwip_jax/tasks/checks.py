"""Independent checks of a planned trajectory of the VL-WIP.

Given a plan -- knots ``states`` (N+1, 10) ``[q, qd]``, ``controls`` (N, 2),
a contact mode per interval and the step ``dts`` (N,) -- :func:`check_plan`
re-derives what the plan claims from the model alone (``vlwip_jax.model.dynamics``),
not from the planner's transcription:

* ``defect_max``: every interval re-integrated from its start knot with a fine
  classical RK4 (``substeps`` per interval, the plan's control held) of the
  interval's dynamics (ground KKT or flight), applying the plastic impact
  ``qd+ = (I - M^-1 J^T (J M^-1 J^T)^-1 J) qd-`` first on the touchdown
  interval (the first ground interval after a flight); max-abs difference to
  the next knot. It measures the plan's own discretisation error (one RK4
  step per interval) plus any transcription error;
* bounds (controls, ``l``, ``theta`` on knots ``1..N``, ``R_w <= z <= z_max``
  on flight knots), the goal on the last knot;
* flight: the net external force implied by the CoM's velocity change,
  ``m_t (v_c,k+1 - v_c,k) / dt + m_t g e_z`` (zero when ``lambda = 0``), and the
  CoM's deviation from the ballistic parabola through its takeoff position
  and velocity (``com_flight_error``);
* ground: ``lambda_z >= 0`` and ``|lambda_x| <= mu lambda_z`` at every ground
  interval's start (after the impact at touchdown), ``z = R_w``, ``zd = 0``,
  ``xd = R_w phid`` on ground knots, and the wheel outside the gap
  (``x <= g-`` or ``x >= g+``) on ground knots.

All entries are plain floats (NumPy), "violations" are ``>= 0``.
"""

from __future__ import annotations

from typing import NamedTuple, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.model import dynamics as _dyn
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.model.state import S
from vlwip_jax.ocp.compilation import planner_jit
from vlwip_jax.ocp.integrators import rk4_scan_step, rk4_step

__all__ = ["PlanCheck", "check_plan", "integrate_interval", "com_flight_error",
           "SwingUpCheck", "check_swingup_plan",
           "touchdown_intervals"]


def _ode(params, s, u, flight):
    return jnp.where(flight, _dyn.flight_ode(params, s, u), _dyn.ground_ode(params, s, u))


@planner_jit
def _integrate(params, s, u, dt, flight, impact, substeps_arr):
    substeps = substeps_arr.shape[0]
    s = jnp.where(impact, _dyn.touchdown_impact(params, s)[0], s)
    h = dt / substeps
    ode = lambda s_, u_: _ode(params, s_, u_, flight)

    def step(s, _):  # the RK4 stages in a scan: one copy of each ODE to compile
        return rk4_scan_step(ode, s, u, h), None

    return jax.lax.scan(step, s, None, length=substeps)[0]


@planner_jit  # one compiled call for all intervals (eager vmap dispatches op by op)
def _integrate_all(params, S, U, dts, flight, impact, substeps_arr):
    return jax.vmap(lambda s, u, dt, f, i: _integrate(params, s, u, dt, f, i, substeps_arr))(
        S, U, dts, flight, impact)


@planner_jit
def _knot_quantities(params, X, U, td):
    """CoM velocity at every knot, the ground force at every interval start
    (after the impact where ``td``)."""
    vcom = jax.vmap(lambda s: _dyn.center_of_mass_velocity(params, s[:5], s[5:]))(X)
    starts = jnp.where(td[:, None], jax.vmap(lambda s: _dyn.touchdown_impact(params, s)[0])(
        X[:-1]), X[:-1])
    lam = jax.vmap(lambda s, u: _dyn.ground_dynamics(params, s[:5], s[5:], u).lam)(starts, U)
    return vcom, lam


def integrate_interval(params: VLWIPParams, s, u, dt, flight: bool, impact: bool,
                       substeps: int = 50) -> jax.Array:
    """``s`` (10,) after ``dt`` under ``u`` held: fine RK4 (``substeps``) of the
    flight or ground dynamics, after the plastic impact if ``impact``."""
    return _integrate(params, jnp.asarray(s), jnp.asarray(u), jnp.asarray(dt),
                      jnp.asarray(flight), jnp.asarray(impact), jnp.zeros(substeps))


@planner_jit
def _com_and_velocity(params, X):
    return (jax.vmap(lambda s: _dyn.center_of_mass(params, s[:5]))(X),
            jax.vmap(lambda s: _dyn.center_of_mass_velocity(params, s[:5], s[5:]))(X))


def touchdown_intervals(flight: np.ndarray) -> np.ndarray:
    """(N,) bool: ground intervals that directly follow a flight interval."""
    flight = np.asarray(flight, bool)
    prev = np.concatenate([[False], flight[:-1]])
    return ~flight & prev


def com_flight_error(params: VLWIPParams, states, flight, dts) -> float:
    """Max CoM deviation [m] over the knots of each flight segment (takeoff
    knot to last flight knot) from the parabola ``x0 + v0x t``,
    ``z0 + v0z t - g t^2 / 2`` through the CoM's takeoff position and velocity."""
    states = np.asarray(states)
    flight = np.asarray(flight, bool)
    dts = np.asarray(dts, float)
    g = float(params.g)
    com, vcom = (np.asarray(a) for a in _com_and_velocity(params, jnp.asarray(states)))
    worst = 0.0
    k, N = 0, len(flight)
    while k < N:
        if not flight[k]:
            k += 1
            continue
        k0 = k
        while k < N and flight[k]:
            k += 1
        idx = np.arange(k0, k + 1)  # knots k0 (takeoff) .. k (last flight knot)
        t = np.concatenate([[0.0], np.cumsum(dts[k0:k])])
        para = com[k0] + vcom[k0] * t[:, None] + np.outer(t**2, [0.0, -0.5 * g])
        worst = max(worst, float(np.max(np.abs(com[idx] - para))))
    return worst


class PlanCheck(NamedTuple):
    """Results of :func:`check_plan` (floats; violations are ``>= 0``)."""

    defect_max: float  # max |fine re-integration - next knot| over intervals and states
    defects: np.ndarray  # (N,) per interval
    control_violation: float  # box [N m, N]
    limit_violation: float  # l [m] and theta [rad] on knots 1..N
    z_violation: float  # R_w <= z <= z_max on flight knots [m]
    goal_error: float  # max |[x - x_goal, theta, xd, zd, ld, thetad]| at knot N
    flight_force_max: float  # [N], net non-gravity external force in flight
    com_flight_error: float  # [m]
    lambda_z_min: float  # [N], over ground intervals
    friction_violation: float  # [N], max(|lam_x| - mu lam_z)
    ground_constraint_error: float  # max |z - R_w|, |zd|, |xd - R_w phid| on ground knots
    gap_violation: float  # [m], wheel inside the gap on a ground knot
    lam: np.ndarray  # (N, 2) ground force per interval (0 in flight)


def check_plan(params: VLWIPParams, states, controls, flight: Sequence[bool], dts, *,
               x_goal: Optional[float] = None, gap: Optional[tuple[float, float]] = None,
               z_max: float = np.inf, substeps: int = 50) -> PlanCheck:
    """Check a plan against the model (see the module docstring).

    Args:
      params: robot parameters (unbatched).
      states: (N+1, 10) knots ``[q, qd]``; controls: (N, 2).
      flight: (N,) bool, True for flight intervals (e.g. ``labels == 1`` of
        :func:`vlwip_jax.tasks.jump_phase_labels`).
      dts: (N,) step of each interval [s].
      x_goal: goal wheel position (``None``: x not checked at the end).
      gap: ``(g-, g+)`` or ``None``.
      z_max: flight height limit of the wheel centre [m].
      substeps: RK4 substeps of the re-integration.
    """
    Xk = np.asarray(states, float)
    U = np.asarray(controls, float)
    flight = np.asarray(flight, bool)
    dts = np.asarray(dts, float)
    N = U.shape[0]
    td = touchdown_intervals(flight)
    p = params
    R, mu = float(p.R_w), float(p.mu)

    fine = _integrate_all(p, jnp.asarray(Xk[:-1]), jnp.asarray(U), jnp.asarray(dts),
                          jnp.asarray(flight), jnp.asarray(td), jnp.zeros(substeps))
    defects = np.max(np.abs(np.asarray(fine) - Xk[1:]), axis=1)

    ctrl = max(float(np.max(np.abs(U[:, 0]) - float(p.tau_max))),
               float(np.max(np.abs(U[:, 1]) - float(p.f_max))), 0.0)
    l, th = Xk[1:, 3], Xk[1:, 4]
    lim = max(float(np.max(p.l_min - l)), float(np.max(l - p.l_max)),
              float(np.max(p.theta_min - th)), float(np.max(th - p.theta_max)), 0.0)

    # knots: flight knots are the starts of flight intervals after takeoff and
    # the last flight knot (start of the touchdown interval)
    fl_knot = np.zeros(N + 1, bool)
    fl_knot[1:][flight] = True  # knot k+1 ends a flight interval
    fl_knot[:-1] |= flight & np.concatenate([[False], flight[:-1]])
    z_fl = Xk[fl_knot, 1]
    zv = max(float(np.max(R - z_fl, initial=0.0)), float(np.max(z_fl - z_max, initial=0.0)), 0.0)
    ground_knot = ~fl_knot

    end = Xk[-1]
    goal = [end[S.theta], end[S.xd], end[S.zd], end[S.ld], end[S.thetad]]
    if x_goal is not None:
        goal.append(end[S.x] - x_goal)
    goal_err = float(np.max(np.abs(goal)))

    # flight: net external force from the CoM's velocity change
    vcom, lam = (np.array(a) for a in _knot_quantities(p, jnp.asarray(Xk), jnp.asarray(U),
                                                          jnp.asarray(td)))
    mt, g = float(p.m_t), float(p.g)
    F = mt * (vcom[1:] - vcom[:-1]) / dts[:, None] + np.array([0.0, mt * g])
    ffm = float(np.max(np.abs(F[flight]), initial=0.0))
    com_err = com_flight_error(p, Xk, flight, dts)

    # ground: contact force at the (post-impact) interval start
    lam[flight] = 0.0
    gr = ~flight
    lz_min = float(np.min(lam[gr, 1], initial=np.inf))
    fric = max(float(np.max(np.abs(lam[gr, 0]) - mu * lam[gr, 1], initial=0.0)), 0.0)
    Sg = Xk[ground_knot]
    gce = float(np.max(np.abs(np.concatenate(
        [Sg[:, S.z] - R, Sg[:, S.zd], Sg[:, S.xd] - R * Sg[:, S.phid]])), initial=0.0))
    gapv = 0.0
    if gap is not None:
        gm, gp = gap
        x = Xk[ground_knot | np.concatenate([td, [False]]), 0]
        inside = np.minimum(x - gm, gp - x)  # > 0 inside the gap
        gapv = max(float(np.max(inside, initial=0.0)), 0.0)
    return PlanCheck(float(np.max(defects)), defects, ctrl, lim, zv, goal_err, ffm, com_err,
                     lz_min, fric, gce, gapv, lam)


# -- T2: the swing-up from the support wheels -----------------------------------------

def _support_force_kkt(params, s, u):
    """The vertical support force that holds ``thetadd = 0`` (the generic KKT
    ground model with the force through the Jacobian of ``z + d cos theta``;
    ``thetadd`` is affine in it), and the accelerations and ground force."""
    q, qd = _dyn.split_state(s)
    jac = jnp.stack([0.0 * q[4], 1.0 + 0.0 * q[4], 0.0 * q[4], 0.0 * q[4],
                     -params.support_distance * jnp.sin(q[4])])
    a0 = _dyn.ground_dynamics(params, q, qd, u, 0.0 * jac).qdd[4]
    a1 = _dyn.ground_dynamics(params, q, qd, u, jac).qdd[4]
    lam_s = -a0 / (a1 - a0)
    sol = _dyn.ground_dynamics(params, q, qd, u, lam_s * jac)
    return lam_s, sol.qdd, sol.lam


@planner_jit
def _integrate_swingup(params, s, u, dt, lying, substeps_arr):
    """Fine RK4 of one interval (full state): lying (support force solved at
    every stage) or free (no support); returns the end state and the lowest
    support force / pitch over the sub-steps."""
    h = dt / substeps_arr.shape[0]

    def ode(s_, u_):
        lam_s, qdd_l, _ = _support_force_kkt(params, s_, u_)
        qdd_f = _dyn.ground_dynamics(params, s_[:5], s_[5:], u_).qdd
        return jnp.concatenate([s_[5:], jnp.where(lying, qdd_l, qdd_f)])

    def step(s, _):
        s_next = rk4_step(ode, s, u, h)
        return s_next, (_support_force_kkt(params, s_next, u)[0], s_next[4])

    s_end, (lam_s, theta) = jax.lax.scan(step, s, None, length=substeps_arr.shape[0])
    return s_end, jnp.min(lam_s), jnp.min(theta)


class SwingUpCheck(NamedTuple):
    """Results of :func:`check_swingup_plan` (floats; violations are ``>= 0``)."""

    defect_max: float  # max |fine re-integration - next knot| over intervals and states
    defects: np.ndarray  # (N,) per interval
    support_min: float  # [N], lowest support force inside the lying intervals (>= 0)
    theta_drop: float  # [rad], max(theta0 - theta) inside the free intervals (<= 0: never back)
    lambda_z_min: float  # [N], ground normal force, every interval start
    friction_violation: float  # [N], max(|lam_x| - mu lam_z)
    control_violation: float  # box [N m, N]
    limit_violation: float  # l [m] and theta [rad] on knots 1..N
    goal_error: float  # max |[theta, xd, ld, thetad]| at knot N
    support: np.ndarray  # (N,) support force at each interval start [N], 0 once free
    lam: np.ndarray  # (N, 2) ground force at each interval start [N]


def check_swingup_plan(params: VLWIPParams, states, controls, lying: Sequence[bool], dts,
                       theta0: float, substeps: int = 50) -> SwingUpCheck:
    """Check a swing-up plan against the generic model, not the planner's
    closed form: every interval re-integrated exactly (fine RK4, ``substeps``)
    from its start knot with its control -- lying intervals with the support
    force that holds the pitch, solved at every stage from the KKT model,
    free intervals with no support at all -- must land on the next knot; the
    support force must stay ``>= 0`` inside every lying interval (the body
    never leaves it mid-interval) and the pitch ``>= theta0`` inside every free
    one (it never falls back on it).

    Args:
      states: (N+1, 10) full knots; controls: (N, 2); lying: (N,) bool; dts: (N,) [s].
      theta0: the pitch on the support [rad].
    """
    S_ = np.asarray(states, float)
    U_ = np.asarray(controls, float)
    lying = np.asarray(lying, bool)
    dts = np.asarray(dts, float)
    p = params
    ends, lam_min, th_min = jax.vmap(
        lambda s, u, dt, ly: _integrate_swingup(p, s, u, dt, ly, jnp.zeros(substeps)))(
        jnp.asarray(S_[:-1]), jnp.asarray(U_), jnp.asarray(dts), jnp.asarray(lying))
    defects = np.max(np.abs(np.asarray(ends) - S_[1:]), axis=1)
    lam_s, _, lam = jax.vmap(lambda s, u: _support_force_kkt(p, s, u))(
        jnp.asarray(S_[:-1]), jnp.asarray(U_))
    lam_free = np.asarray(jax.vmap(lambda s, u: _dyn.ground_dynamics(p, s[:5], s[5:], u).lam)(
        jnp.asarray(S_[:-1]), jnp.asarray(U_)))
    support = np.where(lying, np.asarray(lam_s), 0.0)
    lam = np.where(lying[:, None], np.asarray(lam), lam_free)
    mu = float(p.mu)
    ctrl = max(float(np.max(np.abs(U_[:, 0]) - float(p.tau_max))),
               float(np.max(np.abs(U_[:, 1]) - float(p.f_max))), 0.0)
    l, th = S_[1:, 3], S_[1:, 4]
    lim = max(float(np.max(p.l_min - l)), float(np.max(l - p.l_max)),
              float(np.max(p.theta_min - th)), float(np.max(th - p.theta_max)), 0.0)
    end = S_[-1]
    free = ~lying
    # the first free interval starts on the support: its pitch starts at theta0
    drop = float(np.max(theta0 - np.asarray(th_min)[free], initial=-np.inf))
    return SwingUpCheck(
        defect_max=float(np.max(defects)), defects=defects,
        support_min=float(np.min(np.asarray(lam_min)[lying], initial=np.inf)),
        theta_drop=drop, lambda_z_min=float(np.min(lam[:, 1])),
        friction_violation=max(float(np.max(np.abs(lam[:, 0]) - mu * lam[:, 1])), 0.0),
        control_violation=ctrl, limit_violation=lim,
        goal_error=float(np.max(np.abs([end[S.theta], end[S.xd], end[S.ld], end[S.thetad]]))),
        support=support, lam=lam)
