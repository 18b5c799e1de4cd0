"""The contact-implicit jump's horizon by gradient: the free-step problem is
the walk's at 1 ms, the snapped horizon is whole physics steps per interval,
a plan resamples onto another grid, and (slow) ``dJ*/dT`` against central
differences of re-solved costs on a small contact problem."""


import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from vlwip_jax.model.params import default_params  # noqa: E402
from vlwip_jax.model.state import S  # noqa: E402
from vlwip_jax.ocp import augmented_lagrangian as al  # noqa: E402
from vlwip_jax.ocp.sensitivity import least_squares_multipliers  # noqa: E402
from vlwip_jax.tasks import contact_jump as cj  # noqa: E402
from vlwip_jax.tasks.common import hold_control  # noqa: E402
from vlwip_jax.tasks import contact_walk as cw  # noqa: E402
from vlwip_jax.tasks import contact_timing as ct  # noqa: E402

P = default_params()
TASK = cj.ContactJumpTask()


@pytest.mark.parametrize("how", ct.SNAP_MODES)
@pytest.mark.parametrize("horizon", [1.37, 2.3, 2.4567, 3.01])
def test_the_snapped_horizon_is_whole_physics_steps_per_interval(horizon, how):
    t = ct.snap_task(TASK, horizon, how)
    steps = t.horizon / t.intervals / t.physics_step
    assert abs(steps - round(steps)) < 1e-9 and t.substeps == round(steps) >= 1
    grid = t.physics_step * (TASK.substeps if how == "intervals" else TASK.intervals)
    assert abs(t.horizon - horizon) <= 0.5 * grid + 1e-12
    if how == "intervals":
        assert t.substeps == TASK.substeps
    else:
        assert t.intervals == TASK.intervals
    assert ct.snap_task(TASK, 2.3, how) == TASK  # the default grid is a fixed point


def test_bad_snaps_are_refused():
    with pytest.raises(ValueError, match="snap must be one of"):
        ct.snap_task(TASK, 2.3, "nearest")
    with pytest.raises(ValueError, match="horizon must be positive"):
        ct.snap_task(TASK, -1.0)
    with pytest.raises(ValueError, match="snap must be one of"):
        ct.optimize_contact_horizon(P, TASK, None, snap="nearest")
    with pytest.raises(ValueError, match="outside the bounds"):
        ct.optimize_contact_horizon(P, TASK, None, bounds=(2.5, 3.0))


def test_resample_keeps_relative_time():
    N, n = 10, 10
    X = jnp.arange(N + 1.0)[:, None] * jnp.ones((1, n))
    U = jnp.arange(N * 2.0).reshape(N, 2)
    K = jnp.arange(N * 2.0 * n).reshape(N, 2, n)
    sol = _solution(X, U, K)
    same = ct.resample(sol, N)
    for a, b in ((same.states, X), (same.controls, U), (same.gains, K)):
        np.testing.assert_array_equal(a, b)
    up = ct.resample(sol, 2 * N)  # every interval split in two
    np.testing.assert_array_equal(up.controls[::2], U)
    np.testing.assert_array_equal(up.controls[1::2], U)
    assert up.states.shape == (2 * N + 1, n) and up.gains.shape == (2 * N, 2, n)
    np.testing.assert_array_equal(up.states[::2], X)
    down = ct.resample(sol, 5)
    np.testing.assert_array_equal(down.states, X[::2])


def _solution(X, U, K):
    from vlwip_jax.ocp.problem import Multipliers, Solution
    m = Multipliers(jnp.zeros((U.shape[0], 0)), jnp.zeros((U.shape[0], 0)), jnp.zeros(0),
                    jnp.zeros(5))
    z = jnp.asarray(0.0)
    return Solution(X, U, K, m, m, z, z, 0, 0, True, 0)


def test_the_free_step_problem_is_the_walks_at_one_millisecond():
    """With ``dt = 23 ms`` the data's physics step ``dt / 23`` is 1 ms to the
    bit, so the free problem's interval is the walk's bit for bit; at
    another ``dt`` it is a different simulator (a longer physics step)."""
    data = cj.contact_jump_data(P, TASK)
    assert float(data.dt) / TASK.substeps == TASK.physics_step
    free, fixed = ct.free_step_problem(TASK.intervals, TASK.substeps), cj.contact_jump_problem(
        TASK.intervals, TASK.substeps, TASK.physics_step)
    s = np.asarray(TASK.start_state(P), float)
    s[S.xd] = 1.5
    s, u = jnp.asarray(s), jnp.asarray([0.8, 70.0])
    step = jax.jit(lambda f, d: f(s, u, jnp.int32(0), d), static_argnums=0)
    np.testing.assert_array_equal(step(free.dynamics, data), step(fixed.dynamics, data))
    longer = ct.horizon_data(data, 2.5, TASK.intervals)
    assert not np.allclose(step(free.dynamics, longer), step(fixed.dynamics, data))


@pytest.mark.slow
def test_horizon_gradient_matches_central_differences_of_re_solves():
    """Standing still for 0.23 s (10 intervals of 23 ms, the goal the start):
    the solve converges, and ``dJ*/dT`` (least-squares multipliers, the
    feedback-policy rollout) agrees with central differences of warm
    re-solves at ``T +- 10 ms`` (the physics step with it); the solver's own
    multipliers are finite (5.3 min on one core, most of it
    compilation)."""
    task = cj.ContactJumpTask(step_height=0.001, step_position=0.015, x_goal=0.03,
                              horizon=0.23, intervals=10)
    N = task.intervals
    opts = cw.CONTACT_JUMP_SOLVER_OPTIONS._replace(constraint_tol=1e-6, penalty_scale=3.0,
                                                   stall_ratio=0.5, max_outer_iterations=30,
                                                   max_total_iterations=2000)
    problem = ct.free_step_problem(N, task.substeps)
    x0 = jnp.asarray(task.start_state(P))
    data = cj.contact_jump_data(P, task)._replace(x_goal=jnp.asarray(0.0))
    U0 = jnp.broadcast_to(hold_control(data.params), (N, 2))
    solve = jax.jit(al.solve, static_argnames=("problem", "options"))
    sol = jax.block_until_ready(solve(problem, x0, U0, data, options=opts))
    assert bool(sol.converged)
    sol = sol._replace(gains=cw.plan_gains(problem, sol, data))
    g = ct.horizon_gradient(problem, x0, sol, data)
    dT = 0.01
    J = []
    for T in (task.horizon - dT, task.horizon + dT):
        s = cw.solve_warm(problem, x0, sol, ct.horizon_data(data, T, N), task, opts)
        assert float(s.max_violation) <= 1e-6
        J.append(float(s.cost))
    fd = (J[1] - J[0]) / (2 * dT)
    assert fd > 0  # standing longer costs more
    np.testing.assert_allclose(g, fd, rtol=1e-4)  # measured: 6e-7
    m = least_squares_multipliers(problem, x0, sol, data)
    assert np.all(np.isfinite(m.terminal_eq))
