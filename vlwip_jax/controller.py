"""The controller interface shared by every closed loop (C MuJoCo, MJX, sweeps).

It sits below :mod:`vlwip_jax.sim` and :mod:`vlwip_jax.control`: the closed
loops run controllers, the controllers implement it, neither imports the other.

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
import numpy as np
from jax.flatten_util import ravel_pytree

from vlwip_jax.model.params import VLWIPParams

__all__ = ["Controller", "StepInfo", "FlatController", "flat_controller", "clip_to_limits",
           "ok_info"]


class StepInfo(NamedTuple):
    """Per-step diagnostics.

    Attributes:
      converged: () bool, the controller's own solve converged (True for PD).
      fallback: () bool, the applied control is a fallback (the fresh one
        was non-finite or not trusted).
      iterations: () int32, solver iterations spent (0 for PD).
      rejected: () int32, sensor readings rejected as implausible since the
        last step, this step's included (a reading gate's or an estimator's
        count; 0 where nothing gates).
    """

    converged: jax.Array
    fallback: jax.Array
    iterations: jax.Array
    rejected: jax.Array = np.int32(0)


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


def ok_info(dtype=jnp.int32) -> StepInfo:
    """A converged step with no fallback and no solver iterations (a PD's)."""
    return StepInfo(converged=jnp.asarray(True), fallback=jnp.asarray(False),
                    iterations=jnp.asarray(0, dtype))




class FlatController(NamedTuple):
    """A controller whose state travels as one flat vector between steps.

    Attributes:
      state: (S,) the state, flattened (leaves cast to their common dtype).
      step: ``(flat, obs, t) -> (flat, u, info)``, pure (jit it).
      sense: ``(flat, obs, t) -> flat``, or ``None``.
      unflatten: ``flat -> state``, the controller's own pytree.
    """

    state: jax.Array
    step: Callable
    sense: Callable | None
    unflatten: Callable


def flat_controller(controller: Controller, state) -> FlatController:
    """``controller`` from ``state`` (its ``init``'s output) with the state as
    one vector: a loop that calls a jitted step from Python pays XLA's
    dispatch per argument leaf (tens of microseconds for an MPC state of
    dozens of arrays), one flat buffer costs one. Inside the jitted step the
    vector is split back into the pytree and re-joined: a copy of a few
    kilobytes. Integer and boolean leaves go through the common float dtype
    and back, exactly (counters far below 2**53)."""
    flat, unflatten = ravel_pytree(state)

    def step(f, obs, t):
        new, u, info = controller.step(unflatten(f), obs, t)
        return ravel_pytree(new)[0], u, info

    def sense(f, obs, t):
        return ravel_pytree(controller.sense(unflatten(f), obs, t))[0]

    return FlatController(state=flat, step=step, unflatten=unflatten,
                          sense=None if controller.sense is None else sense)
