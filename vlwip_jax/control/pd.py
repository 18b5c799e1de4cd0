"""The paper's PD baseline (Sec. VI; gains in :class:`vlwip_jax.tasks.PDGains`).

    tau = tau_des - Kp_th e(theta) - Kd_th e(thetad) - Kp_x e(x) - Kd_x e(xd)
    f   = f_des   + Kp_f  e(l)     + Kd_f  e(ld)

with ``e(.) = desired - measured``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from vlwip_jax.controller import Controller, clip_to_limits, ok_info
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.model.state import S, U
from vlwip_jax.tasks.common import PDGains, hold_control

__all__ = ["pd_control", "speed_reference", "pd_tracking_controller", "pd_speed_controller"]


def pd_control(
    gains: PDGains, desired: jax.Array, feedforward: jax.Array, measured: jax.Array
) -> jax.Array:
    """PD law.

    Args:
      gains: :class:`PDGains`.
      desired: desired ``[q, qd]``, (10,).
      feedforward: ``[tau_des, f_des]``, (2,).
      measured: observed ``[q, qd]``, (10,).

    Returns:
      ``u = [tau, f]``, (2,), unclipped.
    """
    e = desired - measured
    tau = (
        feedforward[U.tau]
        - gains.kp_theta * e[S.theta] - gains.kd_theta * e[S.thetad]
        - gains.kp_x * e[S.x] - gains.kd_x * e[S.xd]
    )
    f = feedforward[U.f] + gains.kp_f * e[S.l] + gains.kd_f * e[S.ld]
    return jnp.stack([tau, f])


def speed_reference(params: VLWIPParams, t, speed, x0=0.0):
    """Desired state and feed-forward for driving upright at ``speed`` [m/s]
    without a plan (T5): ``x* = x0 + speed t``, ``xd* = speed``, ``theta* = 0``,
    ``l* = l_nominal``; ``f_des = m_b g`` holds the body up, ``tau_des = 0``.
    Returns ``(desired (10,), feedforward (2,))``."""
    t = jnp.asarray(t)
    zero = jnp.zeros_like(t, dtype=jnp.result_type(float))
    desired = {S.x: x0 + speed * t, S.z: params.R_w + zero, S.l: params.l_nominal + zero,
               S.xd: speed + zero, S.phid: speed / params.R_w + zero}
    desired = jnp.stack([desired.get(i, zero) for i in S])
    return desired, jnp.stack([zero, params.m_b * params.g + zero])


def _feedback_or_feedforward(params: VLWIPParams, u: jax.Array, ff: jax.Array):
    """``(u, StepInfo)``: the PD's control clipped to the limits, or, where a
    reading made it non-finite, the feed-forward alone, flagged as a fallback."""
    ok = jnp.all(jnp.isfinite(u))
    info = ok_info()._replace(converged=ok, fallback=~ok)
    return clip_to_limits(params, jnp.where(ok, u, ff)), info


def pd_tracking_controller(params: VLWIPParams, t_plan: jax.Array, states: jax.Array,
                           controls: jax.Array, gains: PDGains = PDGains(),
                           period: float = 1e-3) -> Controller:
    """PD tracking a plan (T4): desired state linearly interpolated in the
    plan's knots ``t_plan`` (N+1,) / ``states`` (N+1, 10); feed-forward the
    plan's zero-order-hold ``controls`` (N, 2); after the plan's end the last
    knot is held with the static feed-forward ``[0, m_b g]`` (upright at
    rest; the plan's last control is a braking one and would leave an offset).
    """
    t_plan = jnp.asarray(t_plan)
    states = jnp.asarray(states)
    controls = jnp.asarray(controls)

    def step(state, obs, t):
        desired = jax.vmap(lambda c: jnp.interp(t, t_plan, c), in_axes=1)(states)
        k = jnp.clip(jnp.searchsorted(t_plan, t, side="right") - 1, 0, controls.shape[0] - 1)
        hold = hold_control(params).astype(controls.dtype)
        ff = jnp.where(t >= t_plan[-1], hold, controls[k])
        return (state, *_feedback_or_feedforward(params, pd_control(gains, desired, ff, obs), ff))

    return Controller(init=lambda obs0: (), step=step, period=period, name="pd")


def pd_speed_controller(params: VLWIPParams, speed: float, gains: PDGains = PDGains(),
                        period: float = 1e-3) -> Controller:
    """PD driving upright at ``speed`` [m/s] without a plan (T5): the state
    holds the start position ``x0``; desired ``x* = x0 + speed t``."""

    def init(obs0):
        return jnp.asarray(obs0)[S.x]

    def step(x0, obs, t):
        desired, ff = speed_reference(params, t, speed, x0)
        return (x0, *_feedback_or_feedforward(params, pd_control(gains, desired, ff, obs), ff))

    return Controller(init=init, step=step, period=period, name="pd")
