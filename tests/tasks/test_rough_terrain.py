"""T5's MPC problem (vlwip_jax.tasks.rough_terrain)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.model.params import default_params
from vlwip_jax.tasks import CostWeights, drive_data, lqr_cost_to_go
from vlwip_jax.tasks.common import hold_control_value
from vlwip_jax.tasks.rough_terrain import SPEED_WEIGHTS, SpeedTracking, speed_cost, speed_problem

P = default_params()


def _data(tracking=SpeedTracking(), weights=None):
    return drive_data(P)._replace(dt=jnp.asarray(0.05),
                                  cost=speed_cost(tracking, P, 1.0, 0.05, weights))


def test_speed_problem_terminal_cost_is_lqr_cost_to_go():
    """The T5 terminal cost is the LQR cost-to-go: positive definite on
    ``[l, theta, xd, ld, thetad]``, zero at the target, blind to ``x``; the
    old minimum-energy / terminal-equality problem stays available."""
    prob = speed_problem(20, 1.0, SpeedTracking(), P)
    assert prob.terminal_eq is None
    d = _data()
    target = jnp.asarray([3.0, P.l_nominal, 0.0, 1.0, 0.0, 0.0])
    assert abs(float(prob.terminal_cost(target, d))) < 1e-12
    hess = np.asarray(jax.hessian(prob.terminal_cost)(target, d))
    np.testing.assert_allclose(hess[0], 0.0, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(hess[1:, 1:]) > 0)
    old = speed_problem(20, 1.0, SpeedTracking(terminal="equality"))
    np.testing.assert_allclose(old.terminal_eq(target, d), 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="terminal"):
        speed_problem(20, 1.0, SpeedTracking(terminal="soft"))
    with pytest.raises(ValueError, match="DriveData.cost"):  # weights are data: none, no cost
        prob.terminal_cost(target, drive_data(P))


def test_speed_cost_is_the_lqr_cost_to_go_of_its_weights():
    """``P`` of the data (doubling, differentiable) is the value iteration's
    of the same stage cost, at the default weights and at others; the stage
    cost reads ``Q`` from the data."""
    y_ref = np.array([0.0, P.l_nominal, 0.0, 1.0, 0.0, 0.0])
    for w in (SpeedTracking().weights(), dict(SpeedTracking().weights(), q_thetad=5.0, q_l=20.0)):
        q = np.array([0.0] + [w[n] for n in SPEED_WEIGHTS])
        ref = lqr_cost_to_go(P, y_ref, hold_control_value(P), 0.05, np.diag(q),
                             CostWeights().matrix())
        c = speed_cost(SpeedTracking(), P, 1.0, 0.05, w)
        np.testing.assert_allclose(np.asarray(c.P), ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
        np.testing.assert_allclose(np.asarray(c.q), q)
    prob = speed_problem(20, 1.0)
    y = jnp.asarray([0.0, P.l_nominal, 0.1, 1.0, 0.0, 0.0])  # theta off by 0.1 rad
    u = jnp.zeros(2)
    base = float(prob.stage_cost(y, u, 0, _data()))
    double = float(prob.stage_cost(y, u, 0, _data(weights=dict(SpeedTracking().weights(),
                                                               q_theta=60.0))))
    np.testing.assert_allclose(double, 2 * base, rtol=1e-12)  # dt q_theta 0.1^2, nothing else


def test_speed_problem_is_one_object_per_static_part():
    """Cached on the static settings, not the weights (data): one compile."""
    assert speed_problem(20, 1.0, SpeedTracking(), P) is speed_problem(20, 1.0)
    assert speed_problem(20, 1.0, SpeedTracking(q_theta=5.0, q_thetad=2.0)) is speed_problem(20, 1.0)
    assert speed_problem(20, 1.0) is not speed_problem(20, 0.5)
    assert speed_problem(20, 1.0) is not speed_problem(20, 1.0, SpeedTracking(effort="deviation"))


@pytest.mark.parametrize("weights, match", [
    (dict(SpeedTracking().weights(), q_theta=-1.0), "q_theta"),
    (dict(SpeedTracking().weights(), q_xd=float("nan")), "q_xd"),
    ({"q_theta": 1.0}, "keys"),
])
def test_bad_weights_are_named(weights, match):
    with pytest.raises(ValueError, match=match):
        speed_cost(SpeedTracking(), P, 1.0, 0.05, weights)
    with pytest.raises(ValueError, match=match):
        SpeedTracking().with_weights(weights)
