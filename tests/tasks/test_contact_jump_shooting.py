"""Multiple shooting on the contact-implicit jump: the straight-line knots
know the start and the goal and encode no take-off; whatever a shooting
solve reaches, its plan re-simulates and its status tells the truth."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from vlwip_jax.model.contact import ContactParams  # noqa: E402
from vlwip_jax.model.params import default_params  # noqa: E402
from vlwip_jax.model.state import S  # noqa: E402
from vlwip_jax.tasks import contact_jump as cj  # noqa: E402
from vlwip_jax.tasks import contact_jump_shooting as cjs  # noqa: E402

P = default_params()
TASK = cj.ContactJumpTask()


def _problem(task=TASK):
    return cj.contact_jump_problem(task.intervals, task.substeps, task.physics_step)


def test_the_straight_line_guess_knows_start_and_goal_and_no_take_off():
    X = cjs.straight_line_guess(P, TASK)
    N, T, R = TASK.intervals, TASK.horizon, float(P.R_w)
    assert X.shape == (N + 1, 10)
    np.testing.assert_array_equal(X[0], TASK.start_state(P))
    goal = np.asarray(_problem().terminal_eq(jnp.asarray(X[-1]), cj.contact_jump_data(P, TASK)))
    np.testing.assert_allclose(goal, 0.0, atol=1e-12)  # at rest at the goal, upright
    # every knot at standing height: no take-off, flight or touchdown encoded
    np.testing.assert_array_equal(X[:, S.z], R)
    np.testing.assert_array_equal(X[:, S.zd], 0.0)
    assert np.all(np.diff(X[:, S.x]) >= 0)
    # the speeds are the positions' time derivative (central differences, whose
    # error on the cubic is x''' dt^2 / 6 = 2 x_goal dt^2 / T^3) and the wheel
    # rolls without slip
    dt = T / N
    np.testing.assert_allclose((X[2:, S.x] - X[:-2, S.x]) / (2 * dt), X[1:-1, S.xd],
                               rtol=0, atol=1.01 * 2 * TASK.x_goal * dt**2 / T**3)
    np.testing.assert_allclose(X[:, S.phid] * R, X[:, S.xd], atol=1e-12)


@pytest.mark.slow
def test_a_multiple_shooting_level_returns_a_plan_the_simulator_reproduces():
    """Whatever the shooting solve reaches from the straight-line knots (on
    the pit it does not close its defects: docs/planning.md), the plan it
    returns is a rollout of its controls in the JAX simulator, and it says
    whether it converged."""
    from vlwip_jax.experiments.contact_planning import resimulate
    from vlwip_jax.ocp.problem import Status

    options = cjs.CONTACT_JUMP_SHOOTING_OPTIONS._replace(
        solver=cjs.CONTACT_JUMP_SHOOTING_OPTIONS.solver._replace(max_total_iterations=20))
    sol, data = cjs.solve_level_shooting(P, TASK, options=options)
    assert float(data.contact.smoothing) == ContactParams().smoothing
    check = resimulate(P, TASK, np.asarray(sol.states), np.asarray(sol.controls))
    assert check.knot_error < 1e-6
    viol = float(sol.max_violation)
    assert bool(sol.converged) == (Status(int(sol.status)) == Status.CONVERGED)
    assert not bool(sol.converged) or viol <= options.solver.constraint_tol
