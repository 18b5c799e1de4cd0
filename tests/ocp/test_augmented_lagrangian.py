"""Augmented-Lagrangian solve: a torque-limited pendulum swing-up with a
terminal equality goal and a state inequality (|thetad| <= vmax), from zero
controls and from an infeasible state guess; vmap over start states/goals;
non-finite and impossible problems; warm multipliers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from vlwip_jax import ocp  # noqa: E402

DT, N = 0.05, 60  # 3 s
TRACES = {"dynamics": 0}


def pendulum_ode(s, u, d):
    """theta = 0 hanging down; thetadd = -(g/l) sin(theta) - b thetad + u."""
    return jnp.array([s[1], -d["g_l"] * jnp.sin(s[0]) - 0.1 * s[1] + u[0]])


def dynamics(s, u, k, d):
    TRACES["dynamics"] += 1  # Python side effect: counts traces, not calls
    k1 = pendulum_ode(s, u, d)
    k2 = pendulum_ode(s + 0.5 * DT * k1, u, d)
    k3 = pendulum_ode(s + 0.5 * DT * k2, u, d)
    k4 = pendulum_ode(s + DT * k3, u, d)
    return s + DT / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def stage_cost(s, u, k, d):
    return 0.5 * DT * u @ u


def terminal_cost(s, d):
    return 0.0 * s[0]


def velocity_limit(s, u, k, d):  # |thetad| <= vmax
    return jnp.array([s[1] - d["vmax"], -s[1] - d["vmax"]])


def goal(s, d):
    return s - d["goal"]


def torque_box(k, d):
    return -d["umax"] * jnp.ones(1), d["umax"] * jnp.ones(1)


PROBLEM = ocp.Problem(dynamics, stage_cost, terminal_cost, horizon=N, state_dim=2,
                      control_dim=1, stage_ineq=velocity_limit, terminal_eq=goal,
                      control_bounds=torque_box)
UMAX, VMAX = 5.0, 4.0  # |u| <= 5 < g/l: a pumping swing-up; the speed limit binds


def data(goal_angle=np.pi, umax=UMAX, vmax=VMAX, g_l=9.81):
    return dict(goal=jnp.array([goal_angle, 0.0]), umax=jnp.asarray(umax),
                vmax=jnp.asarray(vmax), g_l=jnp.asarray(g_l))


U0 = jnp.zeros((N, 1))


def check_solution(sol, x0, d, tol=1e-4):
    assert bool(sol.converged), int(sol.status)
    assert int(sol.status) == ocp.Status.CONVERGED
    assert float(sol.max_violation) < tol
    X, U = np.asarray(sol.states), np.asarray(sol.controls)
    # independent checks of what the solver claims
    np.testing.assert_allclose(X, ocp.rollout(dynamics, jnp.asarray(x0), sol.controls, d),
                               atol=1e-12)
    assert np.all(np.abs(U) <= float(d["umax"]) + 1e-9)
    assert np.all(np.abs(X[1:, 1]) <= float(d["vmax"]) + tol)
    np.testing.assert_allclose(X[-1], d["goal"], atol=tol)
    assert np.all(np.asarray(sol.multipliers.stage_ineq) >= 0.0)
    assert int(sol.inner_iterations) >= int(sol.outer_iterations) >= 1


def test_swing_up_from_zero_controls():
    x0, d = jnp.zeros(2), data()
    sol = ocp.solve(PROBLEM, x0, U0, d)
    check_solution(sol, x0, d)
    X, U = np.asarray(sol.states), np.asarray(sol.controls)
    # both the box and the state inequality are active, and the multipliers
    # of the speed limit are positive only where it binds
    assert np.mean(np.isclose(np.abs(U), UMAX, atol=1e-9)) > 0.2
    assert np.abs(X[:, 1]).max() > VMAX - 1e-4
    lam = np.asarray(sol.multipliers.stage_ineq)
    assert lam.max() > 0
    slack = np.asarray(ocp.constraint_values(PROBLEM, sol.states, sol.controls, d).stage_ineq)
    assert np.all(lam[slack < -1e-3] == 0.0)
    np.testing.assert_allclose(sol.cost, 0.5 * DT * np.sum(U**2), rtol=1e-12)


def test_infeasible_start_from_state_guess():
    """A straight-line state guess (dynamically infeasible) through the
    slack (multiple-shooting-like) start; returned states are a rollout."""
    x0, d = jnp.zeros(2), data()
    X_guess = jnp.linspace(x0, d["goal"], N + 1)
    sol = ocp.solve(PROBLEM, x0, U0, d, X_init=X_guess)
    check_solution(sol, x0, d)
    assert sol.multipliers.stage_eq.shape == (N, 0)  # slack rows are internal


def test_vmap_over_start_states_and_goals_compiles_once():
    x0s = jnp.array([[0.0, 0.0], [0.3, 0.0], [-0.2, 0.5]])
    goals = jnp.array([np.pi, np.pi, -np.pi])
    base = data()

    def solve_one(x0, goal_angle):
        return ocp.solve(PROBLEM, x0, U0, dict(base, goal=jnp.array([goal_angle, 0.0])))

    batched = jax.vmap(solve_one)
    sols = batched(x0s, goals)
    traces = TRACES["dynamics"]
    sols2 = batched(x0s + 0.0, goals + 0.0)  # new values, same shapes: no retrace
    assert TRACES["dynamics"] == traces
    np.testing.assert_array_equal(sols.controls, sols2.controls)
    assert np.all(np.asarray(sols.converged))
    for i in range(3):
        single = solve_one(x0s[i], goals[i])
        assert int(single.status) == int(sols.status[i]) == ocp.Status.CONVERGED
        np.testing.assert_allclose(sols.controls[i], single.controls, atol=1e-6)
        np.testing.assert_allclose(sols.states[i], single.states, atol=1e-6)
        np.testing.assert_allclose(sols.cost[i], single.cost, rtol=1e-8)
    # the -pi goal swings the other way
    assert float(sols.states[2, -1, 0]) < 0 < float(sols.states[0, -1, 0])


def test_non_finite_problem_reports_status():
    d = data(g_l=np.nan)  # NaN model parameter: the first rollout is NaN
    sol = ocp.solve(PROBLEM, jnp.zeros(2), U0, d)
    assert not bool(sol.converged)
    assert int(sol.status) == ocp.Status.NON_FINITE
    sol = ocp.solve(PROBLEM, jnp.array([np.nan, 0.0]), U0, data())
    assert int(sol.status) == ocp.Status.NON_FINITE and not bool(sol.converged)


def test_impossible_problem_reports_infeasible():
    """|u| <= 2 cannot pump the pendulum up in 3 s."""
    sol = ocp.solve(PROBLEM, jnp.zeros(2), U0, data(umax=2.0))
    assert not bool(sol.converged)
    assert int(sol.status) == ocp.Status.INFEASIBLE
    assert float(sol.max_violation) > 0.1
    assert np.all(np.abs(np.asarray(sol.controls)) <= 2.0 + 1e-9)
    assert int(sol.outer_iterations) < ocp.SolverOptions().max_outer_iterations


def test_max_violation_from_a_knot():
    """Stage rows at knots >= from_knot and every terminal row; NaN for a
    non-finite plan."""
    d = data(vmax=0.5)
    U = jnp.zeros((N, 1))
    speeds = jnp.concatenate([jnp.array([3.0]), jnp.linspace(0.7, 0.2, N)])
    X = jnp.stack([jnp.linspace(0.0, 1.0, N + 1), speeds], axis=1)  # not a rollout: any plan
    d = dict(d, goal=X[-1] + 0.01)
    vals = ocp.constraint_values(PROBLEM, X, U, d)
    speed = np.maximum(np.asarray(vals.stage_ineq), 0.0).max(axis=1)
    goal = np.abs(np.asarray(vals.terminal_eq)).max()
    assert speed[0] > max(speed[1:].max(), goal)  # knot 0's row is the largest
    np.testing.assert_allclose(ocp.max_violation(PROBLEM, X, U, d), speed[0])
    np.testing.assert_allclose(ocp.max_violation(PROBLEM, X, U, d, from_knot=1),
                               max(speed[1:].max(), goal))
    assert np.isnan(ocp.max_violation(PROBLEM, X.at[5, 1].set(np.nan), U, d, from_knot=1))
    assert np.isnan(ocp.max_violation(PROBLEM, X.at[-1, 0].set(np.inf), U, d))


def test_multiplier_update_clips_at_the_bound():
    from vlwip_jax.ocp.augmented_lagrangian import update_multipliers
    lam = ocp.Multipliers(jnp.array([[1.0, 2.0]]), jnp.array([[1.0]]), jnp.array([0.5]),
                          jnp.array([-1.0]))
    mu = jax.tree_util.tree_map(lambda a: jnp.full_like(a, 10.0), lam)
    vals = ocp.Multipliers(jnp.array([[-1.0, 1.0]]), jnp.array([[2.0]]), jnp.array([0.1]),
                           jnp.array([-3.0]))
    free = update_multipliers(lam, mu, vals)  # no bound: plain PHR
    np.testing.assert_array_equal(free.stage_ineq, [[0.0, 12.0]])
    np.testing.assert_array_equal(free.stage_eq, [[21.0]])
    np.testing.assert_array_equal(free.terminal_ineq, [1.5])
    np.testing.assert_array_equal(free.terminal_eq, [-31.0])
    capped = update_multipliers(lam, mu, vals, multiplier_max=5.0)
    np.testing.assert_array_equal(capped.stage_ineq, [[0.0, 5.0]])
    np.testing.assert_array_equal(capped.stage_eq, [[5.0]])
    np.testing.assert_array_equal(capped.terminal_ineq, [1.5])
    np.testing.assert_array_equal(capped.terminal_eq, [-5.0])


def test_warm_multipliers_start_at_the_last_solution():
    """Started from a solution's controls *and* multipliers, the solve of the
    same problem ends in its first outer iteration, on that solution; from
    the same controls with the multipliers at 0 its first inner solve trades
    the goal for effort and needs more outer iterations. Multipliers of the
    wrong shape are refused by name; an infeasible start takes them too."""
    x0, d = jnp.zeros(2), data()
    first = ocp.solve(PROBLEM, x0, U0, d)
    check_solution(first, x0, d)
    cold = ocp.solve(PROBLEM, x0, first.controls, d)
    warm = ocp.solve(PROBLEM, x0, first.controls, d, multipliers=first.multipliers)
    check_solution(cold, x0, d)
    check_solution(warm, x0, d)
    assert int(warm.outer_iterations) == 1
    assert int(cold.outer_iterations) > 1
    np.testing.assert_allclose(warm.cost, first.cost, rtol=1e-4)
    np.testing.assert_allclose(warm.multipliers.terminal_eq, first.multipliers.terminal_eq,
                               rtol=1e-2, atol=1e-6)
    slack = ocp.solve(PROBLEM, x0, first.controls, d, X_init=first.states,
                      multipliers=first.multipliers)
    check_solution(slack, x0, d)
    assert slack.multipliers.stage_eq.shape == (N, 0)
    bad = first.multipliers._replace(terminal_eq=jnp.zeros(3))
    with pytest.raises(ValueError, match="multipliers.terminal_eq"):
        ocp.solve(PROBLEM, x0, U0, d, multipliers=bad)


def test_warm_penalties_are_clipped_and_checked():
    """Start penalties below ``penalty_init`` are raised to it; a solve started
    from a converged solution's multipliers and penalties ends at once."""
    x0, d = jnp.zeros(2), data()
    first = ocp.solve(PROBLEM, x0, U0, d)
    low = jax.tree_util.tree_map(lambda a: jnp.full_like(a, 1e-3), first.penalties)
    sol = ocp.solve(PROBLEM, x0, first.controls, d, multipliers=first.multipliers,
                    penalties=low)
    check_solution(sol, x0, d)
    rows = [np.asarray(a) for a in sol.penalties if np.size(a)]
    assert min(a.min() for a in rows) >= ocp.SolverOptions().penalty_init
    same = ocp.solve(PROBLEM, x0, first.controls, d, multipliers=first.multipliers,
                     penalties=first.penalties)
    check_solution(same, x0, d)
    assert int(same.outer_iterations) == 1
    with pytest.raises(ValueError, match="penalties.stage_ineq"):
        ocp.solve(PROBLEM, x0, U0, d, penalties=first.penalties._replace(
            stage_ineq=jnp.ones((N, 3))))
