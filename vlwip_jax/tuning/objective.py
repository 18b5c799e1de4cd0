"""The training objective: ``theta -> (loss, records)`` over a fixed batch.

``theta`` is the log-ratio pytree of the controller's
:class:`~vlwip_jax.tuning.parameters.Tunable` (the PD's gains or the MPC's
tracking weights); the batch
is :func:`vlwip_jax.tuning.tasks.make_batch` of the settings' seeds and
levels; the loss :func:`vlwip_jax.tuning.losses.batch_loss`.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.tuning.episode import EpisodeConfig, EpisodeData, run_episode
from vlwip_jax.tuning.losses import batch_loss, episode_loss
from vlwip_jax.tuning.settings import TuneSettings
from vlwip_jax.tuning.parameters import tunable
from vlwip_jax.tuning.tasks import controller_factory, make_batch

__all__ = ["episode_config", "objective", "training_batch", "check_batch", "loss_and_grad"]


def episode_config(settings: TuneSettings, duration: float | None = None,
                   robot: VLWIPParams | None = None) -> EpisodeConfig:
    robot = VLWIPParams() if robot is None else robot
    return EpisodeConfig(duration=settings.episode if duration is None else duration,
                         dt=settings.dt, segment_steps=settings.segment_steps,
                         truncate_segments=settings.truncate_segments,
                         fall_threshold=settings.fall_threshold, fall_width=settings.fall_width,
                         body_inertia=settings.plant_body_inertia(robot))


def _factory(settings: TuneSettings, robot: VLWIPParams, plan):
    factory = controller_factory(settings.controller, settings.task, robot, plan,
                                 pd_period=settings.pd_period, mpc_period=settings.mpc_period)
    return factory, tunable(settings.controller, settings.task)


def training_batch(settings: TuneSettings, robot: VLWIPParams) -> EpisodeData:
    seeds = range(settings.first_seed, settings.first_seed + settings.train_seeds)
    return make_batch(settings.task, robot, seeds, settings.resolved_levels())


def check_batch(settings: TuneSettings, robot: VLWIPParams) -> EpisodeData:
    """The held-out batch (``settings.check_seeds`` episodes from
    ``check_first_seed``, the training levels cycled)."""
    seeds = range(settings.check_first_seed, settings.check_first_seed + settings.check_seeds)
    return make_batch(settings.task, robot, seeds, settings.resolved_levels())


def objective(settings: TuneSettings, robot: VLWIPParams, plan=None,
              config: EpisodeConfig | None = None) -> Callable:
    """``f(theta, batch) -> (loss, records)`` (pure; jit and grad it)."""
    factory, param = _factory(settings, robot, plan)
    config = episode_config(settings, robot=robot) if config is None else config

    def f(theta, batch: EpisodeData):
        controller = factory(param.values(theta, settings.log_bound))
        recs = jax.vmap(lambda d: run_episode(controller, robot, d, config))(batch)
        return batch_loss(settings.task, recs, settings.fall_weight,
                          speed_weight=settings.speed_weight), recs

    return f


def loss_and_grad(settings: TuneSettings, robot: VLWIPParams, plan=None,
                  config: EpisodeConfig | None = None) -> Callable:
    """``g(theta, batch) -> ((loss, records), grads, dropped)``: the batch
    loss and its gradient; with ``settings.episode_clip`` each episode's
    gradient is first clipped to that norm (then the mean is taken), and an
    episode whose gradient is not finite counts as zero; ``dropped`` () int32
    is how many did (0 without the clip: a non-finite episode makes the
    whole gradient non-finite)."""
    if settings.episode_clip is None:
        f = jax.value_and_grad(objective(settings, robot, plan, config), has_aux=True)

        def whole(theta, batch):
            out, grads = f(theta, batch)
            return out, grads, jnp.zeros((), jnp.int32)
        return whole
    factory, param = _factory(settings, robot, plan)
    config = episode_config(settings, robot=robot) if config is None else config
    clip = settings.episode_clip

    def one(theta, d):
        controller = factory(param.values(theta, settings.log_bound))
        rec = run_episode(controller, robot, d, config)
        return episode_loss(settings.task, rec, settings.fall_weight,
                            speed_weight=settings.speed_weight), rec

    def g(theta, batch):
        (losses, recs), grads = jax.vmap(jax.value_and_grad(one, has_aux=True),
                                         in_axes=(None, 0))(theta, batch)
        norm = jnp.sqrt(sum(jnp.square(v) for v in grads.values()))  # (B,)
        scale = jnp.minimum(1.0, clip / jnp.maximum(norm, 1e-30))
        # an episode whose gradient is not finite (e.g. an MPC planning from
        # a fallen state) votes nothing instead of spoiling the batch
        finite = jnp.isfinite(norm)
        grads = {k: jnp.mean(jnp.where(finite, v * scale, 0.0)) for k, v in grads.items()}
        return (jnp.mean(losses), recs), grads, jnp.sum(~finite).astype(jnp.int32)

    return g
