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
