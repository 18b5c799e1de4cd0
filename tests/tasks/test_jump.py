"""T3 (jump over a gap) and T2 (swing-up): problem structure, phase
switching, impact and support force; and the T3 solve from the naive guess
(by continuation), vmapped over gap positions, checked independently of the
solver (re-integration, the CoM's parabola in flight, contact forces, gap,
goal)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from vlwip_jax import dynamics, ocp  # noqa: E402
from vlwip_jax import tasks
from vlwip_jax.tasks import checks  # noqa: E402
from vlwip_jax.model.params import default_params  # noqa: E402
from vlwip_jax.tasks import JumpTask  # noqa: E402


def test_jump_data_timing_is_data():
    p, task = default_params(), JumpTask()
    d = tasks.jump_data(p, task)
    np.testing.assert_allclose(d.durations, [0.92, 0.46, 0.92])
    dts = tasks.jump_interval_dts(d, task)
    assert dts.shape == (100,)
    np.testing.assert_allclose(jnp.sum(dts), task.horizon)
    d2 = tasks.jump_data(p, task, durations=[1.0, 0.3, 1.2])
    dts2 = np.asarray(tasks.jump_interval_dts(d2, task))
    np.testing.assert_allclose(dts2[[0, 39, 40, 59, 60, 99]],
                               [0.025, 0.025, 0.015, 0.015, 0.03, 0.03])
    labels = tasks.jump_phase_labels(task)
    assert labels.tolist() == [0] * 40 + [1] * 20 + [2] * 40
    assert not np.isfinite(float(d.td_speed_max))
    assert float(tasks.jump_data(p, task, touchdown_speed_bound=1.5).td_speed_max) == 1.5
    # the durations are differentiable inputs of the dynamics
    prob = tasks.jump_problem()
    s = jnp.asarray(task.start_state(p)).at[5].set(1.0).at[7].set(1.0 / p.R_w)
    u = jnp.array([1.0, 60.0])
    def x_next(dur):
        return prob.dynamics(s, u, jnp.int32(45), d._replace(durations=dur))[0]

    g = np.asarray(jax.grad(x_next)(d.durations))
    assert g[0] == 0.0 and g[2] == 0.0  # a flight interval depends on T_flight only
    e = jnp.array([0.0, 1e-6, 0.0])
    fd = (x_next(d.durations + e) - x_next(d.durations - e)) / 2e-6
    np.testing.assert_allclose(g[1], fd, rtol=1e-6)
    assert abs(g[1] - 1.0 / 20) < 0.01  # ~ xd / N_flight


def test_jump_dynamics_per_phase_and_impact():
    p, task = default_params(), JumpTask()
    prob, d = tasks.jump_problem(), tasks.jump_data(p, task)
    dts = np.asarray(tasks.jump_interval_dts(d, task))
    u = jnp.array([0.7, 70.0])
    ground = jnp.array([0.4, p.R_w, 0.4 / p.R_w, 0.45, 0.1, 0.8, 0.0, 0.8 / p.R_w, 0.2, -0.3])
    air = jnp.array([1.4, 0.25, 3.0, 0.5, -0.1, 1.2, -1.0, 6.0, -0.2, 0.4])
    for k, s, fl, imp in [(10, ground, False, False), (40, ground, True, False),
                          (50, air, True, False), (60, air, False, True),
                          (70, ground, False, False)]:
        nxt = prob.dynamics(s, u, jnp.int32(k), d)
        ref = checks.integrate_interval(p, s, u, dts[k], fl, imp, substeps=1)
        np.testing.assert_allclose(nxt, ref, atol=1e-12, err_msg=str(k))
    # ground invariants z = R_w, zd = 0, xd = R_w phid are exact under RK4
    nxt = prob.dynamics(ground, u, jnp.int32(10), d)
    assert abs(float(nxt[1] - p.R_w)) < 1e-14 and abs(float(nxt[6])) < 1e-12
    assert abs(float(nxt[5] - p.R_w * nxt[7])) < 1e-12
    # touchdown: the impact makes the post-impact state a ground state
    s_plus, P = dynamics.touchdown_impact(p, air)
    np.testing.assert_allclose(dynamics.contact_jacobian(p, air[:5]) @ s_plus[5:], 0.0,
                               atol=1e-12)


def test_closed_form_jump_problem_is_the_kkt_problem_to_rounding():
    """``jump_problem(closed_form=True)`` (model.reduced, RK4 stages in a
    scan) against the KKT model's problem: the same step in every phase and
    at the touchdown, the same constraint rows, to rounding."""
    p, task = default_params(), JumpTask()
    kkt, cf = tasks.jump_problem(), tasks.jump_problem(closed_form=True)
    assert cf is tasks.jump_problem(closed_form=True) and cf is not kkt  # cached per model
    d = tasks.jump_data(p, task)
    u = jnp.array([0.7, 70.0])
    ground = jnp.array([0.4, p.R_w, 0.4 / p.R_w, 0.45, 0.1, 0.8, 0.0, 0.8 / p.R_w, 0.2, -0.3])
    air = jnp.array([1.4, 0.25, 3.0, 0.5, -0.1, 1.2, -1.0, 6.0, -0.2, 0.4])
    for k, s in [(10, ground), (40, ground), (50, air), (60, air), (70, ground)]:
        k = jnp.int32(k)
        np.testing.assert_allclose(cf.dynamics(s, u, k, d), kkt.dynamics(s, u, k, d),
                                   rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(cf.stage_ineq(s, u, k, d), kkt.stage_ineq(s, u, k, d),
                                   rtol=1e-10, atol=1e-10)


def test_jump_constraint_rows_switch_by_phase():
    p, task = default_params(), JumpTask()
    prob, d = tasks.jump_problem(), tasks.jump_data(p, task)
    s0, U, X = tasks.jump_initial_guess(p, task, states=True)
    assert s0.shape == (10,) and U.shape == (100, 2) and X.shape == (101, 10)
    np.testing.assert_allclose(U, np.tile([0.0, p.m_b * p.g], (100, 1)))
    vals = ocp.constraint_values(prob, X, U, d)
    c, h = np.asarray(vals.stage_ineq), np.asarray(vals.stage_eq)
    assert c.shape == (100, 15) and h.shape == (100, 1)
    assert np.all(h[np.arange(100) != 60] == 0.0)  # z = R_w only at the touchdown knot
    flight = (np.arange(100) >= 40) & (np.arange(100) < 60)
    assert np.all(c[flight, 8:11] == -1.0)  # no contact rows in flight
    assert np.all(c[np.arange(100) != 60, 11:] == -1.0)  # impulse rows at touchdown only
    assert np.all(c[41:60, 2:4] != -1.0) and np.all(c[:41, 2] == -1.0)
    assert np.all(c[1:41, 0] <= 0.0) and np.all(c[41:, 0] == -1.0)  # x <= g- before takeoff
    assert np.all(c[60:, 1] <= 0.0) and np.all(c[:60, 1] == -1.0)  # x >= g+ after touchdown
    # the guess: from the start state itself (not rolling), a ballistic wheel
    # arc in flight, rest at the goal
    np.testing.assert_array_equal(X[0], s0)
    assert np.all(X[41:60, 1] > p.R_w) and abs(float(X[60, 1] - p.R_w)) < 1e-12
    np.testing.assert_allclose(X[-1, [0, 4, 5, 8, 9]], [task.x_goal, 0, 0, 0, 0])
    d_on = tasks.jump_data(p, task, touchdown_speed_bound=0.5)
    c_on = np.asarray(ocp.constraint_values(prob, X, U, d_on).stage_ineq)
    np.testing.assert_allclose(c_on[60, 14], -X[60, 6] - 0.5)


# --- the T3 solve -----------------------------------------------------------

GAPS = np.array([[1.0, 1.5], [0.8, 1.3], [1.2, 1.7]])  # the task's gap first


@pytest.fixture(scope="module")
def jump_batch():
    """``solve_jump`` vmapped over three gap positions (one compilation)."""
    p, task = default_params(), JumpTask()
    d = tasks.jump_data(p, task)
    batch = jax.tree_util.tree_map(lambda a: jnp.stack([a] * len(GAPS)), d)
    batch = batch._replace(gap=jnp.asarray(GAPS))
    res = _SOLVE_BATCH(batch)
    return p, task, batch, jax.device_get(res)


_SOLVE_BATCH = jax.jit(jax.vmap(tasks.solve_jump))  # one compilation for every batch of 3


def _member(tree, i):
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[i], tree)


@pytest.mark.slow
def test_jump_converges_for_every_gap_position(jump_batch):
    p, task, batch, res = jump_batch
    sol = res.solution
    assert np.all(sol.converged), sol.status
    assert np.all(sol.status == ocp.Status.CONVERGED)
    assert np.all(sol.max_violation < 1e-4)
    np.testing.assert_array_equal(res.reached, 1.0)
    # the reported violation is that of the target problem
    for i in range(len(GAPS)):
        d = _member(batch, i)
        v = ocp.max_violation(tasks.jump_problem(), sol.states[i], sol.controls[i], d)
        assert float(v) < 1e-4


@pytest.mark.slow
def test_jump_plan_is_physical(jump_batch):
    """Independent checks of every member: each interval re-integrated with a
    fine RK4 (50 substeps); the CoM follows the ballistic parabola in
    flight; contact forces in the cone; wheel on ground only outside the gap;
    lands past g+ and rests at x_goal."""
    p, task, batch, res = jump_batch
    labels = tasks.jump_phase_labels(task)
    for i, (gm, gp) in enumerate(GAPS):
        d = _member(batch, i)
        S, U = res.solution.states[i], res.solution.controls[i]
        c = checks.check_plan(p, S, U, labels == 1, np.asarray(tasks.jump_interval_dts(d, task)),
                              x_goal=task.x_goal, gap=(gm, gp), z_max=task.z_max)
        assert c.defect_max < 2e-3, c.defect_max  # one RK4 step of 23 ms vs 50
        assert c.com_flight_error < 1e-4, c.com_flight_error  # m
        assert c.flight_force_max < 0.05, c.flight_force_max  # N, residual of m_t (a_c + g)
        assert c.control_violation == 0.0
        assert c.limit_violation < 1e-4 and c.z_violation < 1e-4
        assert c.lambda_z_min >= -1e-4 and c.friction_violation < 1e-4
        assert c.gap_violation == 0.0 and c.ground_constraint_error < 1e-6
        assert c.goal_error < 1e-4
        k_to, k_td = task.intervals_pre, task.intervals_pre + task.intervals_flight
        assert S[k_to, 0] <= gm + 1e-4 and S[k_td, 0] >= gp - 1e-4
        assert np.all(S[k_to + 1:k_td, 1] > p.R_w)  # airborne in between
        np.testing.assert_allclose(S[-1, [0, 4, 5, 8, 9]], [task.x_goal, 0, 0, 0, 0],
                                   atol=1e-4)


@pytest.mark.slow
def test_timing_gradient_matches_finite_differences_of_resolves(jump_batch):
    """dJ*/dD by the envelope theorem (one reverse pass through the plan's
    feedback policy) against central differences of full re-solves."""
    from vlwip_jax.tasks import jump_timing as timing

    p, task, batch, res = jump_batch
    d = _member(batch, 0)
    d = jax.tree_util.tree_map(jnp.asarray, d)
    sol = jax.tree_util.tree_map(jnp.asarray, _member(res.solution, 0))
    grad = np.asarray(timing.jump_duration_gradient(d, sol))
    eps = 0.01  # s
    E = np.vstack([np.eye(3), -np.eye(3)]) * eps
    costs = []
    for rows in (E[[0, 1, 2]], E[[3, 4, 5]]):
        pert = jax.tree_util.tree_map(lambda a: jnp.stack([a] * 3), d)
        pert = pert._replace(durations=d.durations + jnp.asarray(rows))
        r = _SOLVE_BATCH(pert)
        assert np.all(np.asarray(r.solution.converged))
        costs.append(np.asarray(r.solution.cost))
    fd = (costs[0] - costs[1]) / (2 * eps)
    np.testing.assert_allclose(grad, fd, rtol=0.05, atol=1e-3)
    # along the 40/20/40 split (what the optimiser of T uses): dJ*/dT
    share = np.array([0.4, 0.2, 0.4])
    assert abs(grad @ share - fd @ share) < 0.02 * abs(fd @ share) + 1e-3


@pytest.mark.slow
def test_timing_descent_lowers_the_cost_and_checks_every_visit():
    """Two optax steps on T from 1.8 s (the cost falls towards the optimum
    near 2.3 s); every visited T is solved, converged and checked."""
    from vlwip_jax.tasks import jump_timing as timing

    result = timing.optimize_jump_timing(mode="total", steps=2, horizon=1.8)
    history, best = result.history, result.best
    assert len(history) >= 2 and all(r.converged for r in history)
    assert history[1].horizon > history[0].horizon  # dJ*/dT < 0 below the optimum
    assert history[-1].cost < history[0].cost
    assert best == int(np.argmin([r.cost for r in history]))
    for r in history:
        assert r.defect_max < 5e-3 and r.com_flight_error < 1e-4
        assert abs(sum(r.durations) - r.horizon) < 1e-12
        np.testing.assert_allclose(np.asarray(r.durations) / r.horizon, [0.4, 0.2, 0.4])
    with pytest.raises(ValueError, match="6"):
        timing.optimize_jump_timing(horizon=6.0)


@pytest.mark.slow
def test_jump_in_one_multiple_shooting_solve_from_the_naive_guess():
    """T3 in one solve (no continuation) from the start state at every knot:
    converged, the plan passes the independent checks, and it is the local
    optimum the continuation reaches (the same cost)."""
    p, task = default_params(), JumpTask()
    d = tasks.jump_data(p, task)
    shape = tasks.solve_jump_shooting_shape(d)  # traced, not solved: what the solve returns
    sol = jax.device_get(tasks.solve_jump_shooting(d))
    assert bool(sol.converged), sol.status
    avals = jax.tree_util.tree_map(lambda a: (a.shape, np.dtype(a.dtype)), (shape, sol))
    assert avals[0] == avals[1]
    assert float(sol.max_violation) <= tasks.JUMP_SHOOTING_OPTIONS.solver.constraint_tol
    labels = tasks.jump_phase_labels(task)
    c = checks.check_plan(p, sol.states, sol.controls, labels == 1,
                          np.asarray(tasks.jump_interval_dts(d, task)), x_goal=task.x_goal,
                          gap=(task.gap_start, task.gap_end), z_max=task.z_max)
    assert c.defect_max < 2e-3 and c.com_flight_error < 1e-4 and c.flight_force_max < 0.05
    assert c.control_violation == 0.0 and c.limit_violation < 1e-4 and c.z_violation < 1e-4
    assert c.lambda_z_min >= -1e-4 and c.friction_violation < 1e-4
    assert c.gap_violation == 0.0 and c.ground_constraint_error < 1e-6 and c.goal_error < 1e-4
    ref = tasks.solve_jump(d).solution
    assert abs(float(sol.cost) - float(ref.cost)) < 1e-4 * float(ref.cost)
