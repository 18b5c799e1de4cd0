"""Small, fast fixtures: flat ground (quick to compile), a hand-made T1-like plan."""

import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.tasks import DriveTask


@pytest.fixture(scope="session")
def robot():
    return VLWIPParams()


@pytest.fixture(scope="session")
def plan(robot):
    """A stand-in for the T1 plan: ramp x to 0.2 m over 0.5 s, then hold."""
    t = np.linspace(0.0, 0.5, 6)
    states = np.tile(DriveTask().start_state(robot), (6, 1))
    states[:, 0] = 0.2 * t / 0.5
    states[:-1, 5] = 0.2 / 0.5
    controls = np.tile([0.0, float(robot.m_b * robot.g)], (5, 1))
    return jnp.asarray(t), jnp.asarray(states), jnp.asarray(controls)
