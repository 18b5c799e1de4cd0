"""Derivatives of the optimal cost (vlwip_jax.ocp.sensitivity) against finite
differences of re-solves, on a generic problem with active constraints."""

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax import ocp
from vlwip_jax.ocp.sensitivity import value_gradient


def test_value_gradient_matches_finite_differences(double_integrator):
    problem, d, N, _ = double_integrator

    def optimal_cost(x0, d):
        sol = ocp.solve(problem, x0, jnp.zeros((N, 1)), d)
        assert bool(sol.converged)
        return sol, float(sol.cost)

    x0 = jnp.zeros(2)
    sol, _ = optimal_cost(x0, d)
    assert np.asarray(sol.states)[:, 1].max() > d["vmax"] - 1e-6  # the speed limit binds
    g_x0, g_data = jax.jit(value_gradient, static_argnums=0)(problem, x0, sol, d)
    h = 1e-3  # re-solves are accurate to about 1e-7 in the cost
    for key in ("q", "vmax", "goal"):
        up = optimal_cost(x0, dict(d, **{key: d[key] + h}))[1]
        down = optimal_cost(x0, dict(d, **{key: d[key] - h}))[1]
        np.testing.assert_allclose(g_data[key], (up - down) / (2 * h), rtol=1e-3, atol=1e-6)
    assert abs(float(g_data["vmax"])) > 1e-3  # an active constraint's price
    e = jnp.array([0.0, h])
    fd = (optimal_cost(x0 + e, d)[1] - optimal_cost(x0 - e, d)[1]) / (2 * h)
    np.testing.assert_allclose(g_x0[1], fd, rtol=1e-3, atol=1e-6)


def test_least_squares_multipliers_are_the_kkt_ones_at_a_converged_solve(double_integrator):
    """At a converged solve (the box and the speed limit binding) the
    equality multipliers from stationarity are the solver's, and with them
    ``value_gradient`` is unchanged; with the goal rows' multipliers spoiled
    (as a stalled outer loop's are) they are recovered."""
    from vlwip_jax.ocp.sensitivity import least_squares_multipliers

    problem, d, N, _ = double_integrator
    x0 = jnp.zeros(2)
    sol = ocp.solve(problem, x0, jnp.zeros((N, 1)), d)
    assert bool(sol.converged)
    m = jax.jit(least_squares_multipliers, static_argnums=0)(problem, x0, sol, d)
    np.testing.assert_allclose(m.terminal_eq, sol.multipliers.terminal_eq, rtol=1e-3,
                               atol=1e-5)
    spoiled = sol._replace(multipliers=sol.multipliers._replace(
        terminal_eq=1e4 * sol.multipliers.terminal_eq))
    m2 = least_squares_multipliers(problem, x0, spoiled, d)
    np.testing.assert_allclose(m2.terminal_eq, m.terminal_eq, rtol=1e-9, atol=1e-9)
    g = value_gradient(problem, x0, sol, d)[1]
    g_ls = value_gradient(problem, x0, sol._replace(multipliers=m), d)[1]
    for key in ("q", "vmax", "goal"):
        np.testing.assert_allclose(g_ls[key], g[key], rtol=1e-3, atol=1e-6)
