"""What a tuning tunes (vlwip_jax.tuning.parameters): the PD's gains as
before, the MPC's tracking weights by the MPC's own names and defaults."""

import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.control.mpc import NOISE_TRACKING, SPEED_TRACKING
from vlwip_jax.tasks import GOAL_WEIGHTS, SPEED_WEIGHTS
from vlwip_jax.tuning import gains as gains_lib
from vlwip_jax.tuning.parameters import tunable


def test_pd_values_are_the_log_gains_of_before():
    pd = tunable("pd", "terrain")
    theta = {n: jnp.asarray(v) for n, v in zip(gains_lib.GAIN_NAMES, [-50.0, 50.0, 0.0, 1.0,
                                                                     -1.0, 0.3])}
    bound = float(np.log(10.0))
    old = gains_lib.gains_dict(gains_lib.gains_from(gains_lib.project(theta, bound)))
    assert pd.floats(theta, bound) == old  # bit for bit
    assert pd.floats(pd.zero(), bound) == gains_lib.gains_dict(gains_lib.gains_from(
        gains_lib.zero_theta()))


@pytest.mark.parametrize("task, names, tracking", [("terrain", SPEED_WEIGHTS, SPEED_TRACKING),
                                                   ("noise", GOAL_WEIGHTS, NOISE_TRACKING)])
def test_mpc_values_are_its_tracking_weights(task, names, tracking):
    mpc = tunable("mpc", task)
    assert mpc.names == names and mpc.reference == tracking.weights()
    assert mpc.floats(mpc.zero(), 1.0) == tracking.weights()
    up = mpc.floats({n: jnp.asarray(9.0) for n in names}, np.log(10.0))
    for n in names:  # inside the box, positive
        assert up[n] == pytest.approx(10.0 * tracking.weights()[n])


def test_unknown_controller_or_task_is_named():
    with pytest.raises(ValueError, match="lqr"):
        tunable("lqr", "terrain")
    with pytest.raises(ValueError, match="swamp"):
        tunable("mpc", "swamp")
