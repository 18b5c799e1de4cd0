"""T1 (drive 1 m upright and stop) on the rigid-ground VL-WIP."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from vlwip_jax import dynamics, ocp  # noqa: E402
from vlwip_jax import tasks  # noqa: E402
from vlwip_jax.model.params import default_params  # noqa: E402
from vlwip_jax.sim.rollout import SimConfig, step  # noqa: E402
from vlwip_jax.tasks import DriveTask  # noqa: E402
from vlwip_jax.model.terrain import Flat  # noqa: E402


def test_reduced_ground_state_roundtrip_and_ode():
    p = default_params()
    y = jnp.array([0.3, 0.4, 0.2, 0.5, -0.1, 0.7])
    full = tasks.lift_ground_state(p, y)
    np.testing.assert_array_equal(tasks.reduce_ground_state(full), y)
    assert float(full[1]) == p.R_w and float(full[6]) == 0.0
    np.testing.assert_allclose(full[7] * p.R_w, full[5])  # no slip
    u = jnp.array([1.5, 40.0])

    @jax.jit
    def evaluate(y, u):
        q, qd = dynamics.split_state(tasks.lift_ground_state(p, y))
        return (dynamics.ground_dynamics(p, q, qd, u), tasks.ground_ode(p, y, u),
                tasks.ground_force(p, y, u))

    ref, yd, lam = evaluate(y, u)
    np.testing.assert_allclose(yd[:3], y[3:])
    np.testing.assert_allclose(yd[3:], ref.qdd[jnp.array([0, 3, 4])], rtol=1e-12)
    assert abs(float(ref.qdd[1])) < 1e-12  # the ground holds z
    np.testing.assert_allclose(lam, ref.lam)


@pytest.mark.slow
def test_drive_task_converges_from_held_leg_force():
    """From u = [0, m_b g] held: converged, all limits, contact and goal met;
    the reduced trajectory equals the full 10-state ground model's rollout."""
    task, p = DriveTask(), default_params()
    problem, data = tasks.drive_problem(task.intervals), tasks.drive_data(p, task)
    y0, U0 = tasks.drive_initial_guess(p, task)
    sol = ocp.solve(problem, y0, U0, data)
    assert bool(sol.converged), int(sol.status)
    assert float(sol.max_violation) < 1e-4
    Y, U = np.asarray(sol.states), np.asarray(sol.controls)
    tol = 1e-4
    np.testing.assert_allclose(Y[-1, [0, 2, 3, 4, 5]], [task.x_goal, 0, 0, 0, 0], atol=tol)
    assert np.all(np.abs(U[:, 0]) <= p.tau_max + 1e-9)
    assert np.all(np.abs(U[:, 1]) <= p.f_max + 1e-9)
    assert np.all((Y[:, 1] >= p.l_min - tol) & (Y[:, 1] <= p.l_max + tol))
    assert np.all((Y[:, 2] >= p.theta_min - tol) & (Y[:, 2] <= p.theta_max + tol))
    # contact: unilateral and inside the friction cone, by the model itself
    full = tasks.lift_ground_state(p, sol.states)
    lam = jax.vmap(lambda s, u: dynamics.ground_dynamics(p, s[:5], s[5:], u).lam)(
        full[:-1], sol.controls)
    lam = np.asarray(lam)
    assert np.all(lam[:, 1] >= -tol * p.m_t * p.g)
    assert np.all(np.abs(lam[:, 0]) <= p.mu * lam[:, 1] + tol * p.m_t * p.g)
    # the cost is the paper's minimum-energy cost
    W = np.diag([1 / 10.0**2, 1 / 200.0**2])
    dt = task.horizon / task.intervals
    np.testing.assert_allclose(sol.cost, dt * np.einsum("ki,ij,kj->", U, W, U), rtol=1e-12)
    # The RK4 step on the reduced state is the simulator's RK4 step on the
    # full 10-state ground model (compared step by step: over 3 s the
    # open-loop-unstable pendulum amplifies roundoff by ~1e8).
    config = SimConfig(dt=dt, substeps=1, model="ground")
    nxt = jax.vmap(lambda s, u: step(p, Flat(), s, u, config)[0])(full[:-1], sol.controls)
    np.testing.assert_allclose(nxt, full[1:], atol=1e-12)


def test_per_interval_lengths_match_the_uniform_grid_and_integrate_each_interval():
    """``DriveData.dt`` of one length per interval: equal lengths give the
    uniform grid's rollout and cost to rounding; a graded grid integrates
    each interval over its own length (compared with RK4 steps taken here)."""
    from vlwip_jax.tasks.drive import fast_drive_problem, reduced_step
    P = default_params()
    N = 12
    task = DriveTask(intervals=N)
    problem = fast_drive_problem(N)
    data = tasks.drive_data(P, task)
    y0, U = tasks.drive_initial_guess(P, task)
    U = U.at[:, 0].set(0.3 * jnp.sin(jnp.arange(N)))
    rollout = jax.jit(lambda d: ocp.ilqr.rollout(problem.dynamics, y0, U, d))
    cost = jax.jit(lambda X, d: ocp.ilqr.trajectory_cost(problem.stage_cost,
                                                        problem.terminal_cost, X, U, d))
    per = data._replace(dt=jnp.full((N,), data.dt))
    X, Xp = rollout(data), rollout(per)
    np.testing.assert_allclose(Xp, X, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cost(Xp, per), cost(X, data), rtol=1e-12)
    graded = data._replace(dt=data.dt * jnp.linspace(0.5, 1.5, N))
    Xg = rollout(graded)
    y = y0
    for k in range(N):
        y = reduced_step(P, y, U[k], graded.dt[k])
        np.testing.assert_allclose(Xg[k + 1], y, rtol=0, atol=1e-12)
    expected = sum(float(graded.dt[k]) * float(U[k] @ data.W @ U[k]) for k in range(N))
    assert float(cost(Xg, graded)) == pytest.approx(expected, rel=1e-12)
