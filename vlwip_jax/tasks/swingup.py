"""T2 (paper V-A): swing up from lying on the support wheels while driving.

The planner's state is T1's reduced ground state; the controls are ``[tau,
f, s]`` with ``s >= 0`` a vertical support force on the body (see
:func:`swingup_problem`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.model import dynamics as _dyn
from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import S, Y, lift_ground_state, reduce_ground_state, upright_at_rest
from vlwip_jax.ocp.integrators import rk4
from vlwip_jax.ocp.problem import Problem
from vlwip_jax.tasks.common import (CostWeights, as_data_params, friction_cone_rows,
                                    hold_control)
from vlwip_jax.tasks.drive import _terminal_ineq as _drive_terminal_ineq
from vlwip_jax.tasks.drive import state_limits, zero_terminal_cost

__all__ = ["SwingUpTask", "SwingUpData", "swingup_problem", "swingup_data",
           "swingup_initial_guess", "swingup_liftoff_acceleration", "swingup_ode",
           "swingup_ground_force"]


@dataclasses.dataclass(frozen=True)
class SwingUpTask:
    """T2 (paper V-A): swing up from lying behind the wheel while driving.

    Goal at ``t = T``: ``theta = 0``, ``thetad = xd = ld = 0``. The paper used 20
    intervals; 100 is the default (see ``tasks.md``)."""

    speed: float = 3.0  # m/s, initial xd (and phid = speed / R_w)
    theta0: float = -math.pi / 2
    horizon: float = 5.0  # s
    intervals: int = 100

    def start_state(self, params: VLWIPParams) -> np.ndarray:
        s = upright_at_rest(params, theta=self.theta0)
        s[S.xd] = self.speed
        s[S.phid] = self.speed / float(params.R_w)
        return s


class SwingUpData(NamedTuple):
    """Problem data of T2 (a pytree).

    Attributes:
      params: robot parameters.
      dt: interval length ``T / N`` [s].
      W: (2, 2) cost weight on ``[tau, f]``.
      support_max: upper box limit of the support force ``s`` [N].
      support_weight: tiny regularising weight on ``(s / (m_t g))^2`` (keeps
        the iLQR's ``Q_uu`` positive definite; the support does no work).
    """

    params: VLWIPParams
    dt: jax.Array
    W: jax.Array
    support_max: jax.Array
    support_weight: jax.Array


def _support_gen_force(p, y, s):
    """Generalised force of a vertical force ``s`` on the body point
    (``J_b^T [0, s]``, ``J_b = d z_b / d q``) in full coordinates (5,)."""
    l, th = y[Y.l], y[Y.theta]
    zero = 0.0 * l
    return s * jnp.stack([zero, 1.0 + zero, zero, jnp.cos(th), -l * jnp.sin(th)])


def _swing_kkt(p, y, v):
    q, qd = _dyn.split_state(lift_ground_state(p, y))
    return _dyn.ground_dynamics(p, q, qd, v[:2], _support_gen_force(p, y, v[2]))


def swingup_ode(params: VLWIPParams, y: jax.Array, v: jax.Array) -> jax.Array:
    """``dy/dt`` (6,) of the reduced ground state under ``v = [tau, f, s]``
    (``s``: support force on the body, see :func:`swingup_problem`)."""
    qdd, _ = _swing_kkt(params, y, v)
    return jnp.concatenate([y[Y.xd:], qdd[jnp.array([S.x, S.l, S.theta])]])


_swing_rk4 = jax.jit(rk4(swingup_ode))


def swingup_ground_force(params: VLWIPParams, y: jax.Array, v: jax.Array) -> jax.Array:
    """Ground force on the wheel ``[lambda_x, lambda_z]`` [N] in T2, with the
    support force ``v[2]`` acting on the body."""
    return _swing_kkt(params, y, v).lam


_swing_force = jax.jit(swingup_ground_force)


def _swing_dynamics(y, v, k, d: SwingUpData):
    return _swing_rk4(d.params, y, v, d.dt)


def _swing_stage_cost(y, v, k, d: SwingUpData):
    p = d.params
    s = v[2] / (p.m_t * p.g)
    return d.dt * (v[:2] @ d.W @ v[:2] + d.support_weight * s * s)


def _swing_stage_ineq(y, v, k, d: SwingUpData):
    p = d.params
    limits = jnp.where(k > 0, state_limits(y, p), -1.0)
    contact = friction_cone_rows(p, _swing_force(p, y, v))
    # complementarity: the support pushes only while the body lies on it
    comp = v[2] * (y[Y.theta] - p.theta_min) / (p.m_t * p.g)
    return jnp.concatenate([limits, contact, comp[None]])


def _swing_terminal_eq(y, d):
    return jnp.stack([y[Y.theta], y[Y.xd], y[Y.ld], y[Y.thetad]])


def _swing_control_bounds(k, d: SwingUpData):
    p = d.params
    dtype = d.dt.dtype
    hi = jnp.stack([jnp.asarray(p.tau_max, dtype), jnp.asarray(p.f_max, dtype),
                    jnp.asarray(d.support_max, dtype)])
    lo = jnp.stack([-hi[0], -hi[1], jnp.zeros((), dtype)])
    return lo, hi


def swingup_problem(intervals: int = SwingUpTask().intervals) -> Problem:
    """The T2 :class:`Problem` (reduced ground state as T1, cached per ``N``).

    Goal ``theta = 0``, ``xd = ld = thetad = 0`` at ``T`` (``x`` free); the T1
    limits (``theta >= -pi/2`` on every knot ``k >= 1`` and ``y_N``) and
    contact rows otherwise.

    The pitch bound at the start. The start lies exactly on ``theta_min =
    -pi/2``, where the body rests on its second set of wheels, which the
    template model lacks (an explicit RK4 step would let gravity pull
    ``theta`` below ``-pi/2`` in the first step whatever the bounded
    controls). We model **the support force the bound stands for**: a third
    control ``s >= 0`` [N], a vertical, frictionless force on the body point
    (generalised force ``J_b^T [0, s]``, ``J_b = d z_b / dq``; at ``theta = -pi/2``
    it is a pure pitch torque ``l s``), entering the KKT dynamics, with the
    complementarity row ``s_k (theta_k - theta_min) <= 0`` (scaled by
    ``1/(m_t g)``; with ``s >= 0`` and ``theta >= theta_min`` it means ``s = 0``
    unless the body lies on its wheels at the interval's start). Controls are
    ``[tau, f, s]``; the cost is the T1 cost on ``[tau, f]`` plus
    ``support_weight dt (s / (m_t g))^2`` (1e-6 by default, regularisation only).
    """
    return _swingup_problem(int(intervals))


@functools.cache  # one Problem object per N: one compilation
def _swingup_problem(intervals: int) -> Problem:
    return Problem(
        dynamics=_swing_dynamics, stage_cost=_swing_stage_cost,
        terminal_cost=zero_terminal_cost, horizon=intervals, state_dim=len(Y), control_dim=3,
        stage_ineq=_swing_stage_ineq, terminal_ineq=_drive_terminal_ineq,
        terminal_eq=_swing_terminal_eq, control_bounds=_swing_control_bounds)


def swingup_liftoff_acceleration(params: VLWIPParams | None = None,
                                  task: SwingUpTask = SwingUpTask(), samples: int = 11) -> float:
    """The largest pitch acceleration ``thetadd`` [rad/s^2] the controls can
    give the body lying on its support (``theta = theta0``, ``thetad = 0``,
    support force off), over ``l`` in ``[l_min, l_max]`` (``samples`` values)
    and the control box (``thetadd`` is affine in ``u``: its corners suffice).

    ``<= 0`` means the body can never lift off: with the leg horizontal the
    wheel's horizontal acceleration acts along the leg (no pitch torque), so
    only the motor torque lifts it, against gravity's ``m_b g l``. With the
    project's numbers ``m_b g l_min = 12.3 N m > tau_max = 10 N m``: T2 as
    specified is infeasible, whatever the planner.
    """
    params = default_params() if params is None else params
    y = np.asarray(reduce_ground_state(task.start_state(params)), float)
    corners = [(t, f) for t in (-params.tau_max, params.tau_max)
               for f in (-params.f_max, params.f_max)]
    best = -np.inf
    for l in np.linspace(params.l_min, params.l_max, samples):
        yl = jnp.asarray(y).at[Y.l].set(l).at[Y.thetad].set(0.0)
        for t, f in corners:
            acc = swingup_ode(params, yl, jnp.array([t, f, 0.0]))[Y.thetad]
            best = max(best, float(acc))
    return best


def swingup_data(params: VLWIPParams | None = None, task: SwingUpTask = SwingUpTask(),
                 weights: CostWeights = CostWeights(), support_weight: float = 1e-6
                 ) -> SwingUpData:
    """``SwingUpData`` from the task definitions (support box ``[0, 3 m_t g]``)."""
    params = as_data_params(params)
    dtype = jnp.result_type(float)
    return SwingUpData(params=params, dt=jnp.asarray(task.horizon / task.intervals, dtype),
                       W=jnp.asarray(weights.matrix(), dtype),
                       support_max=jnp.asarray(3.0 * params.m_t * params.g, dtype),
                       support_weight=jnp.asarray(support_weight, dtype))


def swingup_initial_guess(params: VLWIPParams | None = None, task: SwingUpTask = SwingUpTask()):
    """``(y0 (6,), V (N, 3))``: the lying, driving start and ``[tau, f, s] =
    [0, m_b g, 0]`` held (no support force in the guess)."""
    params = default_params() if params is None else params
    dtype = jnp.result_type(float)
    y0 = jnp.asarray(reduce_ground_state(task.start_state(params)), dtype)
    u = jnp.concatenate([jnp.asarray(hold_control(params), dtype), jnp.zeros(1, dtype)])
    return y0, jnp.tile(u, (task.intervals, 1))
