"""Simulators of the VL-WIP, and closed loops that run a controller in them.

* :mod:`~vlwip_jax.sim.rollout` -- the template model in JAX (``lax.scan``;
  contact, flight or rigid-ground physics), differentiable and vmap-able;
* :mod:`~vlwip_jax.sim.mujoco_model` -- the MuJoCo robot generated from the
  same :class:`~vlwip_jax.model.params.VLWIPParams` (real box body);
* :mod:`~vlwip_jax.sim.closed_loop` -- one episode of any
  :class:`~vlwip_jax.controller.Controller` in C MuJoCo or MJX;
* :mod:`~vlwip_jax.sim.batched` -- many episodes at once (C MuJoCo threads
  or one jitted MJX batch), for the sweeps.
"""

from vlwip_jax.sim.rollout import SimConfig, Trajectory, clip_controls, rollout, rollout_policy, step

__all__ = [
    "SimConfig", "Trajectory", "rollout", "rollout_policy", "clip_controls", "step",
]
