"""Fixed-step rollouts of the VL-WIP with ``lax.scan``.

Three physics models (``SimConfig.model``):

* ``"contact"`` (default): the complementarity-free contact model on a terrain
  (:func:`vlwip_jax.model.dynamics.contact_step`), semi-implicit Euler, the scheme that
  model is defined in. Default ``dt = 1 ms``: the pendulum's own time scale is
  ``sqrt(l / g) ~ 0.2 s``, 200 steps, and the first-order error of the
  scheme stays well below the model's own error; a 2.4 m/s touchdown moves
  2.4 mm per step. Measured at 1 ms (float64): at rest the wheel carries the
  weight exactly and floats 3e-8 m above the ground (the softplus); rolling
  at 1 m/s under PD the slip is 2e-16 m/s.
* ``"flight"``: no contact, classical RK4 (relative energy drift 3e-13 over
  2 s at 1 ms).
* ``"ground"``: rigid no-slip contact with flat ground (KKT), RK4.

Controls are clipped to the actuator limits and held (zero-order hold) for
``substeps`` physics steps; states are recorded once per control interval.
"""

from __future__ import annotations

import functools
import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from vlwip_jax.model import dynamics
from vlwip_jax.model.contact import ContactParams
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.ocp.integrators import rk4
from vlwip_jax.model.terrain import Flat

__all__ = ["SimConfig", "Trajectory", "rollout", "rollout_policy", "clip_controls", "step"]

MODELS = ("contact", "flight", "ground")


class SimConfig(NamedTuple):
    """Static simulator settings (hashable; changing them recompiles).

    Attributes:
      dt: physics step [s].
      substeps: physics steps per control interval (control period ``dt * substeps``).
      model: ``"contact"``, ``"flight"`` or ``"ground"`` (see module docstring).
      body_inertia: the body's own pitch inertia [kg m^2] (``"contact"`` only;
        0: the template's point mass; see
        :func:`vlwip_jax.model.dynamics.contact_step`).
      contact_sweeps: Gauss-Seidel sweeps of the contact impulses
        (``"contact"`` only; :func:`vlwip_jax.model.contact.impulses`).
    """

    dt: float = 1e-3
    substeps: int = 1
    model: str = "contact"
    body_inertia: float = 0.0
    contact_sweeps: int = 1

    def validate(self) -> "SimConfig":
        if not (isinstance(self.dt, (int, float)) and self.dt > 0):
            raise ValueError(f"SimConfig.dt must be a positive number of seconds, got {self.dt!r}")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(f"SimConfig.substeps must be an int >= 1, got {self.substeps!r}")
        if self.model not in MODELS:
            raise ValueError(f"SimConfig.model must be one of {MODELS}, got {self.model!r}")
        b = self.body_inertia
        if not (isinstance(b, (int, float)) and math.isfinite(b) and b >= 0):
            raise ValueError(f"SimConfig.body_inertia must be a non-negative number of kg m^2, "
                             f"got {b!r}")
        c = self.contact_sweeps
        if not (isinstance(c, int) and not isinstance(c, bool) and c >= 1):
            raise ValueError(f"SimConfig.contact_sweeps must be an int >= 1, got {c!r}")
        if b > 0 and self.model != "contact":
            raise ValueError(f"SimConfig.body_inertia {b!r} needs model='contact', "
                             f"got {self.model!r}")
        return self

    @property
    def control_period(self) -> float:
        return self.dt * self.substeps


class Trajectory(NamedTuple):
    """A simulated trajectory with ``N`` control intervals.

    Attributes:
      t: times [s], (N+1,).
      states: ``[q, qd]`` at each interval boundary, (N+1, 10).
      controls: applied (clipped) controls, (N, 2).
      wheel_force: ground force on the wheel ``[lam_x, lam_z]`` [N], averaged
        over each interval, (N, 2).
      support_force: the same on the body's second set of wheels, (N, 2).
      wheel_gap: wheel-terrain signed distance at the end of each interval [m],
        (N,) (zero for ``"ground"``, the height above ground for ``"flight"``).
    """

    t: jax.Array
    states: jax.Array
    controls: jax.Array
    wheel_force: jax.Array
    support_force: jax.Array
    wheel_gap: jax.Array


def clip_controls(params: VLWIPParams, u: jax.Array) -> jax.Array:
    """Clip ``u = [tau, f]`` to ``|tau| <= tau_max``, ``|f| <= f_max``."""
    limit = jnp.stack([params.tau_max, params.f_max])
    return jnp.clip(u, -limit, limit)


def step(params, terrain, state, u, config: SimConfig, contact_params=None):
    """One physics step of ``config.dt``; returns ``(state, wheel_force,
    support_force, wheel_gap)``. ``u`` is applied as given (clip it first)."""
    zero2 = jnp.zeros(2, state.dtype)
    if config.model == "contact":
        q, qd = dynamics.split_state(state)
        out = dynamics.contact_step(params, terrain, q, qd, u, config.dt, contact_params,
                                    body_inertia=config.body_inertia,
                                    sweeps=config.contact_sweeps)
        new = jnp.concatenate([out.q, out.qd])
        return new, out.wheel_force, out.support_force, out.wheel_gap
    if config.model == "flight":
        new = rk4(dynamics.flight_ode)(params, state, u, config.dt)
        return new, zero2, zero2, new[1] - params.R_w
    # Rigid ground: report the contact force at the start of the step.
    q, qd = dynamics.split_state(state)
    lam = dynamics.ground_dynamics(params, q, qd, u).lam
    new = rk4(dynamics.ground_ode)(params, state, u, config.dt)
    return new, lam, zero2, jnp.zeros((), state.dtype)


def _simulate(params, terrain, state0, control_fn, num_intervals, config, contact_params):
    def interval(state, i):
        t = i * config.control_period
        u = clip_controls(params, control_fn(state, t, i))

        def physics(carry, _):
            s, wf, sf, _gap = carry
            s, wf_k, sf_k, gap = step(params, terrain, s, u, config, contact_params)
            return (s, wf + wf_k, sf + sf_k, gap), None

        zero2 = jnp.zeros(2, state.dtype)
        init = (state, zero2, zero2, jnp.zeros((), state.dtype))
        (state, wf, sf, gap), _ = jax.lax.scan(physics, init, None, length=config.substeps)
        return state, (state, u, wf / config.substeps, sf / config.substeps, gap)

    _, (states, controls, wf, sf, gaps) = jax.lax.scan(
        interval, state0, jnp.arange(num_intervals)
    )
    t = jnp.arange(num_intervals + 1) * config.control_period
    return Trajectory(
        t=t.astype(state0.dtype),
        states=jnp.concatenate([state0[None], states]),
        controls=controls,
        wheel_force=wf,
        support_force=sf,
        wheel_gap=gaps,
    )


def _prepare(params, terrain, state0, config, contact_params):
    if not isinstance(params, VLWIPParams):
        raise TypeError(f"params must be a VLWIPParams, got {type(params).__name__}")
    config = (config or SimConfig()).validate()
    state0 = jnp.asarray(state0, dtype=jnp.result_type(float))
    if state0.shape != (2 * dynamics.NQ,):
        raise ValueError(
            f"state0 must have shape (10,) = [q, qd]; got {state0.shape} "
            "(vmap the rollout for a batch)"
        )
    terrain = Flat() if terrain is None else terrain
    contact_params = ContactParams() if contact_params is None else contact_params
    return terrain, state0, config, contact_params


def rollout(
    params: VLWIPParams,
    terrain,
    state0: jax.Array,
    controls: jax.Array,
    config: SimConfig | None = None,
    contact_params: ContactParams | None = None,
) -> Trajectory:
    """Open-loop rollout.

    Args:
      params: robot parameters.
      terrain: a terrain pytree (:mod:`vlwip_jax.model.terrain`); ``None`` is flat.
      state0: initial ``[q, qd]``, (10,).
      controls: ``[tau, f]`` per control interval, (N, 2); each is clipped to
        the limits and held for ``config.substeps`` physics steps.
      config: :class:`SimConfig` (static).
      contact_params: :class:`ContactParams` for the ``"contact"`` model.

    Returns:
      A :class:`Trajectory` with ``N`` intervals.
    """
    terrain, state0, config, contact_params = _prepare(params, terrain, state0, config, contact_params)
    controls = jnp.asarray(controls, dtype=state0.dtype)
    if controls.ndim != 2 or controls.shape[1] != dynamics.NU:
        raise ValueError(f"controls must have shape (N, 2) = [tau, f]; got {controls.shape}")
    return _rollout_jit(params, terrain, state0, controls, contact_params, config)


@functools.partial(jax.jit, static_argnames=("config",))
def _rollout_jit(params, terrain, state0, controls, contact_params, config):
    fn = lambda state, t, i: controls[i]
    return _simulate(params, terrain, state0, fn, controls.shape[0], config, contact_params)


def rollout_policy(
    params: VLWIPParams,
    terrain,
    state0: jax.Array,
    policy: Callable[[jax.Array, jax.Array], jax.Array],
    num_intervals: int,
    config: SimConfig | None = None,
    contact_params: ContactParams | None = None,
) -> Trajectory:
    """Closed-loop rollout under a feedback policy ``u = policy(state, t)``,
    evaluated once per control interval (zero-order hold in between).

    ``policy`` must be a pure JAX function; pass a hashable one (a module-level
    function or a ``functools.partial`` of one) to reuse the compilation.
    """
    terrain, state0, config, contact_params = _prepare(params, terrain, state0, config, contact_params)
    if not (isinstance(num_intervals, int) and num_intervals >= 1):
        raise ValueError(f"num_intervals must be an int >= 1, got {num_intervals!r}")
    return _rollout_policy_jit(params, terrain, state0, contact_params, policy, num_intervals, config)


@functools.partial(jax.jit, static_argnames=("policy", "num_intervals", "config"))
def _rollout_policy_jit(params, terrain, state0, contact_params, policy, num_intervals, config):
    fn = lambda state, t, i: policy(state, t)
    return _simulate(params, terrain, state0, fn, num_intervals, config, contact_params)
