"""Simulators: the JAX contact rollout, the MuJoCo model generated from the same parameters, and closed loops in C MuJoCo and MJX."""

from vlwip_jax.sim.rollout import SimConfig, Trajectory, clip_controls, rollout, rollout_policy, step

__all__ = [
    "SimConfig", "Trajectory", "rollout", "rollout_policy", "clip_controls", "step",
]
