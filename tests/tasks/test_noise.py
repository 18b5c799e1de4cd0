"""T4's MPC problem (vlwip_jax.tasks.noise): the tracking weights as data."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.model.params import default_params
from vlwip_jax.tasks import CostWeights, drive_data, lqr_cost_to_go
from vlwip_jax.tasks.common import hold_control_value
from vlwip_jax.tasks.noise import GOAL_WEIGHTS, GoalTracking, goal_cost, goal_problem

P = default_params()


def test_goal_cost_is_the_lqr_cost_to_go_traced_or_not():
    """Concrete weights: the value iteration's ``P`` exactly; traced ones
    (under jit): the doubling's, the same to 1e-9; one problem for both."""
    w = dict(GoalTracking().weights(), q_x=7.0, q_theta=12.0)
    y_ref = np.array([1.0, P.l_nominal, 0.0, 0.0, 0.0, 0.0])
    q = np.array([w[n] for n in GOAL_WEIGHTS])
    ref = lqr_cost_to_go(P, y_ref, hold_control_value(P), 0.05, np.diag(q), CostWeights().matrix())
    concrete = goal_cost(GoalTracking(), P, 1.0, 0.05, w)
    assert np.array_equal(np.asarray(concrete.P), ref)
    traced = jax.jit(lambda w: goal_cost(GoalTracking(), P, 1.0, 0.05, w))(w)
    np.testing.assert_allclose(np.asarray(traced.P), ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
    assert goal_problem(20, 1.0, GoalTracking(q_x=7.0), P) is goal_problem(20, 1.0, GoalTracking(), P)
    d = drive_data(P)._replace(dt=jnp.asarray(0.05), cost=concrete)
    e = jnp.asarray([0.9, P.l_nominal, 0.0, 0.0, 0.0, 0.0])  # 10 cm short of the goal
    stage = float(goal_problem(20, 1.0, GoalTracking(), P).stage_cost(e, jnp.zeros(2), 0, d))
    np.testing.assert_allclose(stage, 0.05 * 7.0 * 0.01, rtol=1e-12)


@pytest.mark.parametrize("weights, match", [
    (dict(GoalTracking().weights(), q_x=-3.0), "q_x"),
    (dict(GoalTracking().weights(), q_l=float("inf")), "q_l"),
    (dict(GoalTracking().weights(), extra=1.0), "keys"),
])
def test_bad_weights_are_named(weights, match):
    with pytest.raises(ValueError, match=match):
        goal_cost(GoalTracking(), P, 1.0, 0.05, weights)
    with pytest.raises(ValueError, match=match):
        GoalTracking().with_weights(weights)
