"""Smooth losses of a batch of episode :class:`~vlwip_jax.tuning.episode.Record`\\ s.

* T5 (``"terrain"``): per episode ``mean_t thetad^2 + fall_weight * mean_t
  fall_excess(theta)`` [rad^2/s^2]; the fall cost is a softplus of ``|theta|``
  beyond a threshold, integrated over time, so falling earlier costs more and
  the loss has no jump where an episode starts to fall.
* T4 (``"noise"``): per episode the smoothed L2 distance of the final state
  from the T1 goal over ``[x, theta, xd, ld, thetad]`` (the sweep's metric,
  ``sqrt(|e|^2 + eps^2)``) plus the same fall cost.

Both averaged over the batch. :func:`batch_metrics` gives the sweeps' own
(non-smooth) numbers for reporting: mean ``|thetad|`` over the steps before a
fall, falls, final error at the fall or the end.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from vlwip_jax.tasks import DriveTask, NoiseSweep, TerrainSweep
from vlwip_jax.tuning.episode import Record

__all__ = ["episode_loss", "batch_loss", "batch_metrics", "goal_vector"]


def goal_vector(dtype=float):
    """The T1 goal state (10,) (``x = x_goal``, the rest compared at 0)."""
    g = np.zeros(10)
    g[0] = DriveTask().x_goal
    return jnp.asarray(g, dtype)


def episode_loss(task: str, rec: Record, fall_weight: float, error_eps: float = 1e-3,
                 speed_weight: float = 0.0):
    """Smooth loss of one episode (see module doc); () array. T5 with
    ``speed_weight`` > 0 adds ``speed_weight * mean_t (xd - target_speed)^2``
    (units: (rad/s)^2 per (m/s)^2; 0, the default, is the task's own loss)."""
    steps = rec.steps.astype(rec.sum_thetad2.dtype)
    fall = fall_weight * rec.fall_cost / steps
    if task == "terrain":
        v = TerrainSweep().target_speed
        speed = (rec.sum_xd2 - 2.0 * v * rec.sum_xd) / steps + v * v
        return rec.sum_thetad2 / steps + fall + speed_weight * speed
    if task == "noise":
        comp = jnp.asarray(NoiseSweep().metric_components)
        e = (rec.final_state - goal_vector(rec.final_state.dtype))[comp]
        return jnp.sqrt(e @ e + error_eps**2) + fall
    raise ValueError(f"task must be 'terrain' or 'noise', got {task!r}")


def batch_loss(task: str, recs: Record, fall_weight: float, error_eps: float = 1e-3,
               speed_weight: float = 0.0):
    """Mean :func:`episode_loss` over a batch of records (leading axis B)."""
    import jax

    return jnp.mean(jax.vmap(lambda r: episode_loss(task, r, fall_weight, error_eps,
                                                    speed_weight))(recs))


def batch_metrics(task: str, recs: Record) -> dict:
    """The sweeps' metrics per episode (NumPy, (B,)): ``falls`` (bool),
    ``mean_abs_thetad`` [rad/s] (T5) or ``final_error`` (T4, at the fall or the end)."""
    fell = np.asarray(recs.fell)
    out = {"fell": fell}
    if task == "terrain":
        out["mean_abs_thetad"] = (np.asarray(recs.sum_abs_thetad_alive)
                                  / np.maximum(np.asarray(recs.alive_steps), 1))
    else:
        comp = list(NoiseSweep().metric_components)
        final = np.asarray(recs.fall_state)
        out["final_error"] = np.linalg.norm(final[:, comp] - np.asarray(goal_vector())[comp], axis=1)
    return out
