"""Simulators: the JAX rollout of the VL-WIP model (MuJoCo and MJX arrive later)."""

from vlwip_jax.sim.integrators import euler_step, rk4_step
from vlwip_jax.sim.rollout import SimConfig, Trajectory, clip_controls, rollout, rollout_policy, step

__all__ = [
    "SimConfig", "Trajectory", "rollout", "rollout_policy", "clip_controls", "step",
    "rk4_step", "euler_step",
]
