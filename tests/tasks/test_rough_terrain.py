"""T5's MPC problem (vlwip_jax.tasks.rough_terrain)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.model.params import default_params
from vlwip_jax.tasks import drive_data
from vlwip_jax.tasks.rough_terrain import SpeedTracking, speed_problem

P = default_params()


def test_speed_problem_terminal_cost_is_lqr_cost_to_go():
    """The T5 terminal cost is the LQR cost-to-go: positive definite on
    ``[l, theta, xd, ld, thetad]``, zero at the target, blind to ``x``; the
    old minimum-energy / terminal-equality problem stays available."""
    prob = speed_problem(20, 1.0, SpeedTracking(), P, 1.0)
    assert prob.terminal_eq is None
    d = drive_data(P)._replace(dt=jnp.asarray(0.05))
    target = jnp.asarray([3.0, P.l_nominal, 0.0, 1.0, 0.0, 0.0])
    assert abs(float(prob.terminal_cost(target, d))) < 1e-12
    hess = np.asarray(jax.hessian(prob.terminal_cost)(target, d))
    np.testing.assert_allclose(hess[0], 0.0, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(hess[1:, 1:]) > 0)
    old = speed_problem(20, 1.0, SpeedTracking(terminal="equality"))
    np.testing.assert_allclose(old.terminal_eq(target, d), 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="terminal"):
        speed_problem(20, 1.0, SpeedTracking(terminal="soft"))


def test_speed_problem_is_one_object_per_set_of_numbers():
    """Cached on its numbers (they are baked into the cost): one compile."""
    assert speed_problem(20, 1.0, SpeedTracking(), P, 1.0) is speed_problem(20, 1.0)
    assert speed_problem(20, 1.0) is not speed_problem(20, 0.5)
