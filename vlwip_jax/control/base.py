"""The controller interface shared by every closed loop (C MuJoCo, MJX, sweeps).

A :class:`Controller` is a pair of pure functions over a pytree state, so a
closed loop can ``jit``, ``lax.scan`` and ``vmap`` it:

    state = controller.init(obs0)
    state, u, info = controller.step(state, obs, t)

* ``obs``: the observed model state ``[q, qd]`` (10,) =
  ``[x, z, phi, l, theta, xd, zd, phid, ld, thetad]`` [m, rad, m/s, rad/s]
  (possibly noisy);
* ``t``: time since the start of the episode [s] ();
* ``u``: ``[tau, f]`` (2,) [N m, N], finite and inside the actuator limits;
* ``info``: a :class:`StepInfo` (fixed structure, for logging).

The controller is called once per control period and its ``u`` is held
(zero-order hold) until the next call. The robot's sensors are read once
per physics step; a controller with a ``sense`` function gets the readings
between its control steps too (``state = controller.sense(state, obs, t)``,
an estimator's update; the closed loops call it after every physics step
that does not end a control period). Noise is drawn per reading, so the
reading at physics step ``j`` is the same for every controller.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from vlwip_jax.control.pd import pd_control, speed_reference
from vlwip_jax.params import VLWIPParams
from vlwip_jax.tasks import PDGains

__all__ = ["Controller", "StepInfo", "clip_to_limits", "pd_tracking_controller",
           "pd_speed_controller"]


class StepInfo(NamedTuple):
    """Per-step diagnostics.

    Attributes:
      converged: () bool, the controller's own solve converged (True for PD).
      fallback: () bool, the applied control is a fallback (the fresh one
        was non-finite or not trusted).
      iterations: () int32, solver iterations spent (0 for PD).
    """

    converged: jax.Array
    fallback: jax.Array
    iterations: jax.Array


class Controller(NamedTuple):
    """``init(obs0) -> state``; ``step(state, obs, t) -> (state, u, StepInfo)``;
    optionally ``sense(state, obs, t) -> state``.

    Attributes:
      init: builds the controller state from the first observation (10,).
      step: one control step (pure; jit/vmap friendly).
      period: control period [s] (the zero-order-hold interval).
      name: short label ("pd", "mpc").
      sense: ``None``, or a pure update of the state by a sensor reading
        ``obs`` (10,) at time ``t`` [s] between control steps (the applied
        control is unchanged).
    """

    init: Callable[[jax.Array], Any]
    step: Callable[[Any, jax.Array, jax.Array], tuple]
    period: float
    name: str
    sense: Callable[[Any, jax.Array, jax.Array], Any] | None = None


def clip_to_limits(params: VLWIPParams, u: jax.Array) -> jax.Array:
    """``u`` clipped to ``|tau| <= tau_max``, ``|f| <= f_max``."""
    hi = jnp.stack([jnp.asarray(params.tau_max), jnp.asarray(params.f_max)]).astype(u.dtype)
    return jnp.clip(u, -hi, hi)


def _ok_info(dtype=jnp.int32):
    return StepInfo(converged=jnp.asarray(True), fallback=jnp.asarray(False),
                    iterations=jnp.asarray(0, dtype))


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
        hold = jnp.stack([jnp.zeros_like(params.m_b), params.m_b * params.g]).astype(controls.dtype)
        ff = jnp.where(t >= t_plan[-1], hold, controls[k])
        u = pd_control(gains, desired, ff, obs)
        u = jnp.where(jnp.all(jnp.isfinite(u)), u, ff)
        return state, clip_to_limits(params, u), _ok_info()

    return Controller(init=lambda obs0: (), step=step, period=period, name="pd")


def pd_speed_controller(params: VLWIPParams, speed: float, gains: PDGains = PDGains(),
                        period: float = 1e-3) -> Controller:
    """PD driving upright at ``speed`` [m/s] without a plan (T5): the state
    holds the start position ``x0``; desired ``x* = x0 + speed t``."""

    def init(obs0):
        return jnp.asarray(obs0)[0]

    def step(x0, obs, t):
        desired, ff = speed_reference(params, t, speed, x0)
        u = pd_control(gains, desired, ff, obs)
        u = jnp.where(jnp.all(jnp.isfinite(u)), u, ff)
        return x0, clip_to_limits(params, u), _ok_info()

    return Controller(init=init, step=step, period=period, name="pd")
