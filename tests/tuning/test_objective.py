"""The batch objective: an episode whose gradient is not finite is left out
of the mean and counted, not hidden."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.tuning import gains as gains_lib
from vlwip_jax.tuning.objective import loss_and_grad, training_batch
from vlwip_jax.tuning.settings import TuneSettings

SETTINGS = TuneSettings(task="noise", train_seeds=2, steps=1, episode=0.2, segment_steps=20,
                        levels=(0.05,), episode_clip=1e6)


def test_a_non_finite_episode_gradient_is_dropped_and_counted(robot, plan):
    g = jax.jit(loss_and_grad(SETTINGS, robot, plan))
    batch = training_batch(SETTINGS, robot)
    theta = gains_lib.zero_theta()
    _, grads, dropped = g(theta, batch)
    assert int(dropped) == 0
    # the second episode's readings are NaN: the controller applies no NaN (its
    # loss stays finite) but that episode's gradient is not finite
    bad = batch._replace(sigma=batch.sigma.at[1].set(jnp.nan))
    _, grads_bad, dropped_bad = g(theta, bad)
    assert int(dropped_bad) == 1
    # the mean over the batch counts it as zero: half the first episode's gradient
    one = dataclasses.replace(SETTINGS, train_seeds=1)
    _, grads_one, _ = jax.jit(loss_and_grad(one, robot, plan))(
        theta, jax.tree.map(lambda a: a[:1], batch))
    for k in grads_one:
        np.testing.assert_allclose(grads_bad[k], 0.5 * grads_one[k], rtol=1e-10, atol=1e-14)
    # without the per-episode clip there is nothing to drop
    whole = dataclasses.replace(SETTINGS, episode_clip=None)
    assert int(jax.jit(loss_and_grad(whole, robot, plan))(theta, batch)[2]) == 0
