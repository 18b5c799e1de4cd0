"""The paper's PD baseline (Sec. VI; gains in :class:`vlwip_jax.tasks.PDGains`).

    tau = tau_des - Kp_th e(theta) - Kd_th e(thetad) - Kp_x e(x) - Kd_x e(xd)
    f   = f_des   + Kp_f  e(l)     + Kd_f  e(ld)

with ``e(.) = desired - measured``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from vlwip_jax.params import VLWIPParams
from vlwip_jax.tasks import PDGains

__all__ = ["pd_control", "speed_reference"]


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
        feedforward[0]
        - gains.kp_theta * e[4] - gains.kd_theta * e[9]
        - gains.kp_x * e[0] - gains.kd_x * e[5]
    )
    f = feedforward[1] + gains.kp_f * e[3] + gains.kd_f * e[8]
    return jnp.stack([tau, f])


def speed_reference(params: VLWIPParams, t, speed, x0=0.0):
    """Desired state and feed-forward for driving upright at ``speed`` [m/s]
    without a plan (T5): ``x* = x0 + speed t``, ``xd* = speed``, ``theta* = 0``,
    ``l* = l_nominal``; ``f_des = m_b g`` holds the body up, ``tau_des = 0``.
    Returns ``(desired (10,), feedforward (2,))``."""
    t = jnp.asarray(t)
    zero = jnp.zeros_like(t, dtype=jnp.result_type(float))
    desired = jnp.stack([
        x0 + speed * t, params.R_w + zero, zero, params.l_nominal + zero, zero,
        speed + zero, zero, speed / params.R_w + zero, zero, zero,
    ])
    return desired, jnp.stack([zero, params.m_b * params.g + zero])
