"""The real-time iteration (vlwip_jax.ocp.realtime): with enough iterations it
reaches the plan of the full solver, on a generic problem."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax import ocp


def test_many_iterations_reach_the_full_solution(double_integrator):
    """Box active, speed limit active, terminal equality: RTI from zero controls
    with fixed penalties and one multiplier update per call converges to the
    augmented-Lagrangian solve's plan."""
    problem, data, N, umax = double_integrator
    x0, U0 = jnp.zeros(2), jnp.zeros((N, 1))
    sol = ocp.solve(problem, x0, U0, data)
    assert bool(sol.converged)
    U_ref = np.asarray(sol.controls)
    assert np.any(np.isclose(np.abs(U_ref), umax, atol=1e-9))  # the box binds
    assert np.asarray(sol.states)[:, 1].max() > data["vmax"] - 1e-5  # the speed limit binds

    mu = jax.tree_util.tree_map(lambda a: jnp.full_like(a, 100.0), sol.penalties)
    lam = jax.tree_util.tree_map(jnp.zeros_like, sol.multipliers)

    @jax.jit
    def call(U, lam):
        return ocp.rti_solve(problem, x0, U, lam, mu, data, iterations=10)

    U = U0
    for _ in range(40):
        res = call(U, lam)
        assert bool(res.finite)
        U, lam = res.controls, res.multipliers
    assert float(res.max_violation) < 1e-6
    np.testing.assert_allclose(res.controls, U_ref, atol=1e-4)
    np.testing.assert_allclose(res.states, sol.states, atol=1e-4)
    np.testing.assert_allclose(res.cost, sol.cost, rtol=1e-4)
    np.testing.assert_allclose(res.multipliers.terminal_eq, sol.multipliers.terminal_eq,
                               rtol=1e-3, atol=1e-4)
    assert np.all(np.abs(np.asarray(res.controls)) <= umax + 1e-12)


def test_iterating_to_a_tolerance_stops_once_feasible(double_integrator):
    """``tolerance`` mode, as an MPC step uses it: warm-started from the
    converged plan and its multipliers, from a start pushed off the plan, it
    iterates only until the plan is feasible to the tolerance, says so and
    reports the iterations it spent; with a budget of one it says it did
    not get there."""
    problem, data, N, umax = double_integrator
    sol = ocp.solve(problem, jnp.zeros(2), jnp.zeros((N, 1)), data)
    lam = sol.multipliers
    mu = jax.tree_util.tree_map(lambda a: jnp.full_like(a, 100.0), sol.penalties)
    x0 = jnp.asarray([0.05, 0.1])  # 5 cm ahead and moving: the warm plan misses the goal

    def call(iterations, tolerance=1e-4):
        return jax.jit(lambda U: ocp.rti_solve(problem, x0, U, lam, mu, data,
                                               iterations=iterations,
                                               tolerance=tolerance))(sol.controls)

    res = call(100)
    assert bool(res.converged) and bool(res.finite)
    assert float(res.max_violation) <= 1e-4
    assert 1 < int(res.iterations) < 100
    assert np.all(np.abs(np.asarray(res.controls)) <= umax + 1e-12)
    shorter = call(int(res.iterations) - 1)
    assert float(shorter.max_violation) > 1e-4  # it stopped at the first feasible iterate
    once = call(1)
    assert int(once.iterations) == 1 and not bool(once.converged)
    assert float(once.max_violation) > 1e-4


def test_a_bad_tolerance_is_refused(double_integrator):
    problem, data, N, _ = double_integrator
    lam = jax.tree_util.tree_map(jnp.zeros_like, ocp.solve(problem, jnp.zeros(2),
                                                           jnp.zeros((N, 1)), data).multipliers)
    with pytest.raises(ValueError, match="tolerance"):
        ocp.rti_solve(problem, jnp.zeros(2), jnp.zeros((N, 1)), lam, lam, data, tolerance=0.0)


@pytest.mark.parametrize("full_step_first", [False, True])
@pytest.mark.parametrize("start", ["best", "feedback"])
def test_line_search_and_start_variants_reach_the_same_plan(double_integrator, start,
                                                            full_step_first):
    """Every line search and start: from a start pushed off the converged plan,
    iterating to a tight tolerance with the plan's feedback gains reaches the
    full solver's plan from that start, inside the box."""
    problem, data, N, umax = double_integrator
    sol = ocp.solve(problem, jnp.zeros(2), jnp.zeros((N, 1)), data)
    x0 = jnp.asarray([0.05, 0.1])
    ref = ocp.solve(problem, x0, sol.controls, data)
    assert bool(ref.converged)
    mu = jax.tree_util.tree_map(lambda a: jnp.full_like(a, 100.0), sol.penalties)
    res = jax.jit(lambda U: ocp.rti_solve(
        problem, x0, U, sol.multipliers, mu, data, iterations=200, tolerance=1e-7,
        stationarity=1e-12, X_warm=sol.states, K_warm=sol.gains, start=start,
        full_step_first=full_step_first))(sol.controls)
    assert bool(res.converged) and bool(res.finite)
    np.testing.assert_allclose(res.controls, ref.controls, atol=2e-3)
    np.testing.assert_allclose(res.cost, ref.cost, rtol=1e-3)
    assert np.all(np.abs(np.asarray(res.controls)) <= umax + 1e-12)


def test_an_unknown_start_is_refused(double_integrator):
    problem, data, N, _ = double_integrator
    sol = ocp.solve(problem, jnp.zeros(2), jnp.zeros((N, 1)), data)
    with pytest.raises(ValueError, match="start"):
        ocp.rti_solve(problem, jnp.zeros(2), sol.controls, sol.multipliers, sol.penalties, data,
                      X_warm=sol.states, K_warm=sol.gains, start="warm")


# x' = c x^2 + u blows up in finite time: from rest at 0 the Gauss-Newton
# model (A = 1) does not see it, and the full step towards x = goal overshoots
# into the blow-up (inf, then nan, over the horizon) while the shorter ones stay
_DT_BLOW, _N_BLOW = 0.1, 30


def _blowup_problem():
    def dynamics(x, u, k, d):
        return x + _DT_BLOW * (d["c"] * x**2 + u)

    def stage(x, u, k, d):
        return 0.5 * _DT_BLOW * (d["q"] * (x[0] - d["goal"]) ** 2 + u @ u)

    box = lambda k, d: (-50.0 * jnp.ones(1), 50.0 * jnp.ones(1))  # noqa: E731
    problem = ocp.Problem(dynamics, stage, lambda x, d: 0.0 * x[0], horizon=_N_BLOW,
                          state_dim=1, control_dim=1, control_bounds=box)
    none = ocp.Multipliers(jnp.zeros((_N_BLOW, 0)), jnp.zeros((_N_BLOW, 0)), jnp.zeros(0),
                           jnp.zeros(0))
    return problem, none


def _blowup_cost(x0, goal, q):
    problem, none = _blowup_problem()
    data = dict(c=jnp.asarray(1.0), q=q, goal=goal)
    res = ocp.rti_solve(problem, jnp.full(1, x0), jnp.zeros((_N_BLOW, 1)), none, none, data)
    return jnp.where(res.finite, res.cost, 0.0), res


def test_a_diverged_line_search_trial_leaves_the_gradient_exact():
    """The full step's rollout diverges and is rejected; the step taken is
    finite. Its gradient in the problem data matches central differences (it
    was NaN: the rejected trial's zero cotangent met its infinite Jacobians)."""
    f = jax.jit(jax.value_and_grad(lambda g, q: _blowup_cost(0.0, g, q), argnums=(0, 1),
                                   has_aux=True))
    (cost, res), grads = f(2.0, 10.0)
    assert bool(res.finite) and bool(res.accepted) and float(cost) > 0
    h = 1e-6
    fd = [(f(2.0 + h, 10.0)[0][0] - f(2.0 - h, 10.0)[0][0]) / (2 * h),
          (f(2.0, 10.0 + h)[0][0] - f(2.0, 10.0 - h)[0][0]) / (2 * h)]
    np.testing.assert_allclose(np.asarray(grads), np.asarray(fd), rtol=1e-6)


def test_a_discarded_solve_has_a_zero_gradient():
    """From x0 = 5 every rollout blows up: the result is not finite, the
    caller discards it (as the MPC falls back) and its gradient is 0, not NaN."""
    (cost, res), grads = jax.jit(jax.value_and_grad(
        lambda g, q: _blowup_cost(5.0, g, q), argnums=(0, 1), has_aux=True))(2.0, 10.0)
    assert not bool(res.finite) and float(cost) == 0.0
    assert [float(g) for g in grads] == [0.0, 0.0]
